// Welford update of the per-pixel predictive moments (docs/specification.md section 5), shared by the head
// (fused) and welford_update (standalone, for tests). The state of one pixel is
// (mean of d, m2 = sum of squared deviations, mean of the aleatoric variance); the including
// shader declares `acc: array<f32>` as read_write storage holding them as three planes of
// `plane` floats. Pass k = 1 overwrites, so the accumulators need no clearing between
// predictions.

// The state after pass k (1-based) with sample d and aleatoric variance v.
fn welford_step(state: vec3<f32>, k: u32, d: f32, v: f32) -> vec3<f32> {
    if (k <= 1u) {
        return vec3<f32>(d, 0.0, v);
    }
    let kf = f32(k);
    let delta = d - state.x;
    let mean = state.x + delta / kf;
    return vec3<f32>(mean, state.y + delta * (d - mean), state.z + (v - state.z) / kf);
}

fn welford_load(i: u32, plane: u32) -> vec3<f32> {
    return vec3<f32>(acc[i], acc[plane + i], acc[2u * plane + i]);
}

fn welford_store(i: u32, plane: u32, state: vec3<f32>) {
    acc[i] = state.x;
    acc[plane + i] = state.y;
    acc[2u * plane + i] = state.z;
}

// One pass folded into pixel i's accumulators in place.
fn welford_update(i: u32, plane: u32, k: u32, d: f32, v: f32) {
    welford_store(i, plane, welford_step(welford_load(i, plane), k, d, v));
}
