//! `welford_update`: folds one pass of per-pixel samples (d, v) into the accumulators. The head
//! kernel does the same update fused (shared WGSL in `shaders/common/welford.wgsl`).

// The kernel itself serves the tests (the head runs the same update fused).
#[cfg(any(test, feature = "internals"))]
use crate::{
    gpu::{GpuContext, StorageBuffer},
    kernels::{check_len, grid_wgsl, template::fill, Dispatch, PASS_INFO_WGSL},
    Result,
};

pub(crate) const WELFORD_WGSL: &str = include_str!("../../shaders/common/welford.wgsl");

uniform_struct! {
    pub(crate) struct Params {
        n: u32,
        _pad: [u32; 3],
    }
}

/// The composed WGSL.
#[cfg(any(test, feature = "internals"))]
pub fn source() -> Result<String> {
    fill(
        "welford_update.wgsl",
        include_str!("../../shaders/welford_update.wgsl"),
        &[
            ("welford", WELFORD_WGSL.to_string()),
            ("grid", grid_wgsl()?),
            ("pass_info", PASS_INFO_WGSL.to_string()),
        ],
    )
}

/// One update, bound to a samples buffer (2 planes: d, v) and the accumulators (3 planes).
#[cfg(any(test, feature = "internals"))]
pub struct WelfordUpdate {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    dispatch: Dispatch,
}

#[cfg(any(test, feature = "internals"))]
impl WelfordUpdate {
    pub fn new(
        ctx: &GpuContext,
        samples: &StorageBuffer,
        acc: &StorageBuffer,
        pass_info: &wgpu::Buffer,
        n: u32,
    ) -> Result<Self> {
        check_len("welford samples", samples.len, 2 * n as usize)?;
        check_len("welford accumulators", acc.len, 3 * n as usize)?;
        let pipeline = ctx.pipeline("welford_update", &source()?)?;
        let params = ctx.uniform("welford params", &Params { n, _pad: [0; 3] })?;
        let bind_group = ctx.bind_group(
            "welford_update",
            &pipeline,
            &[
                params.as_entire_binding(),
                pass_info.as_entire_binding(),
                samples.buffer.as_entire_binding(),
                acc.buffer.as_entire_binding(),
            ],
        )?;
        Ok(Self {
            pipeline,
            bind_group,
            dispatch: Dispatch::on(ctx, "welford_update", n)?,
        })
    }

    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        self.dispatch.encode(pass);
    }
}

/// Per-pixel accumulators on the CPU, updated exactly as the WGSL does (f32, in place).
#[derive(Clone, Debug, Default)]
pub struct Accumulators {
    pub mean: Vec<f32>,
    pub m2: Vec<f32>,
    pub alea_mean: Vec<f32>,
    pub count: u32,
}

impl Accumulators {
    #[cfg(any(test, feature = "internals"))]
    pub fn new(n: usize) -> Self {
        Self {
            mean: vec![0.0; n],
            m2: vec![0.0; n],
            alea_mean: vec![0.0; n],
            count: 0,
        }
    }

    /// The CPU definition of one update with pass samples `d` and `v`.
    #[cfg(any(test, feature = "internals"))]
    pub fn update(&mut self, d: &[f32], v: &[f32]) {
        self.count += 1;
        let k = self.count as f32;
        for i in 0..self.mean.len() {
            if self.count == 1 {
                self.mean[i] = d[i];
                self.m2[i] = 0.0;
                self.alea_mean[i] = v[i];
                continue;
            }
            let delta = d[i] - self.mean[i];
            self.mean[i] += delta / k;
            self.m2[i] += delta * (d[i] - self.mean[i]);
            self.alea_mean[i] += (v[i] - self.alea_mean[i]) / k;
        }
    }
}
