//! `preprocess`: 8-bit RGB of any size -> the network's normalized NCHW f32 input.

use crate::gpu::{GpuContext, StorageBuffer};
use crate::kernels::template::{fill, flag};
use crate::kernels::{check_len, elements, grid_wgsl, Dispatch};
use crate::Result;

pub(crate) const BILINEAR_WGSL: &str = include_str!("../../shaders/common/bilinear.wgsl");

uniform_struct! {
    pub(crate) struct Params {
        h_src: u32,
        w_src: u32,
        h_out: u32,
        w_out: u32,
        mean: [f32; 4],
        stdev: [f32; 4],
    }
}

/// Per-channel normalization: x = (v / 255 - mean) / std.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalization {
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

/// The composed WGSL, reading packed RGB words.
#[cfg(any(test, feature = "internals"))]
pub fn source() -> Result<String> {
    variant_source(false, false)
}

/// The composed WGSL, reading packed RGB words or (`texture`) an rgba8unorm texture; with
/// `same` (words only), the identity resize, four pixels an invocation.
pub fn variant_source(texture: bool, same: bool) -> Result<String> {
    fill(
        "preprocess.wgsl",
        include_str!("../../shaders/preprocess.wgsl"),
        &[
            ("bilinear", BILINEAR_WGSL.to_string()),
            ("grid", grid_wgsl()?),
            ("texture", u32::from(texture).to_string()),
            ("same", flag(same && !texture)),
        ],
    )
}

/// Where the preprocessing reads its image.
#[derive(Clone, Copy, Debug)]
pub enum Source<'a> {
    /// Packed RGB words (see [`pack_rgb`]) in a storage buffer.
    Words(&'a wgpu::Buffer),
    /// A view of a 2-D `Rgba8Unorm` texture with `TEXTURE_BINDING` usage.
    Texture(&'a wgpu::TextureView),
}

/// Packs interleaved RGB bytes into the kernel's u32 words (little-endian, zero-padded).
#[cfg(any(test, feature = "internals"))]
pub fn pack_rgb(rgb: &[u8]) -> Vec<u32> {
    rgb.chunks(4)
        .map(|c| {
            let mut w = [0u8; 4];
            w[..c.len()].copy_from_slice(c);
            u32::from_le_bytes(w)
        })
        .collect()
}

/// One preprocessing step, bound to an image buffer and the network's input buffer.
pub struct Preprocess {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    params: wgpu::Buffer,
    dispatch: Dispatch,
}

impl Preprocess {
    /// `rgb` holds packed words of an `h_src` x `w_src` image (see [`pack_rgb`]); `dst` gets
    /// 3 x `h_out` x `w_out` floats.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        rgb: &StorageBuffer,
        h_src: u32,
        w_src: u32,
        dst: &StorageBuffer,
        h_out: u32,
        w_out: u32,
        norm: Normalization,
    ) -> Result<Self> {
        check_source(rgb, h_src, w_src)?;
        let src = Source::Words(&rgb.buffer);
        Self::with_source(ctx, src, h_src, w_src, dst, h_out, w_out, norm)
    }

    /// The same step reading `src`, which the caller has checked holds an `h_src` x `w_src`
    /// image.
    #[allow(clippy::too_many_arguments)]
    pub fn with_source(
        ctx: &GpuContext,
        src: Source<'_>,
        h_src: u32,
        w_src: u32,
        dst: &StorageBuffer,
        h_out: u32,
        w_out: u32,
        norm: Normalization,
    ) -> Result<Self> {
        check_len("preprocess output", dst.len, elements(&[3, h_out, w_out]))?;
        let (texture, binding) = match src {
            Source::Words(buffer) => (false, buffer.as_entire_binding()),
            Source::Texture(view) => (true, wgpu::BindingResource::TextureView(view)),
        };
        // Words of an image of the network's size: the identity, four pixels an invocation.
        let same = !texture && identity_resize(h_src, w_src, h_out, w_out);
        let pipeline = ctx.pipeline("preprocess", &variant_source(texture, same)?)?;
        let params = ctx.uniform(
            "preprocess params",
            &Self::params(h_src, w_src, h_out, w_out, norm),
        )?;
        let bind_group = ctx.bind_group(
            "preprocess",
            &pipeline,
            &[params.as_entire_binding(), binding, dst.buffer.as_entire_binding()],
        )?;
        Ok(Self {
            pipeline,
            bind_group,
            params,
            dispatch: Dispatch::on(ctx, "preprocess", h_out * w_out / if same { 4 } else { 1 })?,
        })
    }

    fn params(h_src: u32, w_src: u32, h_out: u32, w_out: u32, n: Normalization) -> Params {
        Params {
            h_src,
            w_src,
            h_out,
            w_out,
            mean: [n.mean[0], n.mean[1], n.mean[2], 0.0],
            stdev: [n.std[0], n.std[1], n.std[2], 1.0],
        }
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.params.size()
    }

    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        self.dispatch.encode(pass);
    }
}

fn check_source(rgb: &StorageBuffer, h_src: u32, w_src: u32) -> Result<()> {
    if h_src == 0 || w_src == 0 {
        return Err(crate::Error::invalid(
            "image",
            format!("empty image {w_src}x{h_src}"),
        ));
    }
    let words = (h_src as usize * w_src as usize * 3).div_ceil(4);
    if rgb.len < words {
        return Err(crate::Error::shape(
            "preprocess image buffer",
            format!("at least {words} words"),
            rgb.len,
        ));
    }
    Ok(())
}

/// Whether a resize from `h_src x w_src` to `h_out x w_out` (preprocess and finalize) takes
/// their identity variant, four pixels an invocation: the same sizes, a plane of whole vec4s.
pub fn identity_resize(h_src: u32, w_src: u32, h_out: u32, w_out: u32) -> bool {
    (h_src, w_src) == (h_out, w_out) && elements(&[h_out, w_out]).is_multiple_of(4)
}

/// Source taps and the weight of the second tap, as PyTorch's bilinear (align_corners=False).
pub fn bilinear_taps(dst: u32, n_src: u32, n_dst: u32) -> (usize, usize, f32) {
    let scale = n_src as f32 / n_dst as f32;
    let s = ((dst as f32 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (s as u32).min(n_src - 1);
    let i1 = (i0 + 1).min(n_src - 1);
    (i0 as usize, i1 as usize, s - i0 as f32)
}

/// Bilinear resize of one plane (CPU), the definition shared by preprocess and finalize.
pub fn resize_plane(src: &[f32], h_src: u32, w_src: u32, h_out: u32, w_out: u32) -> Vec<f32> {
    let mut out = Vec::with_capacity((h_out * w_out) as usize);
    for y in 0..h_out {
        let (y0, y1, ly) = bilinear_taps(y, h_src, h_out);
        for x in 0..w_out {
            let (x0, x1, lx) = bilinear_taps(x, w_src, w_out);
            let v = |yy: usize, xx: usize| src[yy * w_src as usize + xx];
            out.push(
                (1.0 - ly) * ((1.0 - lx) * v(y0, x0) + lx * v(y0, x1))
                    + ly * ((1.0 - lx) * v(y1, x0) + lx * v(y1, x1)),
            );
        }
    }
    out
}

/// The CPU definition: interleaved RGB bytes -> 3 normalized planes.
pub fn reference(
    rgb: &[u8],
    h_src: u32,
    w_src: u32,
    h_out: u32,
    w_out: u32,
    norm: Normalization,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(elements(&[3, h_out, w_out]));
    for c in 0..3 {
        let plane: Vec<f32> = rgb
            .iter()
            .skip(c)
            .step_by(3)
            .map(|&v| f32::from(v))
            .collect();
        out.extend(
            resize_plane(&plane, h_src, w_src, h_out, w_out)
                .into_iter()
                .map(|v| (v / 255.0 - norm.mean[c]) / norm.std[c]),
        );
    }
    out
}
