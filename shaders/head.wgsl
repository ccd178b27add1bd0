// head: the full-resolution output conv (3x3, reflection padding, c_in -> 2 channels, no
// activation), the depth and scale activations, and the Welford update of docs/specification.md section 5,
// fused: per pixel d = depth_act(o0), b = scale_act(o1), v = c * b^2, folded into `acc`
// (read once and written once per batch). Nothing else is written.
// depth_act: 0 identity, 1 softplus, 2 exp, 3 sigmoid_range(lo, hi) = lo + (hi - lo) * sigmoid.
// scale_act: 0 exp, 1 softplus. softplus(x) = max(x, 0) + log(1 + exp(-|x|)).
// A batch of MC samples: src holds pass_info.samples tensors of c_in planes, folded in order
// as passes count, count + 1, ...
// Bindings: 0 params, 1 pass_info (count k = 1-based pass), 2 src (c_in planes of h * w),
// 3 weights ([ci][ky][kx] vec2: out channel 0, 1), 4 acc (3 planes of h * w).
// Workgroup WG (WORKGROUP_1D); an invocation computes P consecutive pixels of one row (lanes over
// neighbouring groups of P). Lavapipe (Mesa 22.3) loads from a storage buffer one lane at a
// time even where all lanes read one address, so each weight load is shared by P pixels and
// each loaded column by up to 3 of them, and rows are loaded as vec4s where they can be (QUADS).

{{ welford }}

{{ grid }}

struct Params {
    c_in: u32,
    h: u32,
    w: u32,
    depth_act: u32,
    scale_act: u32,
    bias0: f32,
    bias1: f32,
    range_lo: f32,
    range_hi: f32,
    aleatoric_c: f32,
    // Elements between two samples of src: c_in * h * w, or 0 where every sample reads one
    // tensor (dropout off: the head is the only repeated op).
    src_sample: u32,
    // log2 of the weight texture's width (TEX).
    wtex_shift: u32,
}

{{ pass_info }}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> pass_info: PassInfo;
// Viewed as vec4s where rows are whole pairs of them (QUADS: w % 8 == 0, P = 8); there, where
// storage loads are slow (TEX), the input is read from a texture it was copied into (texel i
// = vec4 i, 2^ATEX_SHIFT texels a row) and the weights from one of a texel per tap (.xy).
//@if quads
//@if tex
@group(0) @binding(2) var src: texture_2d<f32>;
const ATEX_SHIFT: u32 = {{ atex_shift }};
fn src4(i: u32) -> vec4<f32> {
    return textureLoad(src, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
//@else
@group(0) @binding(2) var<storage, read> src: array<vec4<f32>>;
fn src4(i: u32) -> vec4<f32> {
    return src[i];
}
//@end
//@else
@group(0) @binding(2) var<storage, read> src: array<f32>;
//@end
//@if tex
@group(0) @binding(3) var weights: texture_2d<f32>;
fn weight(i: u32) -> vec2<f32> {
    let x = i & ((1u << params.wtex_shift) - 1u);
    return textureLoad(weights, vec2<u32>(x, i >> params.wtex_shift), 0).xy;
}
//@else
//@if halfw
// All f16: a pair a word (unpack2x16float), half the bytes, the same values.
@group(0) @binding(3) var<storage, read> weights: array<u32>;
fn weight(i: u32) -> vec2<f32> {
    return unpack2x16float(weights[i]);
}
//@else
@group(0) @binding(3) var<storage, read> weights: array<vec2<f32>>;
fn weight(i: u32) -> vec2<f32> {
    return weights[i];
}
//@end
//@end
@group(0) @binding(4) var<storage, read_write> acc: array<f32>;

fn reflect_index(i: i32, n: i32) -> u32 {
    var r = abs(i);
    if (r >= n) {
        r = 2 * (n - 1) - r;
    }
    return u32(r);
}

// Column x0 - 1 + j, the j-th of the COLS an invocation from x0 reads: reflected, then
// clamped for the columns of pixels past the row's end (not stored).
fn column(x0: u32, j: u32) -> u32 {
    return min(reflect_index(i32(x0 + j) - 1, i32(params.w)), params.w - 1u);
}

fn softplus(x: f32) -> f32 {
    return max(x, 0.0) + log(1.0 + exp(-abs(x)));
}

const P: u32 = {{ pixels }};
// Columns x0 - 1 .. x0 + P of the P pixels.
const COLS: u32 = {{ cols }};

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let plane = params.h * params.w;
    let groups = (params.w + P - 1u) / P;
    let g = flat_index(gid, grid);
    if (g >= groups * params.h) {
        return;
    }
    let y = g / groups;
    let x0 = (g % groups) * P;
    // The columns it reads (`column`); with `quads` only the two edge columns load alone.
    //@if quads
    let col_left = column(x0, 0u);
    let col_right = column(x0, COLS - 1u);
    //@else
    //@unroll j < cols
    let col@j = column(x0, j);
    //@end
    //@end
    //@unroll k < 3
    let row@k = reflect_index(i32(y + k) - 1, i32(params.h)) * params.w;
    //@end
    // Each pixel's Welford state stays in registers while the real samples of a batch are
    // folded in, in pass order (consecutive passes): loaded and stored once per batch, not
    // once per sample. Pixels past the row's end hold a clamped pixel's state and store
    // nothing.
    //@unroll p < pixels
    var st@p = welford_load(min(y * params.w + x0 + p, plane - 1u), plane);
    //@end
    for (var s = 0u; s < pass_info.samples; s = s + 1u) {
    let src_off = s * params.src_sample;
    // The taps and the pixels are unrolled, leaving one loop (over input channels): lavapipe
    // pays mask bookkeeping on every trip of every loop level.
    //@unroll p < pixels
    var o@p = vec2<f32>(params.bias0, params.bias1);
    //@end
    for (var ci = 0u; ci < params.c_in; ci = ci + 1u) {
        let base = src_off + ci * plane;
        //@unroll ky < 3
        {
            var v: array<f32, COLS>;
            //@if quads
            // Columns x0 .. x0 + P - 1 as P / 4 vec4s, the reflected edge columns x0 - 1 and
            // x0 + P as one component each: P / 4 + 2 loads instead of P + 2, each a loop over
            // the lanes on lavapipe.
            {
                let at = (base + row@ky + x0) / 4u;
                let left = base + row@ky + col_left;
                let right = base + row@ky + col_right;
                v[0] = src4(left / 4u)[left % 4u];
                //@unroll j < quads_n
                {
                    let a = src4(at + j);
                    //@unroll c < 4
                    v[j * 4u + c + 1u] = a[c];
                    //@end
                }
                //@end
                v[COLS - 1u] = src4(right / 4u)[right % 4u];
            }
            //@else
            //@unroll j < cols
            v[j] = src[base + row@ky + col@j];
            //@end
            //@end
            //@unroll kx < 3
            {
                let wv = weight(ci * 9u + ky * 3u + kx);
                //@unroll p < pixels
                o@p = fma(vec2<f32>(v[p + kx]), wv, o@p);
                //@end
            }
            //@end
        }
        //@end
    }
    //@unroll p < pixels
    st@p = finish(st@p, pass_info.count + s, o@p);
    //@end
    }
    //@unroll p < pixels
    if (x0 + p < params.w) {
        welford_store(y * params.w + x0 + p, plane, st@p);
    }
    //@end
}

// The activations of a pixel's two outputs `o`, folded into its Welford state as pass
// `count`.
fn finish(state: vec3<f32>, count: u32, o: vec2<f32>) -> vec3<f32> {
    var d = o.x;
    if (params.depth_act == 1u) {
        d = softplus(o.x);
    } else if (params.depth_act == 2u) {
        d = exp(o.x);
    } else if (params.depth_act == 3u) {
        d = params.range_lo + (params.range_hi - params.range_lo) / (1.0 + exp(-o.x));
    }
    var b = exp(o.y);
    if (params.scale_act == 1u) {
        b = softplus(o.y);
    }
    return welford_step(state, count, d, params.aleatoric_c * b * b);
}
