//! `dropout`: the first dropout site split off its conv. That conv reads only the deterministic
//! prefix, so it runs once per image without its dropout, and this kernel draws the masks of
//! each MC sample of a batch over its output (docs/specification.md section 4; the same decisions and products
//! as the conv epilogue; tests/it/bayes.rs `prefix_reuse_gives_the_same_bits_as_recomputing`
//! holds the two to the same bits).

use crate::gpu::{GpuContext, StorageBuffer};
use crate::kernels::conv2d::{Dropout, DropoutMode};
use crate::kernels::philox::{drop_threshold, keep_scale};
use crate::kernels::template::{flag, PHILOX_WGSL};
use crate::kernels::{check_len, grid_wgsl, BatchedKernel, PASS_INFO_WGSL};
use crate::{Error, Result};

uniform_struct! {
    pub(crate) struct Params {
        units: u32,
        plane: u32,
        site: u32,
        threshold: u32,
        scale: f32,
        mode: u32,
        batch: u32,
        _pad: [u32; 1],
    }
}

/// The composed WGSL: four elements per invocation with `quads` (planes of a whole number
/// of vec4s), else one.
pub fn source(quads: bool) -> Result<String> {
    crate::kernels::template::fill(
        "dropout.wgsl",
        include_str!("../../shaders/dropout.wgsl"),
        &[
            ("grid", grid_wgsl()?),
            ("philox", PHILOX_WGSL.to_string()),
            ("pass_info", PASS_INFO_WGSL.to_string()),
            ("quads", flag(quads)),
        ],
    )
}

/// Dropout of one tensor of c planes of `plane` elements, bound to its buffers.
pub struct DropoutOp(BatchedKernel);

impl DropoutOp {
    /// Masks `src` (one tensor of `c` planes of `plane` elements) into `samples` tensors in
    /// `dst`, sample s with the masks of pass `pass_info.index + s`.
    pub fn new(
        ctx: &GpuContext,
        dropout: Dropout,
        src: &StorageBuffer,
        dst: &StorageBuffer,
        pass_info: &wgpu::Buffer,
        samples: u32,
        (c, plane): (u32, u32),
    ) -> Result<Self> {
        let n = c
            .checked_mul(plane)
            .filter(|&n| n > 0 && samples > 0 && n.checked_mul(samples).is_some())
            .ok_or_else(|| {
                Error::invalid("dropout", format!("{samples} samples of {c} x {plane}"))
            })?;
        check_len("dropout input", src.len, n as usize)?;
        check_len("dropout output", dst.len, (n * samples) as usize)?;
        // Four elements of one channel per invocation where every plane is whole vec4s.
        let quads = plane.is_multiple_of(4);
        let units = if quads { n / 4 } else { n };
        let pipeline = ctx.pipeline("dropout", &source(quads)?)?;
        let params = ctx.uniform(
            "dropout params",
            &Params {
                units,
                plane,
                site: dropout.site,
                threshold: drop_threshold(dropout.p)?,
                scale: keep_scale(dropout.p),
                mode: match dropout.mode {
                    DropoutMode::Element => 1,
                    DropoutMode::Channel => 2,
                },
                batch: samples,
                _pad: [0],
            },
        )?;
        let bind_group = ctx.bind_group(
            "dropout",
            &pipeline,
            &[
                params.as_entire_binding(),
                pass_info.as_entire_binding(),
                src.buffer.as_entire_binding(),
                dst.buffer.as_entire_binding(),
            ],
        )?;
        BatchedKernel::new(ctx, "dropout", pipeline, bind_group, &params, samples, units)
            .map(Self)
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.0.uniform_bytes()
    }

    /// Masks for the first `n` samples (all of them where `n` is larger).
    pub fn encode_samples(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        self.0.encode_samples(pass, n);
    }
}
