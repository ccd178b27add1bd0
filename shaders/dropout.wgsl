// dropout: the masks of docs/specification.md section 4 applied to a tensor of the deterministic prefix, once
// per MC sample of a batch. It splits the first dropout site off its conv: that conv reads only
// the prefix, so its output before dropout is the same for every pass and is computed once per
// image; only the mask differs.
//   dst[s][e] = keep(element, site, pass_info.index + s) ? src[e] * scale : 0
// element = e, the flat NCHW index within one sample (channel mode: its channel, e / plane):
// the same decision and the same product as the conv epilogue (shaders/common/conv.wgsl
// `fused`), so the bits equal those of dropout fused into the conv.
// Bindings: 0 params (uniform), 1 pass_info (uniform), 2 src (one tensor of n), 3 dst
// (samples x n). QUAD (the flag `quads`) = 4 consecutive elements of one sample per
// invocation where a plane is a whole number of vec4s (so that the 4 share a channel), else 1;
// g = flat_index(...) over samples * n / QUAD, and a dispatch covers the first samples of the
// batch. Four elements per invocation load and store one vec4 (lavapipe turns every storage
// access into a loop over the lanes), divide once (by the units; by the plane too, once an
// element, in channel mode only) and run four Philox chains side by side.
// Where storage loads are slow (TEX, quads only), src is a texture the tensor was copied into
// (texel i = vec4 i, 2^ATEX_SHIFT texels a row), read with textureLoad.

{{ grid }}

{{ philox }}

{{ pass_info }}

struct Params {
    // Invocations per sample: n / 4 with `quads`, else n.
    units: u32,
    // Elements of one channel (h * w), for channel mode.
    plane: u32,
    site: u32,
    threshold: u32,
    scale: f32,
    // Samples dst holds.
    batch: u32,
    _pad0: u32,
    _pad1: u32,
}

// 1 where one decision covers a channel (F.dropout2d: the element index is the channel,
// e / plane), 0 where each element has its own. A constant: as a parameter, lavapipe divided
// for every element in element mode too (the other side of a select), a quarter of the
// kernel's time on Mesa 22.3.
const CHANNEL: u32 = {{ channel }};

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<uniform> pass_info: PassInfo;
//@if quads
//@if tex
@group(0) @binding(2) var src: texture_2d<f32>;
const ATEX_SHIFT: u32 = {{ atex_shift }};
fn src_at(i: u32) -> vec4<f32> {
    return textureLoad(src, vec2<u32>(i & ((1u << ATEX_SHIFT) - 1u), i >> ATEX_SHIFT), 0);
}
//@else
@group(0) @binding(2) var<storage, read> src: array<vec4<f32>>;
fn src_at(i: u32) -> vec4<f32> {
    return src[i];
}
//@end
@group(0) @binding(3) var<storage, read_write> dst: array<vec4<f32>>;
//@else
@group(0) @binding(2) var<storage, read> src: array<f32>;
fn src_at(i: u32) -> f32 {
    return src[i];
}
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;
//@end

// The sample's value of element e, whose value before dropout is x.
fn masked(x: f32, e: u32, pass_index: u32) -> f32 {
    var element = e;
    if (CHANNEL == 1u) {
        element = e / params.plane;
    }
    let key = vec2<u32>(pass_info.seed_lo, pass_info.seed_hi);
    var v = 0.0;
    if (philox_keep(element, params.site, pass_index, key, params.threshold)) {
        v = x * params.scale;
    }
    return v;
}

@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let g = flat_index(gid, grid);
    let sample = g / params.units;
    if (sample >= min(pass_info.samples, params.batch)) {
        return;
    }
    let unit = g - sample * params.units;
    let pass_index = pass_info.index + sample;
    let x = src_at(unit);
    //@if quads
    var v: vec4<f32>;
    //@unroll i < 4
    v[i] = masked(x[i], unit * 4u + i, pass_index);
    //@end
    dst[g] = v;
    //@else
    dst[g] = masked(x, unit, pass_index);
    //@end
}
