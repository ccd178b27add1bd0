// maxpool: 3x3 max pooling, stride 2, padding 1 (padding never wins: only in-range taps count),
// NCHW f32. out[c, oy, ox] = max over iy = 2oy-1..2oy+1, ix = 2ox-1..2ox+1 of in[c, iy, ix].
// Bindings: 0 params (uniform), 1 src, 2 dst. Workgroup WG; g = flat_index(...) over the
// work, `work` units of it. A unit is one output, or with QUADS (the flag `quads`, where
// input rows are whole pairs of vec4s: w_in % 8 == 0) four consecutive outputs of one row.
// Their 9 input columns 8q-1 .. 8q+7 are two vec4 loads and the last component of the vec4
// before them per input row: 9 loads for 4 outputs instead of 36 (lavapipe turns every
// storage access into a loop over the lanes), and one vec4 store. Where storage loads are slow
// (TEX, quads only), src is a texture the input was copied into (texel i = vec4 i,
// 2^ATEX_SHIFT texels a row), read with textureLoad.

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
//@if quads
//@if tex
@group(0) @binding(1) var src: texture_2d<f32>;
const ATEX_SHIFT: u32 = {{ atex_shift }};
fn src4(i: u32) -> vec4<f32> {
    return textureLoad(src, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
//@else
@group(0) @binding(1) var<storage, read> src: array<vec4<f32>>;
fn src4(i: u32) -> vec4<f32> {
    return src[i];
}
//@end
@group(0) @binding(2) var<storage, read_write> dst: array<vec4<f32>>;
//@else
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
//@end

const LOWEST: f32 = -3.402823e38;

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let g = flat_index(gid, grid);
    if (g >= params.work) {
        return;
    }
    //@if quads
    let quads = params.w_out / 4u;
    let q = g % quads;
    let t = g / quads;
    let oy = t % params.h_out;
    let c = t / params.h_out;
    // Vec4 index of input column 8q of row 0 of channel c.
    let base = (c * params.h_in * params.w_in + 8u * q) / 4u;
    // A padding row or column is read clamped, with no branch: the row or column it clamps to
    // (row 0 for -1, the last row for h_in) lies in the same window already, so it cannot
    // change the max.
    var m = vec4<f32>(LOWEST);
    //@unroll ky < 3
    {
        let iy = clamp(i32(oy * 2u + ky) - 1, 0, i32(params.h_in) - 1);
        let row = base + u32(iy) * params.w_in / 4u;
        let a = src4(row);
        let b = src4(row + 1u);
        // Column 8q - 1: the last of the vec4 before (column 0 itself where q = 0).
        let l = select(a.x, src4(max(row, 1u) - 1u).w, q > 0u);
        m = max(m, vec4<f32>(
            max(max(l, a.x), a.y),
            max(max(a.y, a.z), a.w),
            max(max(a.w, b.x), b.y),
            max(max(b.y, b.z), b.w),
        ));
    }
    //@end
    dst[g] = m;
    //@else
    let ox = g % params.w_out;
    let t = g / params.w_out;
    let oy = t % params.h_out;
    let c = t / params.h_out;
    let base = c * params.h_in * params.w_in;
    var m = LOWEST;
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
    //@end
}
