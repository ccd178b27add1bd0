//! `maxpool`: 3x3 max pooling, stride 2, padding 1 (the ResNet stem).

use crate::gpu::{GpuContext, StorageBuffer};
use crate::kernels::{check_len, elements, BatchedKernel};
use crate::{Error, Result};

uniform_struct! {
    pub(crate) struct Params {
        h_in: u32,
        w_in: u32,
        h_out: u32,
        w_out: u32,
        work: u32,
        _pad: [u32; 3],
    }
}

/// Output size of the pooling for an input of `n`.
pub fn out_size(n: u32) -> u32 {
    (n + 2 - 3) / 2 + 1
}

/// Whether an input `w` wide is pooled four outputs per invocation: its rows are whole pairs
/// of vec4s (then the outputs' rows are whole vec4s).
pub fn quads(w: u32) -> bool {
    w.is_multiple_of(8)
}

/// The composed WGSL: four outputs of a row per invocation with `quads`, else one.
pub fn source(quads: bool) -> Result<String> {
    crate::kernels::template::fill(
        "maxpool.wgsl",
        include_str!("../../shaders/maxpool.wgsl"),
        &[
            ("grid", crate::kernels::grid_wgsl()?),
            ("quads", crate::kernels::template::flag(quads)),
        ],
    )
}

/// One pooling, bound to its buffers.
pub struct MaxPool(BatchedKernel);

impl MaxPool {
    /// Pools `src` (c x h x w) into `dst` (c x out_size(h) x out_size(w)).
    #[cfg(any(test, feature = "internals"))]
    pub fn new(
        ctx: &GpuContext,
        src: &StorageBuffer,
        dst: &StorageBuffer,
        c: u32,
        h: u32,
        w: u32,
    ) -> Result<Self> {
        Self::batched(ctx, src, dst, 1, c, h, w)
    }

    /// Pools `samples` tensors of c x h x w, one after the other in `src`, into as many in
    /// `dst` ([`MaxPool::encode_samples`] pools the first n).
    pub fn batched(
        ctx: &GpuContext,
        src: &StorageBuffer,
        dst: &StorageBuffer,
        samples: u32,
        c: u32,
        h: u32,
        w: u32,
    ) -> Result<Self> {
        let planes = c
            .checked_mul(samples)
            .filter(|&p| p > 0)
            .ok_or_else(|| Error::invalid("maxpool", format!("{samples} samples of {c} planes")))?;
        if h < 2 || w < 2 {
            return Err(Error::invalid(
                "maxpool",
                format!("input {h}x{w} is too small"),
            ));
        }
        let (h_out, w_out) = (out_size(h), out_size(w));
        check_len("maxpool input", src.len, elements(&[planes, h, w]))?;
        check_len("maxpool output", dst.len, elements(&[planes, h_out, w_out]))?;
        let quads = quads(w);
        let per_unit = if quads { 4 } else { 1 };
        let pipeline = ctx.pipeline("maxpool", &source(quads)?)?;
        let params = ctx.uniform(
            "maxpool params",
            &Params {
                h_in: h,
                w_in: w,
                h_out,
                w_out,
                work: planes * h_out * w_out / per_unit,
                _pad: [0; 3],
            },
        )?;
        let bind_group = ctx.bind_group(
            "maxpool",
            &pipeline,
            &[
                params.as_entire_binding(),
                src.buffer.as_entire_binding(),
                dst.buffer.as_entire_binding(),
            ],
        )?;
        let per_sample = c * h_out * w_out / per_unit;
        BatchedKernel::new(ctx, "maxpool", pipeline, bind_group, &params, samples, per_sample)
            .map(Self)
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.0.uniform_bytes()
    }

    #[cfg(any(test, feature = "internals"))]
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.encode_samples(pass, u32::MAX);
    }

    /// Pools the first `n` samples (all of them where `n` is larger).
    pub fn encode_samples(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        self.0.encode_samples(pass, n);
    }
}

/// The CPU definition.
#[cfg(any(test, feature = "internals"))]
pub fn reference(src: &[f32], c: u32, h: u32, w: u32) -> Vec<f32> {
    let (h_out, w_out) = (out_size(h), out_size(w));
    let mut out = Vec::with_capacity(elements(&[c, h_out, w_out]));
    for ch in 0..c as i64 {
        for oy in 0..h_out as i64 {
            for ox in 0..w_out as i64 {
                let mut m = f32::MIN;
                for iy in (2 * oy - 1)..=(2 * oy + 1) {
                    for ix in (2 * ox - 1)..=(2 * ox + 1) {
                        if (0..h as i64).contains(&iy) && (0..w as i64).contains(&ix) {
                            m = m.max(src[((ch * h as i64 + iy) * w as i64 + ix) as usize]);
                        }
                    }
                }
                out.push(m);
            }
        }
    }
    out
}
