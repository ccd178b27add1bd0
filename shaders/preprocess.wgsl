// preprocess: an 8-bit RGB image of any size (interleaved, packed 4 bytes per u32; or, in
// the `texture` variant, an rgba8unorm texture whose alpha is ignored) to the network's
// normalized NCHW f32 input: bilinear resize (half-pixel centres, no antialiasing) of the
// 0..255 values, then x = (v / 255 - mean[c]) / std[c].
// Bindings: 0 params (uniform), 1 rgb (u32 words) or src (texture_2d<f32>), 2 dst (3 planes
// of h_out * w_out).
// Workgroup WG (WORKGROUP_1D); one output pixel (all three channels) per invocation, or four
// where the sizes are equal (SAME, below).

{{ bilinear }}

{{ grid }}

struct Params {
    h_src: u32,
    w_src: u32,
    h_out: u32,
    w_out: u32,
    mean: vec4<f32>,
    stdev: vec4<f32>,
}

@group(0) @binding(0) var<uniform> params: Params;
//@if same
@group(0) @binding(2) var<storage, read_write> dst: array<vec4<f32>>;
//@else
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
//@end

//@if texture
@group(0) @binding(1) var src: texture_2d<f32>;

// rgba8unorm holds the byte k as k / 255; round(255 t) gives k back exactly, so a texture
// predicts the bits of the same image uploaded from the host.
fn texel(y: u32, x: u32, c: u32) -> f32 {
    return round(textureLoad(src, vec2<u32>(x, y), 0)[c] * 255.0);
}
//@else
@group(0) @binding(1) var<storage, read> rgb: array<u32>;

fn byte_at(i: u32) -> f32 {
    return f32((rgb[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu);
}

fn texel(y: u32, x: u32, c: u32) -> f32 {
    return byte_at((y * params.w_src + x) * 3u + c);
}
//@end

//@if same
// SAME (the flag `same`, words only): the image has the network's size and a plane is whole
// vec4s, so the resize is the identity (the bilinear mix of the general path gives the same
// bits: its weights are 1 and 0). Four pixels an invocation: their 12 bytes are 3 words, one
// vec4 store per channel (lavapipe turns every storage access into a loop over the lanes).
@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let quads = params.h_out * params.w_out / 4u;
    let q = flat_index(gid, grid);
    if (q >= quads) {
        return;
    }
    var words = array<u32, 3>(rgb[3u * q], rgb[3u * q + 1u], rgb[3u * q + 2u]);
    for (var c = 0u; c < 3u; c = c + 1u) {
        var v: vec4<f32>;
        for (var p = 0u; p < 4u; p = p + 1u) {
            let b = 3u * p + c;
            v[p] = f32((words[b / 4u] >> ((b % 4u) * 8u)) & 0xffu);
        }
        dst[c * quads + q] = (v / 255.0 - params.mean[c]) / params.stdev[c];
    }
}
//@else
@compute @workgroup_size(WG, 1, 1)
fn main(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(num_workgroups) grid: vec3<u32>,
) {
    let n = params.h_out * params.w_out;
    let i = flat_index(gid, grid);
    if (i >= n) {
        return;
    }
    let ox = i % params.w_out;
    let oy = i / params.w_out;
    let ty = bilinear_taps(oy, params.h_src, params.h_out);
    let tx = bilinear_taps(ox, params.w_src, params.w_out);
    for (var c = 0u; c < 3u; c = c + 1u) {
        let v = bilinear_mix(
            texel(ty.i0, tx.i0, c), texel(ty.i0, tx.i1, c),
            texel(ty.i1, tx.i0, c), texel(ty.i1, tx.i1, c), ty, tx);
        dst[c * n + i] = (v / 255.0 - params.mean[c]) / params.stdev[c];
    }
}
//@end
