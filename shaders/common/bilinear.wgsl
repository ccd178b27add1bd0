// Bilinear sampling with half-pixel centres, as PyTorch's F.interpolate(mode="bilinear",
// align_corners=False, antialias=False): src = (dst + 0.5) * (n_src / n_dst) - 0.5, clamped
// at 0; the second tap is clamped at the last row/column.

struct Taps {
    i0: u32,
    i1: u32,
    l1: f32,
}

fn bilinear_taps(dst: u32, n_src: u32, n_dst: u32) -> Taps {
    let scale = f32(n_src) / f32(n_dst);
    let s = max((f32(dst) + 0.5) * scale - 0.5, 0.0);
    let i0 = min(u32(s), n_src - 1u);
    let i1 = min(i0 + 1u, n_src - 1u);
    return Taps(i0, i1, s - f32(i0));
}

fn bilinear_mix(v00: f32, v01: f32, v10: f32, v11: f32, ty: Taps, tx: Taps) -> f32 {
    let l0y = 1.0 - ty.l1;
    let l0x = 1.0 - tx.l1;
    return l0y * (l0x * v00 + tx.l1 * v01) + ty.l1 * (l0x * v10 + tx.l1 * v11);
}
