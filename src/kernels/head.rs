//! `head`: the full-resolution output conv (3x3, reflection, c_in -> 2), the depth and scale
//! activations and the Welford update, fused: it writes only the accumulators.

use crate::gpu::{GpuContext, StorageBuffer};
use crate::kernels::template::{fill, flag, u};
use crate::kernels::welford_update::WELFORD_WGSL;
use crate::kernels::{check_len, elements, grid_wgsl, Dispatch, PASS_INFO_WGSL};
use crate::{Error, Result};

/// Activation turning output channel 0 into depth.
#[derive(Clone, Copy, Debug, PartialEq)]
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
        _pad: u32,
    }
}

/// Pixels per invocation (consecutive in a row).
const PIXELS: u32 = 8;

/// Whether a head `w` pixels wide loads its input rows as vec4s: the rows are whole groups
/// of the 8 pixels an invocation computes (two vec4s).
pub fn quads(w: u32) -> bool {
    PIXELS == 8 && w.is_multiple_of(PIXELS)
}

/// The composed WGSL: input rows loaded as vec4s with `quads`, else one value at a time.
pub fn source(quads: bool) -> Result<String> {
    fill(
        "head.wgsl",
        include_str!("../../shaders/head.wgsl"),
        &[
            ("welford", WELFORD_WGSL.to_string()),
            ("grid", grid_wgsl()?),
            ("pass_info", PASS_INFO_WGSL.to_string()),
            ("pixels", u(PIXELS)),
            ("cols", u(PIXELS + 2)),
            ("quads", flag(quads)),
        ],
    )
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
        weights: &StorageBuffer,
        bias: [f32; 2],
        acc: &StorageBuffer,
        pass_info: &wgpu::Buffer,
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
        check_len("head weights", weights.len, spec.c_in as usize * 18)?;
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
            _pad: 0,
        };
        let pipeline = ctx.pipeline("head", &source(quads(spec.w))?)?;
        let params = ctx.uniform("head params", &params)?;
        let bind_group = ctx.bind_group(
            "head",
            &pipeline,
            &[
                params.as_entire_binding(),
                pass_info.as_entire_binding(),
                src.buffer.as_entire_binding(),
                weights.buffer.as_entire_binding(),
                acc.buffer.as_entire_binding(),
            ],
        )?;
        Ok(Self {
            pipeline,
            bind_group,
            dispatch: Dispatch::on(ctx, "head", spec.w.div_ceil(PIXELS) * spec.h)?,
            uniform_bytes: params.size(),
        })
    }

    /// Bytes of its parameter uniform (memory accounting).
    pub fn uniform_bytes(&self) -> u64 {
        self.uniform_bytes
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
