//! The GPU Philox generator and the dropout masks drawn from it (docs/specification.md section 4).

use bayesdepth::kernels::philox::{self, dropout_mask_gpu, philox_fill_gpu, MaskDispatch};

use bayesdepth::GpuContext;

use crate::common::gpu;

/// The device's generator (64-bit multiplies where it has SHADER_INT64) and the portable one
/// (32-bit words only), each with a name for messages.
fn generators() -> Option<Vec<(&'static str, GpuContext)>> {
    let ctx = gpu()?;
    // Lavapipe has shaderInt64: on it (CI) the 64-bit generator must be the one in use.
    if ctx.adapter_info().name.contains("llvmpipe") {
        assert!(
            ctx.philox_int64(),
            "lavapipe has SHADER_INT64, yet it is not used"
        );
    }
    let portable = gpu()?.with_portable_philox();
    assert!(!portable.philox_int64());
    let name = if ctx.philox_int64() {
        "64-bit"
    } else {
        "portable (no SHADER_INT64)"
    };
    Some(vec![(name, ctx), ("portable", portable)])
}

#[test]
fn gpu_philox_reproduces_random123_known_answers() {
    let Some(generators) = generators() else {
        return;
    };
    for (name, ctx) in generators {
        for (ctr, key, want) in philox::KNOWN_ANSWERS {
            let got = philox_fill_gpu(&ctx, &[ctr], key).unwrap();
            assert_eq!(got[0], want, "{name}: ctr {ctr:08x?} key {key:08x?}");
        }
    }
}

#[test]
fn gpu_philox_matches_cpu_on_many_counters() {
    let Some(generators) = generators() else {
        return;
    };
    let key = [0x1234_5678, 0x9abc_def0];
    // The multiplies' edge cases first: words 0, 1, all ones and the carries of the 16-bit
    // halves, then a spread of others.
    let edges = [
        0u32,
        1,
        0xffff,
        0x1_0000,
        0xffff_ffff,
        0x8000_0000,
        0x7fff_ffff,
    ];
    let counters: Vec<[u32; 4]> = edges
        .iter()
        .flat_map(|&a| edges.iter().map(move |&b| [a, b, b ^ a, a.wrapping_add(b)]))
        .chain((0..5000u32).map(|i| [i.wrapping_mul(2_654_435_761), i, i ^ 0xdead_beef, i >> 3]))
        .collect();
    for (name, ctx) in generators {
        let got = philox_fill_gpu(&ctx, &counters, key).unwrap();
        for (c, g) in counters.iter().zip(&got) {
            assert_eq!(
                *g,
                philox::philox4x32_10(*c, key),
                "{name}: counter {c:08x?}"
            );
        }
    }
}

const N: usize = 1_000_000;
const SEED: u64 = 0x0123_4567_89ab_cdef;
const DEFAULT_SHAPE: MaskDispatch = MaskDispatch {
    workgroup: 64,
    per_invocation: 1,
};

#[test]
fn keep_rates_lie_within_five_sigma() {
    let Some(ctx) = gpu() else { return };
    for p in [0.3f32, 0.5] {
        let keep = dropout_mask_gpu(&ctx, N, SEED, 4, 2, p, DEFAULT_SHAPE).unwrap();
        let kept: u64 = keep.iter().map(|&k| u64::from(k)).sum();
        let q = 1.0 - f64::from(p);
        let mean = N as f64 * q;
        let sigma = (N as f64 * q * (1.0 - q)).sqrt();
        assert!(
            (kept as f64 - mean).abs() < 5.0 * sigma,
            "p = {p}: kept {kept} of {N}, expected {mean} +- 5 x {sigma}"
        );
    }
}

fn correlation(a: &[u32], b: &[u32]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (
        a.iter().map(|&v| f64::from(v)).sum::<f64>() / n,
        b.iter().map(|&v| f64::from(v)).sum::<f64>() / n,
    );
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (dx, dy) = (f64::from(x) - ma, f64::from(y) - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    sab / (saa * sbb).sqrt()
}

#[test]
fn masks_of_different_passes_and_sites_are_uncorrelated() {
    let Some(ctx) = gpu() else { return };
    let base = dropout_mask_gpu(&ctx, N, SEED, 5, 0, 0.5, DEFAULT_SHAPE).unwrap();
    let next_pass = dropout_mask_gpu(&ctx, N, SEED, 5, 1, 0.5, DEFAULT_SHAPE).unwrap();
    let next_site = dropout_mask_gpu(&ctx, N, SEED, 6, 0, 0.5, DEFAULT_SHAPE).unwrap();
    let other_seed = dropout_mask_gpu(&ctx, N, SEED + 1, 5, 0, 0.5, DEFAULT_SHAPE).unwrap();
    for (name, other) in [
        ("pass", &next_pass),
        ("site", &next_site),
        ("seed", &other_seed),
    ] {
        let r = correlation(&base, other);
        assert!(r.abs() < 0.01, "masks differing in {name}: r = {r}");
    }
    // And neighbouring elements within one mask (lag-1 autocorrelation).
    let r = correlation(&base[..N - 1], &base[1..]);
    assert!(r.abs() < 0.01, "lag-1 autocorrelation r = {r}");
}

#[test]
fn same_seed_gives_identical_masks_whatever_the_dispatch_shape() {
    let Some(ctx) = gpu() else { return };
    let n = 100_003; // not a multiple of any workgroup size used
    let reference: Vec<u32> = (0..n as u32)
        .map(|e| {
            u32::from(philox::keep(
                SEED,
                9,
                7,
                e,
                philox::drop_threshold(0.3).unwrap(),
            ))
        })
        .collect();
    for (workgroup, per_invocation) in [(64, 1), (8, 7), (256, 3)] {
        let shape = MaskDispatch {
            workgroup,
            per_invocation,
        };
        let got = dropout_mask_gpu(&ctx, n, SEED, 9, 7, 0.3, shape).unwrap();
        assert!(
            got == reference,
            "mask differs from the CPU one with {shape:?}"
        );
    }
}
