// winograd_output: the output transform of a Winograd F(MxM, 3x3) conv (src/kernels/winograd.rs),
// with everything conv2d.wgsl fuses after the sum:
//
//   out[co, ty * M + y, tx * M + x] = drop(act((A^T G A)[y][x] + bias[co] (+ residual)))
//   G[xi][nu] = src[p][co][ty][tx],  p = xi * N + nu: the GEMM's sums over input channels.
//
// One invocation computes 4 neighbouring tiles of one channel and tile row: it loads each of
// the NN sums as one vec4 (the 4 tiles, at vec4 (p * c_out + co) * tile_plane + sample *
// sample_plane + ty * tile_cols / 4 + tx / 4: the GEMM's image of tap p), transforms them
// with `out_tf` (generated from A^T in winograd.rs) along each row and down each column, and
// stores its 4M pixels of each of the M output rows as vec4s (w_out is a multiple of 4),
// skipping rows and pixels past the output. The epilogue is conv2d.wgsl's vec4 one: the
// residual one vec4 a store, then conv_common's `activation` (of ACT) and `drop_out`, exactly
// as in conv2d.wgsl (element index = flat NCHW index within one sample, counter (element,
// site, pass, 0), the sample's pass pass_info.index + sample).
// Params: c_out, h_out, w_out, act, dropout, residual, site, threshold, scale, r_sample as
// in conv2d; tiles_x: workgroups along x of the dispatch grid; zblocks: tile rows; tile_cols;
// tile_plane: vec4s of one channel's plane (every sample's); sample_plane: vec4s of one
// sample's grid in it (padded to the GEMM's whole rows).
// Dispatch (tiles_x, rows of the grid, samples); workgroups of 64 invocations.

{{ philox }}

{{ pass_info }}

const M: u32 = {{ m }};
const N: u32 = {{ n }};
const NN: u32 = N * N;
const REFLECT: u32 = 0u;
const DROPOUT: u32 = {{ dropout }};
// The activation (0 none, 1 ReLU, 2 ELU, as params.act): a constant, as Mesa 22.3 runs both
// sides of a branch on a parameter (ELU's exp in every ReLU layer's transform).
const ACT: u32 = {{ act }};

{{ conv_common }}

{{ transforms }}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> pass_info: PassInfo;
// The GEMM's sums as vec4s: a storage buffer, or (STEX) the texture it stored them in,
// texel i = vec4 i, 2^STEX_SHIFT texels a row.
//@if stex
@group(0) @binding(2) var src: texture_2d<f32>;
const STEX_SHIFT: u32 = {{ stex_shift }};
fn sum(i: u32) -> vec4<f32> {
    return textureLoad(src, vec2<u32>(i & ((1u << STEX_SHIFT) - 1u), i >> STEX_SHIFT), 0);
}
//@else
@group(0) @binding(2) var<storage, read> src: array<vec4<f32>>;
fn sum(i: u32) -> vec4<f32> {
    return src[i];
}
//@end
@group(0) @binding(3) var<storage, read> bias: array<f32>;
// Viewed as vec4s, as the outputs are: the 4 elements of a store are one load. Or (RTEX)
// the texture it was copied into (input texture b), texel i = vec4 i, 2^STEX_SHIFT texels a
// row: on lavapipe of Mesa 22.3 a storage load is a loop over the lanes.
//@if rtex
@group(0) @binding(4) var residual: texture_2d<f32>;
fn residual4(i: u32) -> vec4<f32> {
    return textureLoad(residual, vec2<u32>(i & ((1u << STEX_SHIFT) - 1u), i >> STEX_SHIFT), 0);
}
//@else
@group(0) @binding(4) var<storage, read> residual: array<vec4<f32>>;
fn residual4(i: u32) -> vec4<f32> {
    return residual[i];
}
//@end
@group(0) @binding(5) var<storage, read_write> dst: array<vec4<f32>>;

// Element e of sample `sample`'s residual (conv_common's `fused`, which `main` does not call:
// it adds a vec4 of the residual at a time).
fn residual_at(sample: u32, e: u32) -> f32 {
    let i = sample * params.r_sample + e;
    return residual4(i / 4u)[i % 4u];
}

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
) {
    let quads = params.tile_cols / 4u;
    let per_channel = params.zblocks * quads;
    let item = (wid.y * params.tiles_x + wid.x) * 64u + lid.x;
    if (item >= params.c_out * per_channel) {
        return;
    }
    let sample = wid.z;
    let co = item / per_channel;
    let ty = (item % per_channel) / quads;
    let tq = item % quads;
    let plane = params.tile_plane;
    let at = sample * params.sample_plane + ty * quads + tq;

    // A^T along each row xi, then down each column x: y[x][r] is output row r, column x of
    // the 4 tiles (one per component).
    var z: array<array<vec4<f32>, M>, N>;
    //@unroll xi < n
    {
        var g: array<vec4<f32>, N>;
        //@unroll nu < n
        g[nu] = sum(((xi * N + nu) * params.c_out + co) * plane + at);
        //@end
        z[xi] = out_tf(g);
    }
    //@end
    var y: array<array<vec4<f32>, M>, M>;
    //@unroll x < m
    {
        var col: array<vec4<f32>, N>;
        //@unroll xi < n
        col[xi] = z[xi][x];
        //@end
        y[x] = out_tf(col);
    }
    //@end

    let b = bias[co];
    let x0 = tq * 4u * M;
    let out_sample = sample * params.c_out * params.h_out * params.w_out;
    // The rows are a loop, not unrolled: the epilogue (with the Philox code where the layer
    // drops out) is then compiled once a row instead of M times, which lavapipe's compile at
    // the first dispatch needs (docs/performance.md, "Winograd convs").
    for (var r = 0u; r < M; r = r + 1u) {
        let oy = ty * M + r;
        // Pixel 4q + c of the row: column (4q + c) % M of tile (4q + c) / M.
        //@unroll q < m
        {
            let ox = x0 + q * 4u;
            if (oy < params.h_out && ox < params.w_out) {
                let e = (co * params.h_out + oy) * params.w_out + ox;
                var x: vec4<f32>;
                //@unroll c < 4
                {
                    const p = q * 4u + c;
                    x[c] = y[p % M][r][p / M] + b;
                }
                //@end
                // One vec4 load of the residual (e and r_sample are multiples of 4, as w_out
                // is), added as `fused` adds it: the same bits.
                if (params.residual == 1u) {
                    x = x + residual4((sample * params.r_sample + e) / 4u);
                }
                var v: vec4<f32>;
                //@unroll c < 4
                v[c] = drop_out(e + c, co, sample, activation(ACT, x[c]));
                //@end
                dst[(out_sample + e) / 4u] = v;
            }
        }
        //@end
    }
}
