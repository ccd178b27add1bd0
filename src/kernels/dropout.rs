//! `dropout`: the first dropout site split off its conv. That conv reads only the deterministic
//! prefix, so it runs once per image without its dropout, and this kernel draws the masks of
//! each MC sample of a batch over its output (docs/specification.md section 4; the same decisions and products
//! as the conv epilogue; tests/it/bayes.rs `prefix_reuse_gives_the_same_bits_as_recomputing`
//! holds the two to the same bits).

use crate::gpu::{GpuContext, StorageBuffer, ACTIVATION_TEXTURE_WIDTH};
use crate::kernels::conv2d::{texture_reads, Dropout, DropoutMode, InputCopy, InputTextures};
use crate::kernels::philox::{drop_threshold, keep_scale};
use crate::kernels::template::{flag, u, PHILOX_WGSL};
use crate::kernels::{check_len, grid_wgsl, BatchedKernel, PASS_INFO_WGSL};
use crate::{Error, Result};

uniform_struct! {
    pub(crate) struct Params {
        units: u32,
        plane: u32,
        site: u32,
        threshold: u32,
        scale: f32,
        batch: u32,
        _pad: [u32; 2],
    }
}

/// Whether a dropout over planes of `plane` elements reads its input through a texture on
/// `ctx` (copied there first, like a conv's input): where the device's convs do and it takes
/// four elements an invocation.
pub fn reads_textures(ctx: &GpuContext, plane: u32) -> bool {
    texture_reads(ctx.conv_geometry()) && quads(plane)
}

/// Whether planes of `plane` elements are masked four elements an invocation: whole vec4s.
fn quads(plane: u32) -> bool {
    plane.is_multiple_of(4)
}

/// The composed WGSL: four elements per invocation with `quads` (planes of a whole number
/// of vec4s), else one; with `textures` (quads only) the input read from a texture; one
/// decision a channel where `channel` (F.dropout2d), else one an element.
pub fn source(quads: bool, textures: bool, channel: bool) -> Result<String> {
    crate::kernels::template::fill(
        "dropout.wgsl",
        include_str!("../../shaders/dropout.wgsl"),
        &[
            ("grid", grid_wgsl()?),
            ("philox", PHILOX_WGSL.to_string()),
            ("pass_info", PASS_INFO_WGSL.to_string()),
            ("quads", flag(quads)),
            ("tex", flag(quads && textures)),
            ("channel", flag(channel)),
            ("atex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
        ],
    )
}

/// Dropout of one tensor of c planes of `plane` elements, bound to its buffers (and where
/// it reads a texture, the copy of its input into it).
pub struct DropoutOp {
    kernel: BatchedKernel,
    copy: Option<InputCopy>,
}

impl DropoutOp {
    /// Masks `src` (one tensor of `c` planes of `plane` elements) into `samples` tensors in
    /// `dst`, sample s with the masks of pass `pass_info.index + s`. Where it reads a
    /// texture ([`reads_textures`]), `src` is copied into `textures.a` (the workspace's), or
    /// into a texture of its own where none is lent.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        dropout: Dropout,
        src: &StorageBuffer,
        dst: &StorageBuffer,
        pass_info: &wgpu::Buffer,
        samples: u32,
        (c, plane): (u32, u32),
        textures: Option<&InputTextures>,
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
        let quads = quads(plane);
        let units = if quads { n / 4 } else { n };
        let textured = reads_textures(ctx, plane);
        let channel = dropout.mode == DropoutMode::Channel;
        let pipeline = ctx.pipeline("dropout", &source(quads, textured, channel)?)?;
        let params = ctx.uniform(
            "dropout params",
            &Params {
                units,
                plane,
                site: dropout.site,
                threshold: drop_threshold(dropout.p)?,
                scale: keep_scale(dropout.p),
                batch: samples,
                _pad: [0; 2],
            },
        )?;
        let copy = textured
            .then(|| InputCopy::into_texture_a(ctx, "dropout", src, textures, None))
            .transpose()?;
        let src_binding = match &copy {
            Some(copy) => copy.binding(),
            None => src.buffer.as_entire_binding(),
        };
        let bind_group = ctx.bind_group(
            "dropout",
            &pipeline,
            &[
                params.as_entire_binding(),
                pass_info.as_entire_binding(),
                src_binding,
                dst.buffer.as_entire_binding(),
            ],
        )?;
        let kernel =
            BatchedKernel::new(ctx, "dropout", pipeline, bind_group, &params, samples, units)?;
        Ok(Self { kernel, copy })
    }

    /// Whether it copies its input into a texture before it runs.
    pub fn copies_input(&self) -> bool {
        self.copy.is_some()
    }

    /// Records the copy of its input into its texture (nothing where it reads the buffer),
    /// outside any compute pass and before the masks.
    pub fn encode_input(&self, enc: &mut wgpu::CommandEncoder) {
        if let Some(copy) = &self.copy {
            copy.encode(enc, 1);
        }
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.kernel.uniform_bytes()
    }

    /// Masks for the first `n` samples (all of them where `n` is larger).
    pub fn encode_samples(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        self.kernel.encode_samples(pass, n);
    }
}
