// conv2d: one convolution layer of the network with everything that follows it fused in.
//
//   out[co, oy, ox] = drop(act(bias[co] + sum_{ci,ky,kx} w[co, ci, ky, kx] * in[ci, iy, ix]
//                              (+ residual[co, oy, ox])))
//   iy = oy * STRIDE + ky - PAD, ix = ox * STRIDE + kx - PAD, padded with zeros or by
//   reflection. `in` is never stored: channels 0..c_a come from `src_a`, read through a
//   nearest 2x upsample when UPSAMPLE = 1, channels c_a..c_in from `src_b` (the skip of a
//   concatenation) at the conv's input size. Tensors are NCHW f32, B samples one after another.
//
// Work split: a workgroup computes TILE consecutive pixels of ROWS output rows (workgroup_id
// x: tile, y: block of rows) for SETS x WG groups of LANE_CH output channels (z: block of
// groups, then sample; lane: SETS groups WG apart). LANE_CH is 4 (vec4), or 2 or 1 where the
// layer has fewer groups than lanes; SETS is 2 where each activation a lane is handed should
// feed twice the multiply-adds (see SETS), else 1. All lanes read the same activations and
// neighbouring weights. Per input channel and kernel row a lane loads its K weights once
// for all ROWS x TILE pixels, and per output row ROW = (TILE - 1) * STRIDE + K activations,
// reused by every kx (a 1x1 conv reads only the TILE columns its pixels use, COL_STEP apart).
//
// Row loads: lavapipe turns every storage access into a loop over the lanes, so with fixed-size
// subgroups (`subgroups`) each lane loads every WG-th activation of a row and subgroupBroadcast
// hands them round; where rows are whole vec4s the loads take a vec4 a trip (`quad_rows`), and
// the outputs are stored 4 pixels at a time (`quads_out`), which also halves the code to compile.
//
// Bindings: 0 params (uniform), 1 pass_info (uniform: pass index and seed of the batch's
// first sample), 2 src_a, 3 src_b, 4 weights ([ci][ky][kx][group] W, zero-padded past
// c_out; a buffer or a texture), 5 bias ([group] W), 6 residual, 7 dst. Unused inputs get a dummy buffer.
// Sample s reads src_a, src_b and residual at s * a_sample, ... (0 for a tensor of the
// deterministic prefix that all samples share), writes dst at s * c_out * h_out * w_out, and
// draws the masks of pass pass_info.index + s.
// Workgroup WG x 1 x 1. Dispatch (tiles_x, ceil(h_out / ROWS), zblocks x samples), zblocks =
// ceil(groups / (SETS x WG)). Lanes past groups compute a clamped channel group and store
// nothing (no early return before the stores: the subgroup broadcasts need every lane). Rows
// past h_out and pixels past w_out are computed from clamped addresses and not stored.
// No branches in the hot loop (lavapipe runs both sides of every branch): the skip input has a
// loop of its own (`parts`), and the Philox code is compiled in only where the layer drops out
// (DROPOUT). Activation and the dropout mode (1 element, 2 channel) are runtime parameters
// of the epilogue, and so is the residual where the layer drops out, so layers that differ
// only in them share a pipeline (without dropout, STORE_ACT tells a residual apart). Dropout
// follows docs/specification.md section 4: element index = flat NCHW index of one sample's
// output (channel mode: co), counter (element, site, pass, 0).

{{ philox }}

const K: u32 = {{ k }};
const STRIDE: u32 = {{ stride }};
// Input columns between two entries of a row: STRIDE for a 1x1 conv, else 1.
const COL_STEP: u32 = {{ colstep }};
const PAD: u32 = {{ pad }};
// Vec4s a row load takes before the one that holds the tile's first pixel (QUAD_ROWS): one
// where the conv pads (it covers up to 4 padding columns), none for an unpadded 1x1 conv, so
// that a Winograd GEMM's 32 columns are the 8 vec4s of one trip of 8 lanes.
const QBEFORE: u32 = {{ qbefore }};
const TILE: u32 = {{ tile }};
const ROWS: u32 = {{ rows }};
const ROW: u32 = {{ row }};
const UPSAMPLE: u32 = {{ upsample }};
const REFLECT: u32 = {{ reflect }};
const WG: u32 = {{ workgroup }};
const CHUNKS: u32 = {{ chunks }};
// Row loads of vec4s (QUAD_ROWS): lanes that share a row's loads (WG with subgroups, else
// 1), the trips of the lane loop for part 0 and part 1, and the larger.
const LOADERS: u32 = {{ loaders }};
const QCHUNKS0: u32 = {{ qchunks0 }};
const QCHUNKS1: u32 = {{ qchunks1 }};
const QCHUNKS: u32 = max(QCHUNKS0, QCHUNKS1);
const LANE_CH: u32 = {{ lanech }};
// Channel groups a lane computes, WG apart: 2 for the 1x1 convs wide enough (a Winograd GEMM
// multiplies each broadcast activation by LANE_CH weights only, and the broadcasts and loads,
// not the multiply-adds, were most of its time), else 1.
const SETS: u32 = {{ sets }};
// Input channels a trip of the channel loop: 1x1 convs take up to 4 (CSTEP dividing c_a and
// c_b), so that each spilled accumulator is loaded and stored once for CSTEP multiply-adds
// instead of one (as a 3x3 conv's K taps); 1 for larger kernels.
const CSTEP: u32 = {{ cstep }};
// 1 where the layer drops out: only then is the Philox code compiled in.
const DROPOUT: u32 = {{ dropout }};
// 1 where the layer's epilogue is its activation alone (no dropout, no residual): the stores
// apply it, and the epilogue loop, which loads every output back from storage (lavapipe's
// slowest loads), is compiled out. The residual's loads and the Philox code stay in the loop:
// a copy of them at every store made the pipelines 1.5x slower to compile.
const STORE_ACT: u32 = {{ store_act }};
// The activation the stores apply where STORE_ACT (0 none, 1 ReLU, 2 ELU, as params.act): a
// constant, so that each store compiles that one alone.
const STORED_ACT: u32 = {{ stored_act }};
// The channels of one lane: vec4<f32>, vec2<f32> or f32.
alias W = {{ wtype }};

// Component i of a lane's channels.
fn channel(v: W, i: u32) -> f32 {
    return {{ channel }};
}

{{ conv_common }}

{{ pass_info }}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> pass_info: PassInfo;
// Viewed as vec4s where the row loads take 4 columns a trip (QUAD_ROWS).
// Or (ATEX) through textures the inputs were copied into, texel i = vec4 i, 2^ATEX_SHIFT
// texels a row, where storage loads are slow.
//@if quad_rows
//@if atex
@group(0) @binding(2) var src_a: texture_2d<f32>;
@group(0) @binding(3) var src_b: texture_2d<f32>;
const ATEX_SHIFT: u32 = {{ atex_shift }};
fn load_a(i: u32) -> vec4<f32> {
    return textureLoad(src_a, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
fn load_b(i: u32) -> vec4<f32> {
    return textureLoad(src_b, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
//@else
@group(0) @binding(2) var<storage, read> src_a: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> src_b: array<vec4<f32>>;
fn load_a(i: u32) -> vec4<f32> {
    return src_a[i];
}
fn load_b(i: u32) -> vec4<f32> {
    return src_b[i];
}
//@end
//@else
@group(0) @binding(2) var<storage, read> src_a: array<f32>;
@group(0) @binding(3) var<storage, read> src_b: array<f32>;
//@end
// The weights: a storage buffer of W, or (WTEX) an rgba32float texture of one texel per W,
// 2^wtex_shift texels a row, read with textureLoad where storage loads are slow, or (HALFW)
// a storage buffer of f16 pairs where every value is an f16 (half the bytes, the same values).
//@if wtex
@group(0) @binding(4) var weights: texture_2d<f32>;
fn weight(i: u32) -> W {
    let x = i & ((1u << params.wtex_shift) - 1u);
    let t = textureLoad(weights, vec2<u32>(x, i >> params.wtex_shift), 0);
    return {{ texel }};
}
//@else
//@if halfw
@group(0) @binding(4) var<storage, read> weights: array<{{ half_word }}>;
fn weight(i: u32) -> W {
    {{ half_load }}
}
//@else
@group(0) @binding(4) var<storage, read> weights: array<W>;
fn weight(i: u32) -> W {
    return weights[i];
}
//@end
//@end
@group(0) @binding(5) var<storage, read> bias: array<W>;
// Viewed as vec4s where the outputs are (QUADS_OUT): the residual has the output's shape.
//@if quads_out
@group(0) @binding(6) var<storage, read> residual: array<vec4<f32>>;
//@else
@group(0) @binding(6) var<storage, read> residual: array<f32>;
//@end
// Viewed as vec4s where every output row is a whole number of them (QUADS_OUT), or (DTEX) a
// texture of 2^DTEX_SHIFT texels a row, texel i = vec4 i (a Winograd GEMM's sums, which the
// output transform reads with textureLoad where storage loads are slow).
//@if dtex
@group(0) @binding(7) var dst: texture_storage_2d<rgba32float, write>;
const DTEX_SHIFT: u32 = {{ dtex_shift }};
//@else
//@if quads_out
@group(0) @binding(7) var<storage, read_write> dst: array<vec4<f32>>;
//@else
@group(0) @binding(7) var<storage, read_write> dst: array<f32>;
//@end
//@end

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
    //@if subgroups
    @builtin(subgroup_invocation_id) sid: u32,
    //@end
) {
    // Batch sample `sample` (workgroup_id z: zblocks blocks of channel groups per sample).
    let sample = wid.z / params.zblocks;
    // Its weight set (a Winograd GEMM's transformed tap; else 0): the samples dispatched are
    // wsets runs of n, one per set.
    let wset = sample / max(grid.z / params.zblocks / params.wsets, 1u);
    let lane_group = (wid.z % params.zblocks) * WG * SETS + lid.x;
    let a_off = sample * params.a_sample;
    let b_off = sample * params.b_sample;
    //@unroll h < sets
    let group@h = min(lane_group + h * WG, params.groups - 1u);
    //@end
    let oy0 = wid.y * ROWS;
    let ox0 = wid.x * TILE;

    let w_in = i32(params.w_in);
    //@if quad_rows
    // Rows of whole vec4s (QUAD_ROWS), loaded four columns a trip: with subgroups, lane `sid`
    // loads vec4s sid, sid + WG, ... of the row (LOADERS = WG), without, every lane loads
    // them all (LOADERS = 1); counted from vec4 q0, QBEFORE vec4s before the one that holds
    // the tile's first tap: part 0 in src_a's row (the source row where upsampled), part 1 in
    // src_b's. A vec4 past either end of the row is read clamped and weighted by 0 (a row is
    // whole vec4s: its four columns are all in or all out).
    //@if subgroups
    let loader = sid;
    //@else
    let loader = 0u;
    //@end
    let wq0 = i32(params.w_a / 4u);
    var xq0: array<u32, QCHUNKS0>;
    var xm0: array<f32, QCHUNKS0>;
    //@unroll t < qchunks0
    {
        let q = i32(((ox0 * STRIDE) >> UPSAMPLE) / 4u) - i32(QBEFORE) + i32(t * LOADERS + loader);
        xq0[t] = u32(clamp(q, 0, wq0 - 1));
        xm0[t] = select(0.0, 1.0, q >= 0 && q < wq0);
    }
    //@end
    // (Computed without a skip too, where the dead part-1 loads that keep src_b in the
    // pipeline's layout use them.)
    let wq1 = w_in / 4;
    var xq1: array<u32, QCHUNKS1>;
    var xm1: array<f32, QCHUNKS1>;
    //@unroll t < qchunks1
    {
        let q = i32(ox0 * STRIDE / 4u) - i32(QBEFORE) + i32(t * LOADERS + loader);
        xq1[t] = u32(clamp(q, 0, wq1 - 1));
        xm1[t] = select(0.0, 1.0, q >= 0 && q < wq1);
    }
    //@end
    //@else
    // Input columns of this tile: clamped index and a 0/1 mask for zero padding. With
    // subgroups, lane `sid` holds columns sid, sid + WG, ... of the row (CHUNKS of them);
    // without, every lane holds all ROW.
    //@if subgroups
    var xi: array<u32, CHUNKS>;
    var xm: array<f32, CHUNKS>;
    //@unroll t < chunks
    {
        let ix = fold(i32(ox0 * STRIDE + (t * WG + sid) * COL_STEP) - i32(PAD), w_in);
        xi[t] = u32(clamp(ix, 0, w_in - 1));
        xm[t] = select(0.0, 1.0, ix >= 0 && ix < w_in);
    }
    //@end
    //@else
    var xi: array<u32, ROW>;
    var xm: array<f32, ROW>;
    //@unroll j < row
    {
        let ix = fold(i32(ox0 * STRIDE + j * COL_STEP) - i32(PAD), w_in);
        xi[j] = u32(clamp(ix, 0, w_in - 1));
        xm[j] = select(0.0, 1.0, ix >= 0 && ix < w_in);
    }
    //@end
    //@end
    //@end

    // One named accumulator per output row and pixel (a private array of them ran 10-30%
    // slower).
    // Pixel p = 4q + c of output row r of channel set h is acc@h@r@q@c.
    //@unroll h < sets
    let b@h = bias[group@h];
    //@unroll r < rows
    //@unroll q < quads
    //@unroll c < 4
    var acc@h@r@q@c = b@h;
    //@end
    //@end
    //@end
    //@end

    let plane_a = params.h_a * params.w_a;
    let plane_b = params.h_in * params.w_in;
    let h_in = i32(params.h_in);
    // Part 0: channels 0..c_a of src_a; part 1 (only where there is a skip): c_a..c_in of
    // src_b. Two loops instead of a branch per channel (a branch here cost 25% of the time).
    //@unroll part < parts
    for (var ci = select(0u, params.c_a, part == 1u); ci < select(params.c_a, params.c_in, part == 1u); ci = ci + CSTEP) {
        // Kernel rows unrolled too: every loop level costs lavapipe mask bookkeeping per trip
        // (3x3 convs 12-25% faster; the 7x7 stem 15% slower, which is one layer).
        //@unroll ky < k
        {
            // This kernel row's weights, shared by the ROWS output rows (of CSTEP input
            // channels: 1x1 convs take several a trip, see CSTEP).
            //@unroll cs < cstep
            let w_base@cs = ((wset * params.c_in + ci + cs) * K + ky) * K * params.groups;
            //@unroll h < sets
            //@unroll kx < k
            let w@h@cs@kx = weight(w_base@cs + kx * params.groups + group@h);
            //@end
            //@end
            //@end
            //@unroll r < rows
            {
                let iy_signed = fold(i32((oy0 + r) * STRIDE + ky) - i32(PAD), h_in);
                // A padding row is read clamped and weighted by 0 instead of skipped: lavapipe
                // would run a skipped row anyway, and the branch cost a masked write of every
                // accumulator per row.
                let iy = u32(clamp(iy_signed, 0, h_in - 1));
                let ym = select(0.0, 1.0, iy_signed >= 0 && iy_signed < h_in);
                // The row's ROW activations. Lavapipe 22.3 loads from a storage buffer lane by
                // lane, even where every lane reads the same address, so with subgroups each
                // lane loads its own columns and the row is assembled by broadcasts (one lane
                // loop per WG columns instead of one per column: 3x3 convs 1.8x faster).
                //@unroll cs < cstep
                var row@cs: array<f32, ROW>;
                //@end
                //@unroll cs < cstep
                {
                    let ch = ci + cs;
                    //@if quad_rows
                    // Four columns a trip of the lane loop: entry j of the row is component
                    // rel % 4 of vec4 rel / 4 counted from q0, rel = 4 QBEFORE + (j - PAD)
                    // (j - PAD halved, rounding down, where part 0 is upsampled).
                    var quads: array<vec4<f32>, QCHUNKS>;
                    if (part == 0u) {
                        let base = (a_off + ch * plane_a + (iy >> UPSAMPLE) * params.w_a) / 4u;
                        //@unroll t < qchunks0
                        quads[t] = load_a(base + xq0[t]) * (xm0[t] * ym);
                        //@end
                    } else {
                        let base = (b_off + (ch - params.c_a) * plane_b + iy * params.w_in) / 4u;
                        //@unroll t < qchunks1
                        quads[t] = load_b(base + xq1[t]) * (xm1[t] * ym);
                        //@end
                    }
                    //@unroll j < row
                    {
                        const rel = u32(4 * i32(QBEFORE) + ((i32(j) - i32(PAD)) >> (UPSAMPLE * (1u - part))));
                        //@if subgroups
                        row@cs[j] = subgroupBroadcast(quads[rel / 4u / WG][rel % 4u], (rel / 4u) % WG);
                        //@else
                        row@cs[j] = quads[rel / 4u][rel % 4u];
                        //@end
                    }
                    //@end
                    // Reflection (stride 1, one column of padding, whole tiles only): columns -1
                    // and w_in are columns 1 and w_in - 2.
                    if (REFLECT == 1u) {
                        row@cs[0] = select(row@cs[0], row@cs[2], ox0 == 0u);
                        row@cs[ROW - 1u] = select(row@cs[ROW - 1u], row@cs[ROW - 3u], ox0 + TILE == params.w_out);
                    }
                    //@else
                    //@if subgroups
                    var mine: array<f32, CHUNKS>;
                    //@unroll t < chunks
                    if (part == 0u) {
                        mine[t] = src_a[a_off + ch * plane_a + (iy >> UPSAMPLE) * params.w_a + (xi[t] >> UPSAMPLE)] * (xm[t] * ym);
                    } else {
                        mine[t] = src_b[b_off + (ch - params.c_a) * plane_b + iy * params.w_in + xi[t]] * (xm[t] * ym);
                    }
                    //@end
                    //@unroll j < row
                    row@cs[j] = subgroupBroadcast(mine[j / WG], j % WG);
                    //@end
                    //@else
                    if (part == 0u) {
                        let base = a_off + ch * plane_a + (iy >> UPSAMPLE) * params.w_a;
                        //@unroll j < row
                        row@cs[j] = src_a[base + (xi[j] >> UPSAMPLE)] * (xm[j] * ym);
                        //@end
                    } else {
                        let base = b_off + (ch - params.c_a) * plane_b + iy * params.w_in;
                        //@unroll j < row
                        row@cs[j] = src_b[base + xi[j]] * (xm[j] * ym);
                        //@end
                    }
                    //@end
                    //@end
                }
                //@end
                // The K taps of one pixel back to back, pixel after pixel: one load and
                // one store of each (spilled) accumulator per row instead of K. Every
                // accumulator still adds its taps in the order ci, ky, kx (CSTEP channels
                // one after another).
                //@unroll q < quads
                //@unroll c < 4
                //@unroll h < sets
                //@unroll cs < cstep
                //@unroll kx < k
                acc@h@r@q@c = fma(W(row@cs[(q * 4u + c) * (STRIDE / COL_STEP) + kx]), w@h@cs@kx, acc@h@r@q@c);
                //@end
                //@end
                //@end
                //@end
                //@end
            }
            //@end
        }
        //@end
    }
    //@end

    if (lane_group >= params.groups) {
        return;
    }
    // Plain stores, unrolled (the accumulators must stay in registers): 4 pixels at a time
    // where rows are a whole number of vec4s (QUADS_OUT), since every store is a loop over
    // the lanes too, and those loops were most of the code to compile ... (A set past the
    // groups computed a clamped group: stored by its own lane.)
    //@unroll h < sets
    if (lane_group + h * WG < params.groups) {
        //@unroll r < rows
        //@unroll q < quads
        //@unroll i < lanech
        {
            //@unroll c < 4
            let v@c = channel(acc@h@r@q@c, i);
            //@end
            //@if quads_out
            store4(sample, group@h * LANE_CH + i, oy0 + r, ox0 + q * 4u, vec4<f32>(v0, v1, v2, v3));
            //@else
            //@unroll c < 4
            store(sample, group@h * LANE_CH + i, oy0 + r, ox0 + q * 4u + c, v@c);
            //@end
            //@end
        }
        //@end
        //@end
        //@end
    }
    //@end
    // ... then the fused epilogue as a loop that re-reads them: a few copies of the Philox
    // code and of the residual's loads instead of 4 x TILE keep the pipeline quick to
    // compile. Where rows are whole vec4s, one trip takes 4 pixels: one vec4 load and store,
    // and 4 Philox chains side by side (one chain is a serial run of multiplies; 4 of them
    // fill the CPU's pipeline). Layers with the activation alone (STORE_ACT) had it as they
    // were stored.
    if (STORE_ACT == 1u || (params.residual == 0u && params.act == 0u && params.dropout == 0u)) {
        return;
    }
    for (var h = 0u; h < SETS; h = h + 1u) {
        let group = lane_group + h * WG;
        if (group >= params.groups) {
            break;
        }
        for (var r = 0u; r < ROWS; r = r + 1u) {
            //@if quads_out
            for (var q = 0u; q < TILE / 4u; q = q + 1u) {
                for (var i = 0u; i < LANE_CH; i = i + 1u) {
                    epilogue4(sample, group * LANE_CH + i, oy0 + r, ox0 + q * 4u);
                }
            }
            //@else
            for (var p = 0u; p < TILE; p = p + 1u) {
                for (var i = 0u; i < LANE_CH; i = i + 1u) {
                    epilogue(sample, group * LANE_CH + i, oy0 + r, ox0 + p);
                }
            }
            //@end
        }
    }
}

// Whether output element (co, oy, ox) exists (with QUADS_OUT, ox is a multiple of 4, as is
// w_out, so its 4 pixels are all in the row or all past it).
fn inside(co: u32, oy: u32, ox: u32) -> bool {
    return ox < params.w_out && oy < params.h_out && co < params.c_out;
}

// Its flat NCHW index within one sample (the dropout element index), and in dst.
fn element(co: u32, oy: u32, ox: u32) -> u32 {
    return (co * params.h_out + oy) * params.w_out + ox;
}
fn at(sample: u32, e: u32) -> u32 {
    return sample * params.c_out * params.h_out * params.w_out + e;
}

//@if quads_out
// Four pixels from `ox`.
fn store4(sample: u32, co: u32, oy: u32, ox: u32, v: vec4<f32>) {
    if (inside(co, oy, ox)) {
        //@if dtex
        let i = at(sample, element(co, oy, ox)) / 4u;
        textureStore(dst, vec2<u32>(i & ((1u << DTEX_SHIFT) - 1u), i >> DTEX_SHIFT), v);
        //@else
        var x = v;
        if (STORE_ACT == 1u) {
            x = activate4(v);
        }
        dst[at(sample, element(co, oy, ox)) / 4u] = x;
        //@end
    }
}

// conv_common's `activation` STORED_ACT of 4 values in one vector: the same bits, quicker to
// compile than a call per component.
fn activate4(v: vec4<f32>) -> vec4<f32> {
    if (STORED_ACT == 1u) {
        return max(v, vec4<f32>(0.0));
    } else if (STORED_ACT == 2u) {
        return select(exp(v) - 1.0, v, v > vec4<f32>(0.0));
    }
    return v;
}

// Element e of sample `sample`'s residual (for `fused`, which the vec4 epilogue does not
// call: it adds a vec4 of the residual at a time).
fn residual_at(sample: u32, e: u32) -> f32 {
    let i = sample * params.r_sample + e;
    return residual[i / 4u][i % 4u];
}

//@if dtex
// A Winograd GEMM stores its sums alone (the Rust side gives it no epilogue); the residual
// and the pass info stay in the pipeline's layout.
fn epilogue4(sample: u32, co: u32, oy: u32, ox: u32) {
    _ = residual[0];
    _ = pass_info.index;
}
//@else
// Residual, activation and dropout of the 4 output elements from `ox`, in place: one vec4
// load of the residual (a sample's residual starts on a vec4, as its rows are whole vec4s).
fn epilogue4(sample: u32, co: u32, oy: u32, ox: u32) {
    if (!inside(co, oy, ox)) {
        return;
    }
    let e = element(co, oy, ox);
    let d = at(sample, e) / 4u;
    var x = dst[d];
    if (params.residual == 1u) {
        x = x + residual[(sample * params.r_sample + e) / 4u];
    }
    var v: vec4<f32>;
    //@unroll c < 4
    v[c] = activate_and_drop(e + c, co, sample, x[c]);
    //@end
    dst[d] = v;
}
//@end
//@else
fn store(sample: u32, co: u32, oy: u32, ox: u32, v: f32) {
    if (inside(co, oy, ox)) {
        var x = v;
        if (STORE_ACT == 1u) {
            x = activation(STORED_ACT, v);
        }
        dst[at(sample, element(co, oy, ox))] = x;
    }
}

fn residual_at(sample: u32, e: u32) -> f32 {
    return residual[sample * params.r_sample + e];
}

// Residual, activation and dropout of one output element, in place.
fn epilogue(sample: u32, co: u32, oy: u32, ox: u32) {
    if (!inside(co, oy, ox)) {
        return;
    }
    let e = element(co, oy, ox);
    let d = at(sample, e);
    dst[d] = fused(e, co, sample, dst[d]);
}
//@end
