// Welford update of the per-pixel predictive moments (DESIGN section 5), shared by the head
// (fused) and welford_update (standalone, for tests). The including shader declares
// `acc: array<f32>` as read_write storage with three planes of `plane` floats:
// [0] mean of d, [1] m2 (sum of squared deviations), [2] mean of the aleatoric variance.
// Pass k = 1 overwrites, so the accumulators need no clearing between predictions.

fn welford_update(i: u32, plane: u32, k: u32, d: f32, v: f32) {
    if (k <= 1u) {
        acc[i] = d;
        acc[plane + i] = 0.0;
        acc[2u * plane + i] = v;
        return;
    }
    let kf = f32(k);
    let mean_old = acc[i];
    let delta = d - mean_old;
    let mean = mean_old + delta / kf;
    acc[i] = mean;
    acc[plane + i] = acc[plane + i] + delta * (d - mean);
    let alea = acc[2u * plane + i];
    acc[2u * plane + i] = alea + (v - alea) / kf;
}
