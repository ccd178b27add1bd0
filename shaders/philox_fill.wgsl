// philox_fill: out[i] = Philox4x32-10(counters[i], key), the raw generator, for known-answer
// tests against Random123.
// Bindings: 0 params (uniform), 1 counters (vec4<u32>, read), 2 out (vec4<u32>, read_write).
// Workgroup WG x 1 x 1 (WORKGROUP_1D); ceil(n / WG) workgroups over a 2-D grid (Dispatch); invocations past n do nothing.

{{ philox }}

{{ grid }}

struct Params {
    n: u32,
    key_lo: u32,
    key_hi: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> counters: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read_write> out: array<vec4<u32>>;

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let i = flat_index(gid, grid);
    if (i >= params.n) {
        return;
    }
    out[i] = philox4x32_10(counters[i], vec2<u32>(params.key_lo, params.key_hi));
}
