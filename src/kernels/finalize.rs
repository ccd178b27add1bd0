//! `finalize`: accumulators at the model's size -> depth, epistemic, aleatoric and total
//! variance at the image's size (bilinear).

use crate::gpu::{GpuContext, StorageBuffer};
use crate::kernels::preprocess::{identity_resize, resize_plane, BILINEAR_WGSL};
use crate::kernels::template::{fill, flag};
use crate::kernels::welford_update::Accumulators;
use crate::kernels::{check_len, elements, grid_wgsl, Dispatch};
use crate::Result;

uniform_struct! {
    pub(crate) struct Params {
        h_src: u32,
        w_src: u32,
        h_out: u32,
        w_out: u32,
        passes: f32,
        _pad: [u32; 3],
    }
}

/// The composed WGSL: with `same`, the identity resize, four pixels an invocation.
pub fn source(same: bool) -> Result<String> {
    fill(
        "finalize.wgsl",
        include_str!("../../shaders/finalize.wgsl"),
        &[
            ("bilinear", BILINEAR_WGSL.to_string()),
            ("grid", grid_wgsl()?),
            ("same", flag(same)),
        ],
    )
}

/// Finalization bound to the accumulators and an output buffer of 4 planes.
pub struct Finalize {
    pipeline: std::sync::Arc<wgpu::ComputePipeline>,
    bind_group: wgpu::BindGroup,
    params: wgpu::Buffer,
    dispatch: Dispatch,
    sizes: [u32; 4],
}

impl Finalize {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        ctx: &GpuContext,
        acc: &StorageBuffer,
        h_src: u32,
        w_src: u32,
        dst: &StorageBuffer,
        h_out: u32,
        w_out: u32,
        passes: u32,
    ) -> Result<Self> {
        check_len(
            "finalize accumulators",
            acc.len,
            elements(&[3, h_src, w_src]),
        )?;
        check_len("finalize output", dst.len, elements(&[4, h_out, w_out]))?;
        let same = identity_resize(h_src, w_src, h_out, w_out);
        let pipeline = ctx.pipeline("finalize", &source(same)?)?;
        let sizes = [h_src, w_src, h_out, w_out];
        let params = ctx.uniform("finalize params", &Self::params(sizes, passes))?;
        let bind_group = ctx.bind_group(
            "finalize",
            &pipeline,
            &[
                params.as_entire_binding(),
                acc.buffer.as_entire_binding(),
                dst.buffer.as_entire_binding(),
            ],
        )?;
        Ok(Self {
            pipeline,
            bind_group,
            params,
            dispatch: Dispatch::on(ctx, "finalize", h_out * w_out / if same { 4 } else { 1 })?,
            sizes,
        })
    }

    fn params(s: [u32; 4], passes: u32) -> Params {
        Params {
            h_src: s[0],
            w_src: s[1],
            h_out: s[2],
            w_out: s[3],
            passes: passes as f32,
            _pad: [0; 3],
        }
    }

    /// Sets the number of passes M the epistemic variance is divided by.
    pub fn set_passes(&self, ctx: &GpuContext, passes: u32) {
        ctx.queue.write_buffer(
            &self.params,
            0,
            bytemuck::bytes_of(&Self::params(self.sizes, passes)),
        );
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

/// The CPU definition: 4 planes (depth, epistemic, aleatoric, total) at h_out x w_out.
#[cfg(any(test, feature = "internals"))]
pub fn reference(acc: &Accumulators, h_src: u32, w_src: u32, h_out: u32, w_out: u32) -> Vec<f32> {
    reference_planes(acc, h_src, w_src, h_out, w_out).concat()
}

/// [`reference`] as 4 separate planes (what the predictor's host path returns for images
/// whose planes the device cannot hold).
pub fn reference_planes(
    acc: &Accumulators,
    h_src: u32,
    w_src: u32,
    h_out: u32,
    w_out: u32,
) -> [Vec<f32>; 4] {
    let m = acc.count as f32;
    let depth = resize_plane(&acc.mean, h_src, w_src, h_out, w_out);
    let mut epi = resize_plane(&acc.m2, h_src, w_src, h_out, w_out);
    epi.iter_mut().for_each(|v| *v /= m);
    let alea = resize_plane(&acc.alea_mean, h_src, w_src, h_out, w_out);
    let total: Vec<f32> = epi.iter().zip(&alea).map(|(e, a)| e + a).collect();
    [depth, epi, alea, total]
}
