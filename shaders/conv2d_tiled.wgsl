// conv2d_tiled: the same convolution as conv2d.wgsl (same parameters, bindings and fused
// epilogue), computed as an implicit GEMM for GPUs:
//
//   out[co, m] = sum_kk w[kk, co] * patch[kk, m],   m = oy * w_out + ox (M = h_out * w_out),
//   kk = (ci * K + ky) * K + kx (c_in * K * K of them), patch[kk, m] = in[ci, iy, ix]
//
// with iy, ix, the padding, the nearest 2x upsample of `src_a` and the concatenated skip
// `src_b` exactly as in conv2d.wgsl; neither the patches nor the upsampled input are stored.
//
// Work split: a workgroup computes BM = 16 TM output pixels (flat over rows, so narrow layers
// fill it too) of BN output channels (16 to 128, from the layer's width): PX x CH = 16 x
// BN / TN invocations, invocation (x, y) holding a register tile of TM pixels (TM x..TM x +
// TM - 1) of TN channels (TN y..), TM x TN / 4 vec4 accumulators; TM and TN are 4 or 8, from
// the device's profile (RegisterTile). The K dimension is walked BK = 16 at a time: the
// workgroup stages the BK x BM patch tile (as vec4s of 4 pixels) and the BK x BN weight tile
// (vec4s of 4 channels) in workgroup memory (16 KiB at most, WebGPU's default limit), one
// barrier, then per row of the tiles TM / 4 vec4s of the one and TN / 4 of the other and
// TM x TN / 4 vec4 FMAs per invocation, another barrier. Each invocation fills the same
// pixel columns of the patch tile on every step (COLS of them where the workgroup has fewer
// invocations than BM pixels; so their coordinates are computed once, and the im2col
// coordinates of its rows are stepped, not divided out) and TN / 4 vec4s of the weight tile.
// Each channel's TM pixels go out as vec4s where the output planes start on vec4s
// (`vec4_out`: h_out w_out a multiple of 4).
// Neighbouring invocations read neighbouring pixels of a plane and store neighbouring pixels of
// an output plane (coalesced); those of one y read the same weights (a broadcast).
//
// Weights are packed [kk][co] as vec4s of 4 channels (or, where all are f16, each vec4 as two
// words of f16 pairs read with unpack2x16float), kk padded with zeros to a multiple of BK
// and co to a multiple of BN (`groups` vec4s per row), so that the tile loads need no bounds.
// Workgroup (PX, CH, 1); dispatch (tiles_x, rows, zblocks x samples): the ceil(M / BM) pixel
// blocks on a 2-D grid (block wid.y * tiles_x + wid.x, tiles_x at most 65535, workgroups past
// the last block return at once), zblocks = c_out padded / BN channel blocks per sample on z.
// Sample s of a batch reads src_a, src_b and residual at s * a_sample, ... (0 for a tensor
// all samples share) and writes dst at s * c_out * M.

{{ philox }}

const K: u32 = {{ k }};
const KK: u32 = K * K;
const STRIDE: u32 = {{ stride }};
const PAD: u32 = {{ pad }};
const UPSAMPLE: u32 = {{ upsample }};
const REFLECT: u32 = {{ reflect }};
// 1 where the conv reads a concatenated skip from src_b.
const SKIP: u32 = {{ skip }};
// 1 where the layer drops out: only then is the Philox code compiled in.
const DROPOUT: u32 = {{ dropout }};
// The register tile: pixels and channels an invocation accumulates.
const TM: u32 = {{ tm }};
const TN: u32 = {{ tn }};
const PX: u32 = 16u;
const BM: u32 = PX * TM;
const BN: u32 = {{ bn }};
const BK: u32 = 16u;
const CH: u32 = BN / TN;
const THREADS: u32 = PX * CH;
// vec4s a row of the patch tile and of the weight tile holds, and an invocation's share.
const MQ: u32 = BM / 4u;
const NQ: u32 = BN / 4u;
const TMQ: u32 = TM / 4u;
const TNQ: u32 = TN / 4u;
// The patch tile's columns each invocation fills (several where THREADS < BM), the rows it
// fills in each and the rows between them (THREADS / BM where THREADS >= BM).
const COLS: u32 = {{ cols }};
const A_STEP: u32 = {{ a_step }};
const A_ROWS: u32 = BK / A_STEP;
// Weight tile vec4s each invocation loads per step (BK x NQ of them).
const W_LOADS: u32 = BK * NQ / THREADS;

{{ conv_common }}

{{ pass_info }}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> pass_info: PassInfo;
@group(0) @binding(2) var<storage, read> src_a: array<f32>;
@group(0) @binding(3) var<storage, read> src_b: array<f32>;
//@if halfw
// All f16: each vec4 of 4 channels as two words of f16 pairs (half the bytes, the same values).
@group(0) @binding(4) var<storage, read> weights: array<vec2<u32>>;
fn weight(i: u32) -> vec4<f32> {
    let p = weights[i];
    return vec4<f32>(unpack2x16float(p.x), unpack2x16float(p.y));
}
//@else
@group(0) @binding(4) var<storage, read> weights: array<vec4<f32>>;
fn weight(i: u32) -> vec4<f32> {
    return weights[i];
}
//@end
@group(0) @binding(5) var<storage, read> bias: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> residual: array<f32>;
//@if vec4_out
@group(0) @binding(7) var<storage, read_write> dst: array<vec4<f32>>;
// Stores the 4 pixels from flat element `at` (a multiple of 4 here, as M is) of which `left`
// are inside the output plane.
fn store(at: u32, left: u32, v: vec4<f32>) {
    if (left >= 4u) {
        dst[at / 4u] = v;
    }
}
//@else
@group(0) @binding(7) var<storage, read_write> dst: array<f32>;
fn store(at: u32, left: u32, v: vec4<f32>) {
    for (var i = 0u; i < min(left, 4u); i = i + 1u) {
        dst[at + i] = v[i];
    }
}
//@end

fn residual_at(sample: u32, e: u32) -> f32 {
    return residual[sample * params.r_sample + e];
}

// [kk][pixel quad] and [kk][channel quad].
var<workgroup> patch_tile: array<vec4<f32>, BK * MQ>;
var<workgroup> weight_tile: array<vec4<f32>, BK * NQ>;

// The patch entry of input channel `ci`, tap `tap` (ky * K + kx) for the output pixel whose
// top-left tap is (iy0, ix0); 0 past the last channel, in the zero padding, and for a pixel
// past the output (`valid` false). `plane_in` and `plane_a` are the input's and src_a's
// channel planes.
fn patch_entry(ci_row: u32, tap: u32, iy0: i32, ix0: i32, valid: bool, a_off: u32, b_off: u32,
               plane_in: u32, plane_a: u32) -> f32 {
    let ci = min(ci_row, params.c_in - 1u);
    let h_in = i32(params.h_in);
    let w_in = i32(params.w_in);
    let iy = fold(iy0 + i32(tap / K), h_in);
    let ix = fold(ix0 + i32(tap % K), w_in);
    let inside = valid && ci_row < params.c_in && iy >= 0 && iy < h_in && ix >= 0 && ix < w_in;
    let y = u32(clamp(iy, 0, h_in - 1));
    let x = u32(clamp(ix, 0, w_in - 1));
    var v: f32;
    if (SKIP == 1u && ci >= params.c_a) {
        v = src_b[b_off + (ci - params.c_a) * plane_in + y * params.w_in + x];
    } else {
        v = src_a[a_off + ci * plane_a + (y >> UPSAMPLE) * params.w_a + (x >> UPSAMPLE)];
    }
    return select(0.0, v, inside);
}

@compute @workgroup_size(PX, CH, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let m_total = params.h_out * params.w_out;
    // Pixel block, channel block and batch sample of this workgroup.
    let block = wid.y * params.tiles_x + wid.x;
    let m0 = block * BM;
    if (m0 >= m_total) {
        return;
    }
    let cblock = wid.z % params.zblocks;
    let sample = wid.z / params.zblocks;
    // Its weight set (a Winograd GEMM's transformed tap; else 0).
    // (the samples dispatched are wsets runs of n, one per set)
    let wset = sample / max(grid.z / params.zblocks / params.wsets, 1u);
    let a_off = sample * params.a_sample;
    let b_off = sample * params.b_sample;
    // The first of this invocation's TN / 4 channel quads.
    let quad = (cblock * CH + lid.y) * TNQ;

    // The pixel columns of the patch tile this invocation fills on every step.
    var iy0: array<i32, COLS>;
    var ix0: array<i32, COLS>;
    var valid: array<bool, COLS>;
    for (var c = 0u; c < COLS; c = c + 1u) {
        let m = m0 + li % BM + c * THREADS;
        let mc = min(m, m_total - 1u);
        iy0[c] = i32((mc / params.w_out) * STRIDE) - i32(PAD);
        ix0[c] = i32((mc % params.w_out) * STRIDE) - i32(PAD);
        valid[c] = m < m_total;
    }

    var acc: array<vec4<f32>, TM * TNQ>;
    for (var t = 0u; t < TNQ; t = t + 1u) {
        let b = bias[quad + t];
        for (var i = 0u; i < TM; i = i + 1u) {
            acc[i * TNQ + t] = b;
        }
    }
    let k_total = params.c_in * KK;
    let plane_in = params.h_in * params.w_in;
    let plane_a = params.h_a * params.w_a;
    // The im2col coordinates (input channel, tap) of each patch row this invocation loads,
    // computed once and then stepped by BK rows per step: no division in the K loop.
    var ci_of: array<u32, A_ROWS>;
    var tap_of: array<u32, A_ROWS>;
    for (var i = 0u; i < A_ROWS; i = i + 1u) {
        let r = li / BM + i * A_STEP;
        ci_of[i] = r / KK;
        tap_of[i] = r % KK;
    }
    for (var k0 = 0u; k0 < k_total; k0 = k0 + BK) {
        for (var i = 0u; i < A_ROWS; i = i + 1u) {
            let r = li / BM + i * A_STEP;
            for (var c = 0u; c < COLS; c = c + 1u) {
                let col = li % BM + c * THREADS;
                patch_tile[r * MQ + col / 4u][col % 4u] = patch_entry(
                    ci_of[i], tap_of[i], iy0[c], ix0[c], valid[c], a_off, b_off, plane_in, plane_a);
            }
            // Row kk + BK: BK / KK channels and BK % KK taps on, carrying into the channel.
            var tap = tap_of[i] + BK % KK;
            var ci = ci_of[i] + BK / KK;
            if (tap >= KK) {
                tap = tap - KK;
                ci = ci + 1u;
            }
            tap_of[i] = tap;
            ci_of[i] = ci;
        }
        for (var j = 0u; j < W_LOADS; j = j + 1u) {
            let e = li + j * THREADS;
            weight_tile[e] =
                weight((wset * k_total + k0 + e / NQ) * params.groups + cblock * NQ + e % NQ);
        }
        workgroupBarrier();
        for (var kk = 0u; kk < BK; kk = kk + 1u) {
            var w: array<vec4<f32>, TNQ>;
            for (var t = 0u; t < TNQ; t = t + 1u) {
                w[t] = weight_tile[kk * NQ + lid.y * TNQ + t];
            }
            for (var p = 0u; p < TMQ; p = p + 1u) {
                let a = patch_tile[kk * MQ + lid.x * TMQ + p];
                for (var i = 0u; i < 4u; i = i + 1u) {
                    for (var t = 0u; t < TNQ; t = t + 1u) {
                        let at = (p * 4u + i) * TNQ + t;
                        acc[at] = fma(vec4<f32>(a[i]), w[t], acc[at]);
                    }
                }
            }
        }
        workgroupBarrier();
    }

    // Each channel's TM pixels are neighbours in its output plane: vec4 stores where every
    // plane starts on a vec4 (M a multiple of 4, VEC4_OUT), else one store per pixel.
    let p0 = m0 + lid.x * TM;
    let out_base = sample * params.c_out * m_total;
    for (var t = 0u; t < TNQ; t = t + 1u) {
        for (var j = 0u; j < 4u; j = j + 1u) {
            let co = (quad + t) * 4u + j;
            if (co < params.c_out) {
                for (var p = 0u; p < TMQ; p = p + 1u) {
                    let first = p0 + p * 4u;
                    var v: vec4<f32>;
                    for (var i = 0u; i < 4u; i = i + 1u) {
                        v[i] = fused(co * m_total + first + i, co, sample, acc[(p * 4u + i) * TNQ + t][j]);
                    }
                    store(out_base + co * m_total + first, m_total - min(first, m_total), v);
                }
            }
        }
    }
}
