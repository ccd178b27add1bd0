// welford_update: folds one pass of per-pixel samples into the accumulators, standalone.
// The head does the same update fused; this kernel exists so the update itself can be tested
// on chosen data (tests/kernels) and used by callers that produce d and v elsewhere.
// Bindings: 0 params (uniform: n pixels), 1 pass_info (uniform: count k = 1-based pass),
// 2 samples (2 planes: d then v), 3 acc (3 planes, read_write).
// Workgroup WG (WORKGROUP_1D); ceil(n / WG) workgroups over a 2-D grid (Dispatch).

{{ welford }}

{{ grid }}

struct Params {
    n: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

{{ pass_info }}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> pass_info: PassInfo;
@group(0) @binding(2) var<storage, read> samples: array<f32>;
@group(0) @binding(3) var<storage, read_write> acc: array<f32>;

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let i = flat_index(gid, grid);
    if (i >= params.n) {
        return;
    }
    welford_update(i, params.n, pass_info.count, samples[i], samples[params.n + i]);
}
