//! Philox4x32-10 on the CPU, the dropout decision of docs/specification.md section 4, and the Rust sides of
//! the two test kernels `philox_fill` (raw generator) and `dropout_mask` (keep bits).
//! The WGSL generator lives in `shaders/common/philox.wgsl` and is pasted into every kernel
//! that applies dropout.

// The CPU generator and the two test kernels serve the tests.
#[cfg(all(not(target_arch = "wasm32"), any(test, feature = "internals")))]
use crate::gpu::{GpuContext, StorageBuffer};
#[cfg(any(test, feature = "internals"))]
use crate::kernels::template::{fill, u};
use crate::kernels::template::PHILOX_WGSL;
use crate::{Error, Result};

#[cfg(any(test, feature = "internals"))]
const M0: u32 = 0xD251_1F53;
#[cfg(any(test, feature = "internals"))]
const M1: u32 = 0xCD9E_8D57;
#[cfg(any(test, feature = "internals"))]
const W0: u32 = 0x9E37_79B9;
#[cfg(any(test, feature = "internals"))]
const W1: u32 = 0xBB67_AE85;

/// Philox4x32-10 of one counter under one key (Random123's `philox4x32`, 10 rounds).
#[cfg(any(test, feature = "internals"))]
pub fn philox4x32_10(counter: [u32; 4], key: [u32; 2]) -> [u32; 4] {
    let mut c = counter;
    let mut k = key;
    for _ in 0..10 {
        let p0 = u64::from(M0) * u64::from(c[0]);
        let p1 = u64::from(M1) * u64::from(c[2]);
        let (hi0, lo0) = ((p0 >> 32) as u32, p0 as u32);
        let (hi1, lo1) = ((p1 >> 32) as u32, p1 as u32);
        c = [hi1 ^ c[1] ^ k[0], lo1, hi0 ^ c[3] ^ k[1], lo0];
        k = [k[0].wrapping_add(W0), k[1].wrapping_add(W1)];
    }
    c
}

/// `philox_mul` (the 64-bit product of two words, as (high, low)) with its high word from one
/// 64-bit multiply: what [`with_int64_mul`] puts in place of the portable one from 16-bit
/// halves that shaders/common/philox.wgsl defines, on devices with
/// `wgpu::Features::SHADER_INT64`. The low word stays the 32-bit product, which lavapipe
/// computes faster than a second use of the 64-bit one.
pub const MUL_INT64: &str = "fn philox_mul(a: u32, b: u32) -> vec2<u32> {
    return vec2<u32>(u32((u64(a) * u64(b)) >> 32u), a * b);
}";

/// The portable `philox_mul` exactly as shaders/common/philox.wgsl defines it: from its
/// signature to the first line that is a lone `}`.
fn portable_mul() -> Result<&'static str> {
    let missing = || Error::internal("philox.wgsl", "no `fn philox_mul(` ending in a line `}`");
    let start = PHILOX_WGSL.find("fn philox_mul(").ok_or_else(missing)?;
    let len = PHILOX_WGSL[start..].find("\n}\n").ok_or_else(missing)? + 2;
    Ok(&PHILOX_WGSL[start..start + len])
}

/// `source` with the portable `philox_mul` replaced by [`MUL_INT64`] (the same bits); None
/// where `source` draws no Philox numbers.
pub fn with_int64_mul(source: &str) -> Result<Option<String>> {
    let portable = portable_mul()?;
    Ok(source
        .contains(portable)
        .then(|| source.replacen(portable, MUL_INT64, 1)))
}

/// The Philox key of a 64-bit seed: (low 32 bits, high 32 bits).
pub fn seed_key(seed: u64) -> [u32; 2] {
    [seed as u32, (seed >> 32) as u32]
}

/// The drop threshold of probability `p`: an element is dropped iff word 0 < floor(p * 2^32).
/// `p` must lie in [0, 1).
pub fn drop_threshold(p: f32) -> Result<u32> {
    if !(0.0..1.0).contains(&p) {
        return Err(Error::invalid(
            "dropout probability",
            format!("expected 0 <= p < 1, got {p}"),
        ));
    }
    Ok((f64::from(p) * 4_294_967_296.0).floor() as u32)
}

/// The factor kept elements are multiplied by: 1 / (1 - p), computed in f64 and rounded to f32.
pub fn keep_scale(p: f32) -> f32 {
    (1.0 / (1.0 - f64::from(p))) as f32
}

/// Whether `element` of dropout `site` survives in pass `pass_index` (CPU reference).
#[cfg(any(test, feature = "internals"))]
pub fn keep(seed: u64, site: u32, pass_index: u32, element: u32, threshold: u32) -> bool {
    philox4x32_10([element, site, pass_index, 0], seed_key(seed))[0] >= threshold
}

/// Random123's known answers for Philox4x32-10 (counter, key, output), as quoted in
/// docs/specification.md section 4.
#[cfg(any(test, feature = "internals"))]
pub const KNOWN_ANSWERS: [([u32; 4], [u32; 2], [u32; 4]); 3] = [
    (
        [0; 4],
        [0; 2],
        [0x6627e8d5, 0xe169c58d, 0xbc57ac4c, 0x9b00dbd8],
    ),
    (
        [0xffffffff; 4],
        [0xffffffff; 2],
        [0x408f276d, 0x41c83b0e, 0xa20bc7c6, 0x6d5451fd],
    ),
    (
        [0x243f6a88, 0x85a308d3, 0x13198a2e, 0x03707344],
        [0xa4093822, 0x299f31d0],
        [0xd16cfe09, 0x94fdcceb, 0x5001e420, 0x24126ea1],
    ),
];

uniform_struct! {
    pub(crate) struct FillParams {
        n: u32,
        key_lo: u32,
        key_hi: u32,
        _pad: u32,
    }
}

/// The composed WGSL of the `philox_fill` kernel.
#[cfg(any(test, feature = "internals"))]
pub fn fill_source() -> Result<String> {
    fill(
        "philox_fill.wgsl",
        include_str!("../../shaders/philox_fill.wgsl"),
        &[
            ("philox", PHILOX_WGSL.to_string()),
            ("grid", crate::kernels::grid_wgsl()?),
        ],
    )
}

/// Runs the WGSL generator on `counters` (the `philox_fill` kernel).
#[cfg(not(target_arch = "wasm32"))]
#[cfg(any(test, feature = "internals"))]
pub fn philox_fill_gpu(
    ctx: &GpuContext,
    counters: &[[u32; 4]],
    key: [u32; 2],
) -> Result<Vec<[u32; 4]>> {
    let pipeline = ctx.pipeline("philox_fill", &fill_source()?)?;
    let n = counters.len();
    let params = ctx.uniform(
        "philox_fill params",
        &FillParams {
            n: n as u32,
            key_lo: key[0],
            key_hi: key[1],
            _pad: 0,
        },
    )?;
    let dispatch = crate::kernels::Dispatch::on(ctx, "philox_fill", n as u32)?;
    let flat: Vec<u32> = counters.iter().flatten().copied().collect();
    let input = ctx.storage_from("philox counters", &flat)?;
    let out = ctx.storage_zeroed("philox out", n * 4)?;
    let bind = ctx.bind_group(
        "philox_fill",
        &pipeline,
        &[
            params.as_entire_binding(),
            input.buffer.as_entire_binding(),
            out.buffer.as_entire_binding(),
        ],
    )?;
    ctx.run("philox_fill", |enc| {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        dispatch.encode(&mut pass);
    })?;
    let words = ctx.read_u32(&out)?;
    Ok(words
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect())
}

uniform_struct! {
    pub(crate) struct MaskParams {
        n: u32,
        seed_lo: u32,
        seed_hi: u32,
        site: u32,
        pass_index: u32,
        threshold: u32,
        _pad: [u32; 2],
    }
}

/// How the `dropout_mask` kernel spreads its work: invocations per workgroup and elements per
/// invocation. The mask must not depend on it.
#[derive(Clone, Copy, Debug)]
#[cfg(any(test, feature = "internals"))]
pub struct MaskDispatch {
    pub workgroup: u32,
    pub per_invocation: u32,
}

/// The composed WGSL of `dropout_mask` for one dispatch shape.
#[cfg(any(test, feature = "internals"))]
pub fn dropout_mask_source(shape: MaskDispatch) -> Result<String> {
    fill(
        "dropout_mask.wgsl",
        include_str!("../../shaders/dropout_mask.wgsl"),
        &[
            ("philox", PHILOX_WGSL.to_string()),
            ("workgroup", u(shape.workgroup)),
            ("per_invocation", u(shape.per_invocation)),
        ],
    )
}

/// Keep bits (1 kept, 0 dropped) of elements 0..n of (site, pass), drawn on the GPU.
#[cfg(not(target_arch = "wasm32"))]
#[cfg(any(test, feature = "internals"))]
pub fn dropout_mask_gpu(
    ctx: &GpuContext,
    n: usize,
    seed: u64,
    site: u32,
    pass_index: u32,
    p: f32,
    shape: MaskDispatch,
) -> Result<Vec<u32>> {
    let pipeline = ctx.pipeline("dropout_mask", &dropout_mask_source(shape)?)?;
    let key = seed_key(seed);
    let params = ctx.uniform(
        "dropout_mask params",
        &MaskParams {
            n: n as u32,
            seed_lo: key[0],
            seed_hi: key[1],
            site,
            pass_index,
            threshold: drop_threshold(p)?,
            _pad: [0; 2],
        },
    )?;
    let out: StorageBuffer = ctx.storage_zeroed("dropout keep bits", n)?;
    let bind = ctx.bind_group(
        "dropout_mask",
        &pipeline,
        &[params.as_entire_binding(), out.buffer.as_entire_binding()],
    )?;
    let per_group = shape.workgroup * shape.per_invocation;
    ctx.run("dropout_mask", |enc| {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups((n as u32).div_ceil(per_group), 1, 1);
    })?;
    ctx.read_u32(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_philox_known_answers() {
        for (ctr, key, want) in KNOWN_ANSWERS {
            assert_eq!(philox4x32_10(ctr, key), want, "ctr {ctr:x?} key {key:x?}");
        }
    }

    #[test]
    fn the_int64_multiply_replaces_the_portable_one_whole() {
        let portable = portable_mul().unwrap();
        assert!(portable.starts_with("fn philox_mul(") && portable.ends_with("\n}"));
        let fitted = with_int64_mul(PHILOX_WGSL).unwrap().unwrap();
        assert!(fitted.contains(MUL_INT64) && !fitted.contains(portable));
        assert_eq!(fitted.matches("fn philox_mul(").count(), 1);
        // The composed kernels carry the function as philox.wgsl has it.
        use crate::gpu::ConvGeometry;
        use crate::kernels::conv2d::{Conv2dSpec, Dropout, DropoutMode};
        let conv = Conv2dSpec {
            dropout: Some(Dropout {
                site: 3,
                p: 0.2,
                mode: DropoutMode::Element,
            }),
            ..Conv2dSpec::plain(3, 1, 1, 8, 16, 12, 16)
        };
        for source in [
            fill_source().unwrap(),
            dropout_mask_source(MaskDispatch {
                workgroup: 64,
                per_invocation: 2,
            })
            .unwrap(),
            crate::kernels::dropout::source(true, false, false).unwrap(),
            crate::kernels::dropout::source(false, false, false).unwrap(),
            conv.source(ConvGeometry::PER_LANE).unwrap(),
            conv.source(ConvGeometry::subgroup(8)).unwrap(),
            conv.source(ConvGeometry::tiled(256)).unwrap(),
        ] {
            assert!(with_int64_mul(&source).unwrap().is_some());
        }
        assert!(with_int64_mul("fn main() {}").unwrap().is_none());
    }

    #[test]
    fn threshold_and_scale() {
        assert_eq!(drop_threshold(0.0).unwrap(), 0);
        assert_eq!(drop_threshold(0.5).unwrap(), 1 << 31);
        assert!(drop_threshold(1.0).is_err());
        assert!(drop_threshold(-0.1).is_err());
        assert!(drop_threshold(f32::NAN).is_err());
        assert_eq!(keep_scale(0.5), 2.0);
    }
}
