// finalize: accumulators at the model's size -> the predictive distribution at the image's
// size. Per source pixel: depth = mean, epistemic = m2 / M (population variance), aleatoric =
// mean of c * b^2, total = epistemic + aleatoric; each plane resized bilinearly (half-pixel
// centres; the identity when the sizes are equal).
// Bindings: 0 params, 1 acc (3 planes of h_src * w_src), 2 dst (4 planes of h_out * w_out:
// depth, epistemic, aleatoric, total). Workgroup WG (WORKGROUP_1D); one output pixel per
// invocation, or four where the sizes are equal (SAME, below).

{{ bilinear }}

{{ grid }}

struct Params {
    h_src: u32,
    w_src: u32,
    h_out: u32,
    w_out: u32,
    passes: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
//@if same
// SAME (the flag `same`): the sizes are equal and a plane is whole vec4s, so the resize is
// the identity: four pixels an invocation, each plane's value read as it is (the bilinear
// mix of the general path gives the same bits: its weights are 1 and 0), one vec4 load
// per accumulator plane and one store per output plane (lavapipe turns every storage access
// into a loop over the lanes).
@group(0) @binding(1) var<storage, read> acc: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> dst: array<vec4<f32>>;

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
    let epistemic = acc[quads + q] / params.passes;
    let aleatoric = acc[2u * quads + q];
    dst[q] = acc[q];
    dst[quads + q] = epistemic;
    dst[2u * quads + q] = aleatoric;
    dst[3u * quads + q] = epistemic + aleatoric;
}
//@else
@group(0) @binding(1) var<storage, read> acc: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

fn sample_plane(p: u32, ty: Taps, tx: Taps) -> f32 {
    let base = p * params.h_src * params.w_src;
    let r0 = base + ty.i0 * params.w_src;
    let r1 = base + ty.i1 * params.w_src;
    return bilinear_mix(acc[r0 + tx.i0], acc[r0 + tx.i1], acc[r1 + tx.i0], acc[r1 + tx.i1], ty, tx);
}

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
    let ty = bilinear_taps(i / params.w_out, params.h_src, params.h_out);
    let tx = bilinear_taps(i % params.w_out, params.w_src, params.w_out);
    let depth = sample_plane(0u, ty, tx);
    let epistemic = sample_plane(1u, ty, tx) / params.passes;
    let aleatoric = sample_plane(2u, ty, tx);
    dst[i] = depth;
    dst[n + i] = epistemic;
    dst[2u * n + i] = aleatoric;
    dst[3u * n + i] = epistemic + aleatoric;
}
//@end
