// The host application's own kernel (not part of bayesdepth): maps bayesdepth's total
// variance plane to an RGBA texture, log-scaled standard deviation between lo and hi metres,
// dark blue (certain) to yellow (uncertain).
// Bindings: 0 params, 1 planes (bayesdepth's output: depth, epistemic, aleatoric, total),
// 2 the texture. Workgroup 8 x 8.

struct Params {
    width: u32,
    height: u32,
    log_lo: f32,
    log_hi: f32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> planes: array<f32>;
@group(0) @binding(2) var tex: texture_storage_2d<rgba8unorm, write>;

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.width || gid.y >= params.height) {
        return;
    }
    let n = params.width * params.height;
    let total = planes[3u * n + gid.y * params.width + gid.x];
    let t = clamp((log(sqrt(max(total, 1e-12))) - params.log_lo) / (params.log_hi - params.log_lo), 0.0, 1.0);
    let color = vec3<f32>(t, 0.2 + 0.6 * t * (1.0 - t) * 4.0 * 0.5 + 0.3 * t, 0.5 * (1.0 - t));
    textureStore(tex, vec2<i32>(i32(gid.x), i32(gid.y)), vec4<f32>(color, 1.0));
}
