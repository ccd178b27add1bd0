// maxpool: 3x3 max pooling, stride 2, padding 1 (padding never wins: only in-range taps count),
// NCHW f32. out[c, oy, ox] = max over iy = 2oy-1..2oy+1, ix = 2ox-1..2ox+1 of in[c, iy, ix].
// Bindings: 0 params (uniform), 1 src, 2 dst. Workgroup WG; one output per invocation,
// g = flat_index(...) over c * h_out * w_out.

{{ grid }}

struct Params {
    h_in: u32,
    w_in: u32,
    h_out: u32,
    w_out: u32,
    work: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let g = flat_index(gid, grid);
    if (g >= params.work) {
        return;
    }
    let ox = g % params.w_out;
    let t = g / params.w_out;
    let oy = t % params.h_out;
    let c = t / params.h_out;
    let base = c * params.h_in * params.w_in;
    var m = -3.402823e38;
    for (var ky = 0u; ky < 3u; ky = ky + 1u) {
        let iy = i32(oy * 2u + ky) - 1;
        if (iy < 0 || iy >= i32(params.h_in)) {
            continue;
        }
        for (var kx = 0u; kx < 3u; kx = kx + 1u) {
            let ix = i32(ox * 2u + kx) - 1;
            if (ix < 0 || ix >= i32(params.w_in)) {
                continue;
            }
            m = max(m, src[base + u32(iy) * params.w_in + u32(ix)]);
        }
    }
    dst[g] = m;
}
