// winograd_input: the input transform of a Winograd F(MxM, 3x3) conv (src/kernels/winograd.rs).
//
//   V[p][ci][ty][tx] = (B^T d B)[xi][nu],  p = xi * N + nu,  N = M + 2,
//   d = the N x N input patch of tile (ty, tx): rows ty * M - 1 .., columns tx * M - 1 ..
//
// The patch is read as conv2d.wgsl reads its rows: channels 0..c_a from `src_a` (through a
// nearest 2x upsample when UPSAMPLE = 1), c_a..c_in from `src_b` (the skip), padded by one
// with zeros or by reflection. Every row the conv reads is whole vec4s (the layer's width,
// and the source's where upsampled, are multiples of 4), so a row is loaded four columns a
// load. `in_tf` (generated from B^T in winograd.rs) is the 1-D transform.
//
// One invocation computes 4 neighbouring tiles of one channel and tile row, so that each of
// its NN outputs is one vec4 (the 4 tiles), stored at vec4 index
//   p * (c_in * tile_plane + BLOCK_PAD)
//     + ci * tile_plane + sample * sample_plane + ty * tile_cols / 4 + tx / 4
// of `dst` (tile_plane: every sample's grid of one channel, the samples' grids one under the
// other), so that the GEMM of transformed tap p, a 1x1 conv over that image, serves every
// sample of the batch with each weight it loads. BLOCK_PAD vec4s after each tap's block keep
// the NN stores of an invocation out of one cache set (winograd::BLOCK_PAD). `dst` is a
// storage buffer, or (VTEX, with ATEX) a texture of 2^VTEX_SHIFT texels a row that the GEMM
// reads with textureLoad (texel i = vec4 i). tile_cols is a multiple of 4; tiles past the
// layer's edge are computed from clamped, zero-weighted reads and never used.
// Params (src/kernels/conv2d.rs): c_a, c_in, h_in, w_in, h_a, w_a, a_sample, b_sample as in
// conv2d; tiles_x: workgroups along x of the dispatch grid; zblocks: tile rows; tile_cols;
// tile_plane: vec4s of one channel's plane (every sample's); sample_plane: vec4s of one
// sample's grid in it (padded to the GEMM's whole rows).
// Dispatch (tiles_x, rows of the grid, samples): a grid of one sample's channels and 4 tiles a
// step of z, whose invocations take channel, sample and 4 tiles in the order of the stores;
// workgroups of 64 invocations.

{{ philox }}

{{ pass_info }}

const M: u32 = {{ m }};
const N: u32 = {{ n }};
const NN: u32 = N * N;
// Entries of one loaded row: the 4 tiles' 4M columns and one on either side.
const ROW: u32 = 4u * M + 2u;
// Vec4s loaded per row for part 0 (half as many columns where upsampled) and part 1.
const SPAN0: u32 = {{ span0 }};
const SPAN1: u32 = {{ span1 }};
const UPSAMPLE: u32 = {{ upsample }};
const REFLECT: u32 = {{ reflect }};
const DROPOUT: u32 = 0u;
const BLOCK_PAD: u32 = {{ block_pad }};

{{ conv_common }}

{{ transforms }}

@group(0) @binding(0) var<uniform> params: Params;
// The inputs as vec4s: storage buffers, or (ATEX) the textures they were copied into,
// texel i = vec4 i, 2^ATEX_SHIFT texels a row, where storage loads are slow.
//@if atex
@group(0) @binding(1) var src_a: texture_2d<f32>;
@group(0) @binding(2) var src_b: texture_2d<f32>;
const ATEX_SHIFT: u32 = {{ atex_shift }};
fn load_a(i: u32) -> vec4<f32> {
    return textureLoad(src_a, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
fn load_b(i: u32) -> vec4<f32> {
    return textureLoad(src_b, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
//@else
@group(0) @binding(1) var<storage, read> src_a: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> src_b: array<vec4<f32>>;
fn load_a(i: u32) -> vec4<f32> {
    return src_a[i];
}
fn load_b(i: u32) -> vec4<f32> {
    return src_b[i];
}
//@end
//@if vtex
@group(0) @binding(3) var dst: texture_storage_2d<rgba32float, write>;
const VTEX_SHIFT: u32 = {{ vtex_shift }};
fn put(i: u32, v: vec4<f32>) {
    textureStore(dst, vec2<u32>(i & ((1u << VTEX_SHIFT) - 1u), i >> VTEX_SHIFT), v);
}
//@else
@group(0) @binding(3) var<storage, read_write> dst: array<vec4<f32>>;
fn put(i: u32, v: vec4<f32>) {
    dst[i] = v;
}
//@end
// Declared for conv_common's epilogue, which this kernel does not call (not bound).
@group(0) @binding(4) var<uniform> pass_info: PassInfo;
fn residual_at(sample: u32, e: u32) -> f32 {
    return 0.0;
}

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let quads = params.tile_cols / 4u;
    let per_sample = params.zblocks * quads;
    // The grid holds one sample's invocations a step of z, for the grid.z samples dispatched;
    // they are taken channel, then sample, then tile: the order of the stores.
    let per_channel = grid.z * per_sample;
    let item = ((wid.z * grid.y + wid.y) * params.tiles_x + wid.x) * 64u + lid.x;
    if (item >= params.c_in * per_channel) {
        return;
    }
    let ci = item / per_channel;
    let sample = (item % per_channel) / per_sample;
    let ty = (item % per_sample) / quads;
    let tq = item % quads;
    // The first output column of the 4 tiles; row entry j is input column x0 - 1 + j.
    let x0 = tq * 4u * M;
    let h_in = i32(params.h_in);

    var rows: array<array<f32, ROW>, N>;
    // Part 1 only where the conv has a skip (channels c_a..c_in from src_b). Without one the
    // branch is on a constant and the compiler drops part 1, whose loads lavapipe would run
    // masked beside part 0's (it runs both sides of a branch whose lanes may differ); naga
    // keeps it, so that src_b stays in the pipeline's layout. (A `SKIP == 0u || ci < c_a`
    // made the convs with a skip up to 12% slower on Mesa 25.)
    //@unroll i < n
    {
        let iy_signed = fold(i32(ty * M + i) - 1, h_in);
        let iy = u32(clamp(iy_signed, 0, h_in - 1));
        let ym = select(0.0, 1.0, iy_signed >= 0 && iy_signed < h_in);
        //@if skip
        let part0 = ci < params.c_a;
        //@else
        let part0 = true;
        //@end
        if (part0) {
            // Loaded from the vec4 before the one holding source column x0 >> UPSAMPLE.
            let wq = i32(params.w_a / 4u);
            let base = (sample * params.a_sample + ci * params.h_a * params.w_a + (iy >> UPSAMPLE) * params.w_a) / 4u;
            let q0 = i32((x0 >> UPSAMPLE) / 4u) - 1;
            var q: array<vec4<f32>, SPAN0>;
            //@unroll t < span0
            {
                let qt = q0 + i32(t);
                q[t] = load_a(base + u32(clamp(qt, 0, wq - 1))) * select(0.0, ym, qt >= 0 && qt < wq);
            }
            //@end
            // Entry j: source column (x0 - 1 + j) >> UPSAMPLE, 4 + ((j - 1) >> UPSAMPLE) from
            // the first loaded column.
            //@unroll j < row
            {
                const rel = u32(4 + ((i32(j) - 1) >> UPSAMPLE));
                rows[i][j] = q[rel / 4u][rel % 4u];
            }
            //@end
        } else {
            let wq = i32(params.w_in / 4u);
            let base = (sample * params.b_sample + (ci - params.c_a) * params.h_in * params.w_in + iy * params.w_in) / 4u;
            let q0 = i32(x0 / 4u) - 1;
            var q: array<vec4<f32>, SPAN1>;
            //@unroll t < span1
            {
                let qt = q0 + i32(t);
                q[t] = load_b(base + u32(clamp(qt, 0, wq - 1))) * select(0.0, ym, qt >= 0 && qt < wq);
            }
            //@end
            //@unroll j < row
            {
                const rel = 3u + j;
                rows[i][j] = q[rel / 4u][rel % 4u];
            }
            //@end
        }
        // Reflection: column -1 is column 1, column w_in is column w_in - 2 (both two entries
        // away in the loaded row).
        if (REFLECT == 1u) {
            rows[i][0] = select(rows[i][0], rows[i][2], x0 == 0u);
            //@unroll j < row
            if (j >= 2u) {
                rows[i][j] = select(rows[i][j], rows[i][max(j, 2u) - 2u], x0 + j == params.w_in + 1u);
            }
            //@end
        }
    }
    //@end

    // Tile k of the 4: B^T d along each row, then down each column.
    var v: array<array<vec4<f32>, N>, N>;
    //@unroll k < 4
    {
        var x: array<array<f32, N>, N>;
        //@unroll i < n
        {
            var d: array<f32, N>;
            //@unroll c < n
            d[c] = rows[i][k * M + c];
            //@end
            x[i] = in_tf(d);
        }
        //@end
        //@unroll nu < n
        {
            var col: array<f32, N>;
            //@unroll i < n
            col[i] = x[i][nu];
            //@end
            let t = in_tf(col);
            //@unroll xi < n
            v[xi][nu][k] = t[xi];
            //@end
        }
        //@end
    }
    //@end
    let block = params.c_in * params.tile_plane + BLOCK_PAD;
    let at = ci * params.tile_plane + sample * params.sample_plane + ty * quads + tq;
    //@unroll xi < n
    //@unroll nu < n
    put((xi * N + nu) * block + at, v[xi][nu]);
    //@end
    //@end
}
