//! `maxpool`: 3x3 max pooling, stride 2, padding 1 (the ResNet stem).

use crate::gpu::{GpuContext, StorageBuffer, ACTIVATION_TEXTURE_WIDTH};
use crate::kernels::conv2d::{texture_reads, InputCopy, InputTextures};
use crate::kernels::template::{flag, u};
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

/// Whether a pooling of an input `w` wide reads it through a texture on `ctx` (copied
/// there first, like a conv's input): where the device's convs do and the pooling takes four
/// outputs an invocation. On Mesa 22.3's lavapipe a storage load costs about ten texture
/// loads (docs/performance.md).
pub fn reads_textures(ctx: &GpuContext, w: u32) -> bool {
    texture_reads(ctx.conv_geometry()) && quads(w)
}

/// The composed WGSL: four outputs of a row per invocation with `quads`, else one; with
/// `textures` (quads only) the input read from a texture.
pub fn source(quads: bool, textures: bool) -> Result<String> {
    crate::kernels::template::fill(
        "maxpool.wgsl",
        include_str!("../../shaders/maxpool.wgsl"),
        &[
            ("grid", crate::kernels::grid_wgsl()?),
            ("quads", flag(quads)),
            ("tex", flag(quads && textures)),
            ("atex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
        ],
    )
}

/// One pooling, bound to its buffers (and where it reads a texture, the copy of its input
/// into it).
pub struct MaxPool {
    kernel: BatchedKernel,
    copy: Option<InputCopy>,
}

impl MaxPool {
    /// Pools `src` (c x h x w) into `dst` (c x out_size(h) x out_size(w)), with a texture
    /// of its own where it reads one.
    #[cfg(any(test, feature = "internals"))]
    pub fn new(
        ctx: &GpuContext,
        src: &StorageBuffer,
        dst: &StorageBuffer,
        c: u32,
        h: u32,
        w: u32,
    ) -> Result<Self> {
        Self::batched(ctx, src, dst, 1, (c, h, w), None)
    }

    /// Pools `samples` tensors of c x h x w, one after the other in `src`, into as many in
    /// `dst` ([`MaxPool::encode_samples`] pools the first n). Where it reads a texture
    /// ([`reads_textures`]), its input is copied into `textures.a` (the workspace's), or
    /// into a texture of its own where none is lent.
    pub fn batched(
        ctx: &GpuContext,
        src: &StorageBuffer,
        dst: &StorageBuffer,
        samples: u32,
        (c, h, w): (u32, u32, u32),
        textures: Option<&InputTextures>,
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
        let textured = reads_textures(ctx, w);
        let pipeline = ctx.pipeline("maxpool", &source(quads, textured)?)?;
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
        let copy = textured
            .then(|| InputCopy::into_texture_a(ctx, "maxpool", src, textures, Some(samples)))
            .transpose()?;
        let src_binding = match &copy {
            Some(copy) => copy.binding(),
            None => src.buffer.as_entire_binding(),
        };
        let bind_group = ctx.bind_group(
            "maxpool",
            &pipeline,
            &[params.as_entire_binding(), src_binding, dst.buffer.as_entire_binding()],
        )?;
        let per_sample = c * h_out * w_out / per_unit;
        let kernel =
            BatchedKernel::new(ctx, "maxpool", pipeline, bind_group, &params, samples, per_sample)?;
        Ok(Self { kernel, copy })
    }

    /// Whether it copies its input into a texture before it runs.
    pub fn copies_input(&self) -> bool {
        self.copy.is_some()
    }

    /// Records the copy of the first `n` samples of its input into its texture (nothing
    /// where it reads the buffer), outside any compute pass and before the pooling.
    pub fn encode_input(&self, enc: &mut wgpu::CommandEncoder, n: u32) {
        if let Some(copy) = &self.copy {
            copy.encode(enc, self.kernel.clamp(n));
        }
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.kernel.uniform_bytes()
    }

    #[cfg(any(test, feature = "internals"))]
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.encode_samples(pass, u32::MAX);
    }

    /// Pools the first `n` samples (all of them where `n` is larger).
    pub fn encode_samples(&self, pass: &mut wgpu::ComputePass<'_>, n: u32) {
        self.kernel.encode_samples(pass, n);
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
