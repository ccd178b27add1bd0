//! `head`: the full-resolution output conv (3x3, reflection, c_in -> 2), the depth and scale
//! activations and the Welford update, fused: it writes only the accumulators.

use crate::gpu::{
    GpuContext, StorageBuffer, WeightPrecision, ACTIVATION_TEXTURE_WIDTH,
};
use crate::kernels::conv2d::{rounded, texture_reads, HostPacked, InputCopy, InputTextures, PackedWeights};
use crate::kernels::template::{fill, flag, u};
use crate::kernels::welford_update::WELFORD_WGSL;
use crate::kernels::{check_len, elements, grid_wgsl, Dispatch, PASS_INFO_WGSL};
use crate::{Error, Result};

/// Activation turning output channel 0 into depth.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum DepthActivation {
    Identity,
    Softplus,
    Exp,
    /// lo + (hi - lo) * sigmoid(x)
    SigmoidRange {
        lo: f32,
        hi: f32,
    },
}

/// Activation turning output channel 1 into the Laplace scale b.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ScaleActivation {
    Exp,
    Softplus,
}

/// softplus(x) = log(1 + e^x), in the overflow-safe form the shader uses.
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + (1.0 + (-x.abs()).exp()).ln()
}

impl DepthActivation {
    pub fn apply(&self, x: f32) -> f32 {
        match *self {
            DepthActivation::Identity => x,
            DepthActivation::Softplus => softplus(x),
            DepthActivation::Exp => x.exp(),
            DepthActivation::SigmoidRange { lo, hi } => lo + (hi - lo) / (1.0 + (-x).exp()),
        }
    }
}

impl ScaleActivation {
    pub fn apply(&self, x: f32) -> f32 {
        match self {
            ScaleActivation::Exp => x.exp(),
            ScaleActivation::Softplus => softplus(x),
        }
    }
}

/// The head's fixed settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeadSpec {
    pub c_in: u32,
    pub h: u32,
    pub w: u32,
    pub depth: DepthActivation,
    pub scale: ScaleActivation,
    /// v = c * b^2: 2 gives the Laplace variance, 1 the paper's formula.
    pub aleatoric_c: f32,
}

uniform_struct! {
    pub(crate) struct Params {
        c_in: u32,
        h: u32,
        w: u32,
        depth_act: u32,
        scale_act: u32,
        bias0: f32,
        bias1: f32,
        range_lo: f32,
        range_hi: f32,
        aleatoric_c: f32,
        src_sample: u32,
        // log2 of the weight texture's width (TEX).
        wtex_shift: u32,
    }
}

/// Pixels per invocation (consecutive in a row) where rows are not whole vec4 pairs.
const PIXELS: u32 = 8;

/// Whether a head `w` pixels wide loads its input rows as vec4s: the rows are whole groups
/// of 8 pixels (two vec4s).
pub fn quads(w: u32) -> bool {
    w.is_multiple_of(PIXELS)
}

/// Pixels an invocation of a head `w` pixels wide computes on a CPU adapter (`cpu`, one
/// invocation a SIMD lane, where the head is bound by its loads): with [`quads`], the most of
/// 32, 16 and 8 that divides the row, since each weight load and each row's two edge columns
/// are shared by all of them. Else 8, which leaves a GPU more invocations (the batch's
/// samples are a loop within each).
pub fn pixels(w: u32, cpu: bool) -> u32 {
    [32, 16, 8]
        .into_iter()
        .find(|p| cpu && w.is_multiple_of(*p))
        .unwrap_or(PIXELS)
}

/// The composed WGSL for a head `w` pixels wide computing `pixels` of them an invocation (see
/// [`pixels`]): input rows loaded as vec4s where they are whole vec4 pairs ([`quads`]), else
/// one value at a time; with `textures` (quads only) the input and the weights read through
/// textures, else the weights from a storage buffer, of f16 pairs where `half_weights`.
pub fn source(w: u32, pixels: u32, textures: bool, half_weights: bool) -> Result<String> {
    let quads = quads(w);
    if quads && !w.is_multiple_of(pixels) || !quads && pixels != PIXELS {
        return Err(Error::internal("head", "pixels an invocation that do not tile its rows"));
    }
    let mut values = vec![
        ("welford", WELFORD_WGSL.to_string()),
        ("grid", grid_wgsl()?),
        ("pass_info", PASS_INFO_WGSL.to_string()),
        ("pixels", u(pixels)),
        ("cols", u(pixels + 2)),
        ("quads", flag(quads)),
        ("tex", flag(quads && textures)),
        ("halfw", flag(half_weights && !(quads && textures))),
        ("atex_shift", u(ACTIVATION_TEXTURE_WIDTH.trailing_zeros())),
    ];
    if quads {
        values.push(("quads_n", u(pixels / 4)));
    }
    fill("head.wgsl", include_str!("../../shaders/head.wgsl"), &values)
}

/// Whether a head `w` pixels wide reads through textures on `ctx` (its input copied into
/// a texture first, like a conv's; see [`crate::ConvReads::Texture`]): where the device's convs
/// do and the head loads its rows as vec4s.
pub fn reads_textures(ctx: &GpuContext, w: u32) -> bool {
    texture_reads(ctx.conv_geometry()) && quads(w)
}

/// The head's weights on the device: `[ci][ky][kx]` pairs (output channel 0, 1), in a
/// storage buffer of vec2s or, where the head reads textures, one texel per tap.
pub struct HeadWeights {
    packed: PackedWeights,
    c_in: u32,
}

impl HeadWeights {
    /// Uploads OIHW head weights (2 x c_in x 3 x 3) for a head `w` pixels wide, as
    /// `precision` says.
    // The network packs on the host first (HostMember); kernel tests and benches upload directly.
    #[cfg_attr(not(feature = "internals"), allow(dead_code))]
    pub fn new(
        ctx: &GpuContext,
        label: &str,
        oihw: &[f32],
        c_in: u32,
        w: u32,
        precision: WeightPrecision,
    ) -> Result<Self> {
        Self::upload(ctx, &HostHead::new(ctx, label, oihw, c_in, w, precision)?, precision)
    }

    /// Uploads head weights packed on the host, the texture as `precision` says.
    pub(crate) fn upload(ctx: &GpuContext, host: &HostHead, precision: WeightPrecision) -> Result<Self> {
        Ok(Self {
            packed: host.packed.upload(ctx, &host.label, precision)?,
            c_in: host.c_in,
        })
    }

    /// Rewrites them with another member's head weights (a streamed ensemble's slot).
    pub(crate) fn write(&self, ctx: &GpuContext, host: &HostHead) -> Result<()> {
        if host.c_in != self.c_in {
            return Err(Error::internal("weight slot", "a head of another width than the slot's"));
        }
        self.packed.write(ctx, &host.packed)
    }

    pub fn len_bytes(&self) -> u64 {
        self.packed.len_bytes()
    }
}

/// Head weights packed on the host for the device's reads (see [`HostPacked`]).
#[derive(Clone, Debug)]
pub(crate) struct HostHead {
    label: String,
    packed: HostPacked,
    c_in: u32,
}

impl HostHead {
    /// Packs OIHW head weights (2 x c_in x 3 x 3) for a head `w` pixels wide, rounded as
    /// `precision` says.
    pub(crate) fn new(
        ctx: &GpuContext,
        label: &str,
        oihw: &[f32],
        c_in: u32,
        w: u32,
        precision: WeightPrecision,
    ) -> Result<Self> {
        check_len(label, oihw.len(), c_in as usize * 18)?;
        let pairs = repack(&rounded(label, oihw, precision)?, c_in);
        let packed = if reads_textures(ctx, w) {
            HostPacked::Texels(pairs.chunks(2).map(|p| [p[0], p[1], 0.0, 0.0]).collect())
        } else {
            HostPacked::storage(ctx, pairs, precision)
        };
        Ok(Self {
            label: label.to_string(),
            packed,
            c_in,
        })
    }

    pub(crate) fn all_f16(&self) -> bool {
        self.packed.all_f16()
    }

    /// [`HostPacked::into_bytes`] of its weights.
    pub(crate) fn into_bytes(self, half: bool) -> Self {
        Self {
            packed: self.packed.into_bytes(half),
            ..self
        }
    }
}

/// Repacks OIHW head weights (2 x c_in x 3 x 3) into `[ci][ky][kx][2]`.
pub fn repack(oihw: &[f32], c_in: u32) -> Vec<f32> {
    let c_in = c_in as usize;
    let mut out = vec![0.0; c_in * 9 * 2];
    for o in 0..2 {
        for t in 0..c_in * 9 {
            out[t * 2 + o] = oihw[o * c_in * 9 + t];
        }
    }
    out
}

/// The head bound to its input, weights and accumulators.
pub struct Head {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    /// Its parameters and their uniform (the bias changes with a streamed ensemble's member).
    values: Params,
    params: wgpu::Buffer,
    /// Its input's copy into a texture before it runs (where it reads textures), all the
    /// samples it reads.
    copy: Option<InputCopy>,
    dispatch: Dispatch,
    uniform_bytes: u64,
}

impl Head {
    /// The head over `src`, which holds `src_samples` tensors of `c_in x h x w`: a batch of
    /// MC samples, of which each dispatch folds the first
    /// [`PassInfo::samples`](crate::kernels::PassInfo) into `acc`, in order; or 1, which every
    /// sample of a batch reads (dropout off).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        spec: HeadSpec,
        src: &StorageBuffer,
        src_samples: u32,
        weights: &HeadWeights,
        bias: [f32; 2],
        acc: &StorageBuffer,
        pass_info: &wgpu::Buffer,
        textures: Option<&InputTextures>,
    ) -> Result<Self> {
        if spec.h < 2 || spec.w < 2 {
            return Err(Error::invalid(
                "head",
                format!("input {}x{} is too small", spec.h, spec.w),
            ));
        }
        let plane = elements(&[spec.h, spec.w]);
        if src_samples == 0 {
            return Err(Error::invalid("head batch", "0 samples"));
        }
        check_len(
            "head input",
            src.len,
            spec.c_in as usize * plane * src_samples as usize,
        )?;
        if weights.c_in != spec.c_in {
            return Err(Error::shape(
                "head weights",
                format!("2x{}x3x3", spec.c_in),
                format!("2x{}x3x3", weights.c_in),
            ));
        }
        check_len("head accumulators", acc.len, 3 * plane)?;
        let (depth_act, lo, hi) = match spec.depth {
            DepthActivation::Identity => (0, 0.0, 0.0),
            DepthActivation::Softplus => (1, 0.0, 0.0),
            DepthActivation::Exp => (2, 0.0, 0.0),
            DepthActivation::SigmoidRange { lo, hi } => (3, lo, hi),
        };
        let params = Params {
            c_in: spec.c_in,
            h: spec.h,
            w: spec.w,
            depth_act,
            scale_act: match spec.scale {
                ScaleActivation::Exp => 0,
                ScaleActivation::Softplus => 1,
            },
            bias0: bias[0],
            bias1: bias[1],
            range_lo: lo,
            range_hi: hi,
            aleatoric_c: spec.aleatoric_c,
            src_sample: if src_samples > 1 {
                spec.c_in * spec.h * spec.w
            } else {
                0
            },
            wtex_shift: match &weights.packed {
                PackedWeights::Texture(t) => t.width.trailing_zeros(),
                PackedWeights::Storage(_) | PackedWeights::HalfStorage(_) => 0,
            },
        };
        let textured = reads_textures(ctx, spec.w);
        if textured != matches!(weights.packed, PackedWeights::Texture(_)) {
            return Err(Error::internal(
                "head",
                "weights packed for other reads than the device's",
            ));
        }
        let half = matches!(weights.packed, PackedWeights::HalfStorage(_));
        let pixels = pixels(spec.w, ctx.profile().is_cpu());
        let pipeline = ctx.pipeline("head", &source(spec.w, pixels, textured, half)?)?;
        let values = params;
        let params = ctx.uniform("head params", &values)?;
        let copy = textured
            .then(|| InputCopy::into_texture_a(ctx, "head", src, textures, None))
            .transpose()?;
        let src_binding = match &copy {
            Some(copy) => copy.binding(),
            None => src.buffer.as_entire_binding(),
        };
        let bind_group = ctx.bind_group(
            "head",
            &pipeline,
            &[
                params.as_entire_binding(),
                pass_info.as_entire_binding(),
                src_binding,
                weights.packed.binding(),
                acc.buffer.as_entire_binding(),
            ],
        )?;
        Ok(Self {
            pipeline,
            bind_group,
            values,
            uniform_bytes: params.size(),
            params,
            copy,
            dispatch: Dispatch::on(ctx, "head", spec.w.div_ceil(pixels) * spec.h)?,
        })
    }

    /// Rewrites the bias of the two output channels (another member's, streamed into the
    /// weights it is bound to); lands before the next submission's work.
    pub(crate) fn set_bias(&self, ctx: &GpuContext, bias: [f32; 2]) {
        let values = Params {
            bias0: bias[0],
            bias1: bias[1],
            ..self.values
        };
        ctx.queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&values));
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.uniform_bytes
    }

    /// Whether it copies its input into a texture before it runs.
    pub fn copies_input(&self) -> bool {
        self.copy.is_some()
    }

    /// Records the copy of its input into its texture (nothing where it reads the buffer),
    /// outside any compute pass and before [`Head::encode`].
    pub fn encode_input(&self, enc: &mut wgpu::CommandEncoder) {
        if let Some(copy) = &self.copy {
            copy.encode(enc, 1);
        }
    }

    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        self.dispatch.encode(pass);
    }
}

/// The CPU definition of the conv and activations: per-pixel (d, b) of one pass.
#[cfg(any(test, feature = "internals"))]
pub fn reference_outputs(
    spec: &HeadSpec,
    src: &[f32],
    oihw: &[f32],
    bias: [f32; 2],
) -> (Vec<f32>, Vec<f32>) {
    let (h, w, c_in) = (spec.h as i64, spec.w as i64, spec.c_in as usize);
    let reflect = |i: i64, n: i64| {
        let r = i.abs();
        (if r >= n { 2 * (n - 1) - r } else { r }) as usize
    };
    let plane = (h * w) as usize;
    let mut d = Vec::with_capacity(plane);
    let mut b = Vec::with_capacity(plane);
    for y in 0..h {
        for x in 0..w {
            let mut o = [f64::from(bias[0]), f64::from(bias[1])];
            for ci in 0..c_in {
                for ky in 0..3 {
                    for kx in 0..3 {
                        let v = src[ci * plane
                            + reflect(y + ky - 1, h) * w as usize
                            + reflect(x + kx - 1, w)];
                        for (oc, acc) in o.iter_mut().enumerate() {
                            let wt = oihw[(oc * c_in + ci) * 9 + (ky * 3 + kx) as usize];
                            *acc += f64::from(wt) * f64::from(v);
                        }
                    }
                }
            }
            d.push(spec.depth.apply(o[0] as f32));
            b.push(spec.scale.apply(o[1] as f32));
        }
    }
    (d, b)
}

/// The CPU definition of the whole kernel: one pass folded into `acc`.
#[cfg(any(test, feature = "internals"))]
pub fn reference(
    spec: &HeadSpec,
    src: &[f32],
    oihw: &[f32],
    bias: [f32; 2],
    acc: &mut crate::kernels::welford_update::Accumulators,
) {
    let (d, b) = reference_outputs(spec, src, oihw, bias);
    let v: Vec<f32> = b.iter().map(|b| spec.aleatoric_c * b * b).collect();
    acc.update(&d, &v);
}
