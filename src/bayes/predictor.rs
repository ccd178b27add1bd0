//! [`Predictor`]: one model (MC dropout) or several (a deep ensemble) bound to a device.

use std::sync::Arc;

use crate::gpu::{DeviceProfile, GpuContext, StorageBuffer};
use crate::graph::{MemberNet, OpKind, Plan, Workspace};
use crate::kernels::conv2d::ConvLayout;
use crate::RgbImage;
use crate::kernels::finalize::{self, Finalize};
use crate::kernels::head::HeadSpec;
use crate::kernels::elements;
use crate::kernels::preprocess::{self, pack_rgb, Normalization, Preprocess, Source};
use crate::kernels::welford_update::Accumulators;
use crate::kernels::{PassInfo, PASS_INFO_BYTES};
use crate::model::{DropoutSettings, Model, ModelMeta, Widths, SITE_COUNT};
use crate::{Error, Result};

/// Passes whose [`PassInfo`] one submission carries; a prediction of more passes is split into
/// several submissions. Fixed, so that memory does not grow with M.
pub const PASSES_PER_SUBMISSION: u32 = 256;

/// About how long one submission of a prediction with progress runs, in seconds.
const PROGRESS_SECONDS: f64 = 0.5;

/// Settings fixed when a predictor is built (they decide which kernels exist). Start from
/// [`PredictorConfig::default`] and change what differs with the `with_` methods.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct PredictorConfig {
    /// v = c b^2 is the aleatoric variance of one pass: 2 (default) is the Laplace variance,
    /// 1 reproduces the paper's formula literally.
    pub aleatoric_c: f32,
    /// Replaces the file's dropout probability.
    pub dropout_p: Option<f32>,
    /// Replaces the file's dropout sites (empty: dropout off, every pass is the same).
    pub dropout_sites: Option<Vec<u32>>,
    /// Compute the deterministic prefix (everything before the first dropout site) once per
    /// image and reuse it in every pass (default). Off recomputes the whole network each
    /// pass: the same result, slower; it exists to measure and test the reuse.
    pub reuse_prefix: bool,
    /// MC samples per dispatch of the repeated ops (None: chosen from the device, see
    /// [`auto_batch`]). GPU memory grows with it, never with M. Ensembles run one member per
    /// dispatch whatever it says.
    pub batch: Option<u32>,
}

impl Default for PredictorConfig {
    fn default() -> Self {
        Self {
            aleatoric_c: 2.0,
            dropout_p: None,
            dropout_sites: None,
            reuse_prefix: true,
            batch: None,
        }
    }
}

/// Activation memory the automatic batch may take, in bytes.
pub const AUTO_BATCH_BUDGET_BYTES: u64 = 256 << 20;

/// The batch [`PredictorConfig::batch`] = None picks on a device of `profile`: 8 samples per
/// dispatch on discrete and integrated GPUs, where one sample of the deep layers cannot fill
/// the device; 4 elsewhere (on lavapipe as fast as 8, with half the activations); then halved
/// until the activations of a plan of that batch
/// (`activation_bytes(b)` gives their total, input textures included, and largest slot in
/// bytes) fit
/// [`AUTO_BATCH_BUDGET_BYTES`] and the binding limit.
pub fn auto_batch(
    profile: &DeviceProfile,
    activation_bytes: impl Fn(u32) -> Result<(u64, u64)>,
) -> Result<u32> {
    let gpu = profile.device_type == "DiscreteGpu" || profile.device_type == "IntegratedGpu";
    let mut batch: u32 = if gpu { 8 } else { 4 };
    while batch > 1 {
        let (total, largest) = activation_bytes(batch)?;
        if total <= AUTO_BATCH_BUDGET_BYTES && largest <= profile.max_storage_binding_bytes {
            break;
        }
        batch /= 2;
    }
    Ok(batch)
}

impl PredictorConfig {
    /// The factor c of the aleatoric variance c b^2.
    pub fn with_aleatoric_c(mut self, c: f32) -> Self {
        self.aleatoric_c = c;
        self
    }

    /// Replaces the file's dropout probability (None: the file's).
    pub fn with_dropout_p(mut self, p: Option<f32>) -> Self {
        self.dropout_p = p;
        self
    }

    /// Replaces the file's dropout sites (None: the file's; empty: dropout off).
    pub fn with_dropout_sites(mut self, sites: Option<Vec<u32>>) -> Self {
        self.dropout_sites = sites;
        self
    }

    /// Whether the deterministic prefix is computed once per image (default true).
    pub fn with_reuse_prefix(mut self, reuse: bool) -> Self {
        self.reuse_prefix = reuse;
        self
    }

    /// MC samples per dispatch (None: from the device; Some(0) is refused).
    pub fn with_batch(mut self, batch: Option<u32>) -> Self {
        self.batch = batch;
        self
    }
}

/// Settings of one prediction: `RunOptions::new(passes).with_seed(seed)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct RunOptions {
    /// MC dropout: the number of passes M. Ensemble: passes per member (usually 1).
    pub passes: u32,
    /// Seed of the dropout masks.
    pub seed: u64,
    /// Pass index of the first pass (the RNG counter); passes use first_pass..first_pass + M.
    pub first_pass: u32,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            passes: 8,
            seed: 0,
            first_pass: 0,
        }
    }
}

impl RunOptions {
    /// `passes` passes (M; for an ensemble, per member) with seed 0 from pass index 0.
    pub fn new(passes: u32) -> Self {
        Self {
            passes,
            ..Self::default()
        }
    }

    /// The seed of the dropout masks.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// The pass index (RNG counter) of the first pass.
    pub fn with_first_pass(mut self, first_pass: u32) -> Self {
        self.first_pass = first_pass;
        self
    }
}

/// The predictive distribution at the image's size, read back to the CPU. Row-major planes.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct Prediction {
    pub width: u32,
    pub height: u32,
    /// Number of samples folded in (M, or members x passes).
    pub samples: u32,
    /// Predictive mean depth, metres.
    pub depth: Vec<f32>,
    /// Epistemic variance (population variance of the per-pass depths), m^2.
    pub epistemic: Vec<f32>,
    /// Aleatoric variance (mean of c b^2), m^2.
    pub aleatoric: Vec<f32>,
    /// epistemic + aleatoric, m^2.
    pub total: Vec<f32>,
}

/// GPU memory held by a predictor, in bytes, by class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[non_exhaustive]
pub struct MemoryReport {
    /// Weights of every member, as repacked for the kernels.
    pub weights: u64,
    /// Activation slots after reuse.
    pub activations: u64,
    /// The two textures convs copy their inputs into where the device reads through
    /// textures ([`crate::ConvReads::Texture`]); 0 elsewhere.
    pub input_textures: u64,
    /// The per-pixel accumulators (3 floats per pixel at the model's size).
    pub accumulators: u64,
    /// Image upload, output planes, readback staging and the pass table.
    pub staging: u64,
    /// Kernel parameter uniforms and the per-pass uniform.
    pub uniforms: u64,
}

impl MemoryReport {
    pub fn total(&self) -> u64 {
        self.weights
            + self.activations
            + self.input_textures
            + self.accumulators
            + self.staging
            + self.uniforms
    }
}

/// Image sizes whose buffers a predictor keeps, the least recently used dropped first: two
/// or three cameras of different sizes do not rebuild them on every switch.
pub const IMAGE_SIZES_CACHED: usize = 4;

/// An input image that is already on the predictor's device: a camera frame or a render
/// target handed over without a host round trip.
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub enum GpuImage<'a> {
    /// A 2-D `Rgba8Unorm` texture with `TEXTURE_BINDING` usage; alpha is ignored. Its values
    /// are read back as the bytes they encode, so it predicts the same bits as the same
    /// pixels given as an [`RgbImage`].
    Texture(&'a wgpu::Texture),
    /// A storage buffer holding `width x height` interleaved 8-bit RGB pixels, rows top to
    /// bottom, packed 4 bytes per little-endian u32 (the bytes of an [`RgbImage`]'s data,
    /// zero-padded to a multiple of 4).
    Rgb8 {
        buffer: &'a wgpu::Buffer,
        width: u32,
        height: u32,
    },
}

impl GpuImage<'_> {
    /// Width and height in pixels.
    pub fn size(&self) -> (u32, u32) {
        match self {
            GpuImage::Texture(t) => (t.width(), t.height()),
            GpuImage::Rgb8 { width, height, .. } => (*width, *height),
        }
    }
}

/// What a prediction starts from.
#[derive(Clone, Copy)]
pub(crate) enum Input<'a> {
    Host(&'a RgbImage),
    Gpu(GpuImage<'a>),
}

impl Input<'_> {
    fn size(&self) -> (u32, u32) {
        match self {
            Input::Host(image) => (image.width, image.height),
            Input::Gpu(g) => g.size(),
        }
    }
}

/// The buffers of one image size: the output planes and their readback, the finalize step,
/// and (made at the first host image of this size) the upload buffer with its preprocessing.
pub(crate) struct ImageIo {
    width: u32,
    height: u32,
    pub(crate) host: Option<HostUpload>,
    out: StorageBuffer,
    readback: wgpu::Buffer,
    pub(crate) finalize: Finalize,
    out_bytes: u64,
}

pub(crate) struct HostUpload {
    rgb: StorageBuffer,
    pub(crate) preprocess: Preprocess,
}

/// MC dropout over one model, or a deep ensemble over several, on one device.
pub struct Predictor {
    pub(crate) ctx: Arc<GpuContext>,
    pub(crate) ws: Workspace,
    pub(crate) members: Vec<MemberNet>,
    meta: ModelMeta,
    widths: Widths,
    dropout: DropoutSettings,
    table: wgpu::Buffer,
    /// Most recently used last; at most [`IMAGE_SIZES_CACHED`].
    pub(crate) io: Vec<ImageIo>,
}

impl Predictor {
    /// [`Predictor::new`], then awaits the device's verdict on everything it created. On the
    /// web, where error scopes answer later, the way to build one: an error of any step
    /// surfaces here.
    pub async fn new_async(
        ctx: Arc<GpuContext>,
        models: &[Model],
        config: PredictorConfig,
    ) -> Result<Self> {
        let predictor = Self::new(ctx, models, config)?;
        predictor.ctx.settle().await?;
        Ok(predictor)
    }

    /// Builds a predictor: one model is MC dropout (a file with several members, or several
    /// models, is a deep ensemble). Uploads the weights and creates every pipeline and bind
    /// group. On the web, use [`Predictor::new_async`], which also awaits the device's errors.
    pub fn new(ctx: Arc<GpuContext>, models: &[Model], config: PredictorConfig) -> Result<Self> {
        let first = models
            .first()
            .ok_or_else(|| Error::invalid("ensemble", "expected at least one model, got none"))?;
        for m in &models[1..] {
            if m.widths != first.widths
                || (m.meta.height, m.meta.width) != (first.meta.height, first.meta.width)
            {
                return Err(Error::invalid(
                    "ensemble",
                    format!(
                        "members must share an architecture: `{}` has widths {:?} at {}x{}, `{}` has {:?} at {}x{}",
                        first.path.display(), first.widths, first.meta.height, first.meta.width,
                        m.path.display(), m.widths, m.meta.height, m.meta.width
                    ),
                ));
            }
            // What the runtime reads from one member's metadata for all of them: the
            // normalization, the heads' activations and the depth range. Dropout may differ
            // (an ensemble runs without it).
            let shared = |meta: &crate::ModelMeta| {
                [
                    ("input.mean", format!("{:?}", meta.mean)),
                    ("input.std", format!("{:?}", meta.std)),
                    ("heads.depth", format!("{:?}", meta.depth)),
                    ("heads.scale", format!("{:?}", meta.scale)),
                    ("max_depth", format!("{}", meta.max_depth_m)),
                ]
            };
            let differs = shared(&first.meta)
                .into_iter()
                .zip(shared(&m.meta))
                .find(|(a, b)| a.1 != b.1);
            if let Some(((field, a), (_, b))) = differs {
                return Err(Error::invalid(
                    "ensemble",
                    format!(
                        "members must share their metadata but dropout: `{field}` is {a} in `{}` and {b} in `{}`",
                        first.path.display(),
                        m.path.display()
                    ),
                ));
            }
        }
        let mut dropout = first.meta.dropout.clone();
        if let Some(p) = config.dropout_p {
            if !(0.0..1.0).contains(&p) {
                return Err(Error::invalid(
                    "dropout probability",
                    format!("expected 0 <= p < 1, got {p}"),
                ));
            }
            dropout.p = p;
        }
        if let Some(sites) = &config.dropout_sites {
            if let Some(bad) = sites.iter().find(|&&s| s >= SITE_COUNT) {
                return Err(Error::invalid(
                    "dropout sites",
                    format!("expected ids in 0..{SITE_COUNT}, got {bad}"),
                ));
            }
            dropout.sites = sites.iter().copied().collect();
            dropout.variant = "custom".into();
        }
        if !(config.aleatoric_c.is_finite() && config.aleatoric_c > 0.0) {
            return Err(Error::invalid(
                "aleatoric factor c",
                format!("expected a positive number, got {}", config.aleatoric_c),
            ));
        }
        let weights: Vec<_> = models.iter().flat_map(|m| m.members.iter()).collect();
        let ensemble = weights.len() > 1;
        let meta = first.meta.clone();
        let repeat_all = ensemble || !config.reuse_prefix;
        let plan_of = |batch| {
            Plan::batched(
                &first.widths,
                meta.height,
                meta.width,
                &dropout,
                repeat_all,
                batch,
            )
        };
        let batch = match (ensemble, config.batch) {
            (_, Some(0)) => {
                return Err(Error::invalid(
                    "batch",
                    "expected at least 1 MC sample per dispatch, got 0",
                ))
            }
            (true, _) => 1,
            (false, Some(b)) => b,
            (false, None) => auto_batch(ctx.profile(), |b| {
                let plan = plan_of(b)?;
                let largest = plan.slot_len.iter().max().copied().unwrap_or(0) as u64 * 4;
                // The input textures hold at most two of the largest tensor.
                let textures = if ctx.conv_geometry().reads == crate::ConvReads::Texture {
                    2 * largest
                } else {
                    0
                };
                Ok((plan.slot_bytes() + textures, largest))
            })?,
        };
        let plan = plan_of(batch)?;
        let ws = Workspace::new(&ctx, plan)?;
        let head = HeadSpec {
            c_in: first.widths.dec[0],
            h: meta.height,
            w: meta.width,
            depth: meta.depth,
            scale: meta.scale,
            aleatoric_c: config.aleatoric_c,
        };
        let members = weights
            .iter()
            .map(|w| MemberNet::new(&ctx, &ws, w, head))
            .collect::<Result<Vec<_>>>()?;
        let table = ctx.scoped("creating `pass table`", || {
            Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("pass table"),
                size: u64::from(PASSES_PER_SUBMISSION) * PASS_INFO_BYTES,
                usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }))
        })?;
        Ok(Self {
            ctx,
            ws,
            members,
            meta,
            widths: first.widths,
            dropout,
            table,
            io: Vec::new(),
        })
    }

    /// The device this predictor runs on.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// MC samples per dispatch of the repeated ops ([`PredictorConfig::batch`], or the
    /// device's choice).
    pub fn batch(&self) -> u32 {
        self.ws.plan.batch
    }

    /// The plan of one pass (ops, tensors, buffer reuse).
    #[cfg(feature = "internals")]
    pub fn plan(&self) -> &Plan {
        &self.ws.plan
    }

    /// Every conv of the network with its geometry on this predictor's device.
    pub fn conv_layouts(&self) -> Vec<(String, ConvLayout)> {
        let geometry = self.ctx.conv_geometry();
        self.ws
            .plan
            .ops
            .iter()
            .filter_map(|op| match &op.kind {
                OpKind::Conv { weights, spec, .. } => Some((weights.clone(), spec.layout(geometry))),
                _ => None,
            })
            .collect()
    }

    /// FLOPs of one pass, and of its deterministic prefix (computed once per image).
    pub fn flops_per_pass(&self) -> (u64, u64) {
        self.ws.plan.flops()
    }

    /// The metadata of the (first) model.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    pub fn widths(&self) -> Widths {
        self.widths
    }

    /// The dropout in effect (the file's, with the config's overrides).
    pub fn dropout(&self) -> &DropoutSettings {
        &self.dropout
    }

    /// Number of ensemble members (1 for MC dropout).
    pub fn member_count(&self) -> usize {
        self.members.len()
    }

    /// GPU memory held now, by class.
    pub fn memory(&self) -> MemoryReport {
        let (mut io_bytes, mut io_uniforms) = (0, 0);
        for io in &self.io {
            io_bytes += io.out_bytes * 2;
            io_uniforms += io.finalize.uniform_bytes();
            if let Some(host) = &io.host {
                io_bytes += host.rgb.len as u64 * 4;
                io_uniforms += host.preprocess.uniform_bytes();
            }
        }
        let member_uniforms: u64 = self.members.iter().map(|m| m.uniform_bytes).sum();
        MemoryReport {
            weights: self.members.iter().map(|m| m.weight_bytes).sum(),
            activations: self.ws.activation_bytes(),
            input_textures: self.ws.input_texture_bytes(),
            accumulators: self.ws.accumulator_bytes(),
            staging: io_bytes + u64::from(PASSES_PER_SUBMISSION) * PASS_INFO_BYTES,
            uniforms: member_uniforms + PASS_INFO_BYTES + io_uniforms,
        }
    }

    /// Makes the buffers of a `w` x `h` image the most recent entry of the cache (building
    /// them, and dropping the least recently used size, where needed).
    fn select_io(&mut self, w: u32, h: u32) -> Result<()> {
        if let Some(i) = self.io.iter().position(|io| (io.width, io.height) == (w, h)) {
            let io = self.io.remove(i);
            self.io.push(io);
            return Ok(());
        }
        if self.io.len() >= IMAGE_SIZES_CACHED {
            self.io.remove(0);
        }
        let ctx = &self.ctx;
        let n_out = elements(&[4, w, h]);
        let out_bytes = n_out as u64 * 4;
        ctx.check_binding_size(&format!("output planes of a {w}x{h} image"), out_bytes)?;
        let out = ctx.storage_zeroed("prediction planes", n_out)?;
        let readback = ctx.scoped("creating `prediction readback`", || {
            Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("prediction readback"),
                size: out_bytes,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }))
        })?;
        let (mh, mw) = (self.meta.height, self.meta.width);
        let finalize = Finalize::new(ctx, &self.ws.acc, mh, mw, &out, h, w, 1)?;
        self.io.push(ImageIo {
            width: w,
            height: h,
            host: None,
            out,
            readback,
            finalize,
            out_bytes,
        });
        Ok(())
    }

    fn normalization(&self) -> Normalization {
        Normalization {
            mean: self.meta.mean,
            std: self.meta.std,
        }
    }

    /// The buffers of the image being predicted (the most recent entry).
    pub(crate) fn current_io(&self) -> Result<&ImageIo> {
        self.io
            .last()
            .ok_or_else(|| Error::internal("predictor", "no image buffers"))
    }

    /// Sizes the image buffers for `input`, uploads a host image, and sets the number of
    /// samples the finalize step divides by. Returns the preprocessing step of a GPU input,
    /// bound to it for this prediction (a host image's step is cached with its buffers).
    pub(crate) fn prepare(&mut self, input: Input<'_>, samples: u32) -> Result<Option<Preprocess>> {
        let (w, h) = input.size();
        if w == 0 || h == 0 {
            return Err(Error::invalid("image", format!("expected a non-empty image, got {w}x{h}")));
        }
        self.select_io(w, h)?;
        let norm = self.normalization();
        let (mh, mw) = (self.meta.height, self.meta.width);
        let ctx = self.ctx.clone();
        let dst = self.ws.input();
        let io = self
            .io
            .last_mut()
            .ok_or_else(|| Error::internal("predictor", "no image buffers"))?;
        io.finalize.set_passes(&ctx, samples);
        match input {
            Input::Host(image) => {
                image.check()?;
                if io.host.is_none() {
                    let words = (w as usize * h as usize * 3).div_ceil(4);
                    let rgb = ctx.storage_zeroed(&format!("image {w}x{h}"), words)?;
                    let preprocess = Preprocess::new(&ctx, &rgb, h, w, &dst, mh, mw, norm)?;
                    io.host = Some(HostUpload { rgb, preprocess });
                }
                let host = io
                    .host
                    .as_ref()
                    .ok_or_else(|| Error::internal("predictor", "no upload buffer"))?;
                // The upload buffer and its step were made for this size: only the bytes
                // change from one image to the next.
                ctx.queue.write_buffer(
                    &host.rgb.buffer,
                    0,
                    bytemuck::cast_slice(&pack_rgb(&image.data)),
                );
                Ok(None)
            }
            Input::Gpu(GpuImage::Texture(texture)) => {
                check_texture(texture)?;
                let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
                let src = Source::Texture(&view);
                Preprocess::with_source(&ctx, src, h, w, &dst, mh, mw, norm).map(Some)
            }
            Input::Gpu(GpuImage::Rgb8 { buffer, .. }) => {
                let words = (w as u64 * h as u64 * 3).div_ceil(4);
                ctx.check_binding_size(&format!("rgb buffer of a {w}x{h} image"), words * 4)?;
                if !buffer.usage().contains(wgpu::BufferUsages::STORAGE) {
                    return Err(Error::invalid(
                        "rgb buffer",
                        "expected a buffer with STORAGE usage",
                    ));
                }
                if buffer.size() < words * 4 {
                    return Err(Error::shape(
                        format!("rgb buffer of a {w}x{h} image"),
                        format!("at least {} bytes", words * 4),
                        format!("{} bytes", buffer.size()),
                    ));
                }
                let src = Source::Words(buffer);
                Preprocess::with_source(&ctx, src, h, w, &dst, mh, mw, norm).map(Some)
            }
        }
    }

    /// Runs a prediction and leaves it on the GPU: the returned buffer holds 4 planes of
    /// `height x width` f32 (depth, epistemic, aleatoric, total), valid for work submitted
    /// after this call on the same queue, until the next call.
    pub fn run(&mut self, image: &RgbImage, opts: RunOptions) -> Result<&StorageBuffer> {
        self.submit(Input::Host(image), opts, false, None)?;
        Ok(&self.current_io()?.out)
    }

    /// [`Predictor::run`] from an image already on the device: nothing crosses to the host.
    pub fn run_gpu(&mut self, image: GpuImage<'_>, opts: RunOptions) -> Result<&StorageBuffer> {
        self.submit(Input::Gpu(image), opts, false, None)?;
        Ok(&self.current_io()?.out)
    }

    /// Runs a prediction and reads it back. Images whose upload or output planes the device
    /// cannot hold in one binding (12 MP and more under WebGPU's default limits) are resized
    /// on the host, within 1e-5 of the GPU's resize; [`Predictor::run`] refuses them.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn predict(&mut self, image: &RgbImage, opts: RunOptions) -> Result<Prediction> {
        pollster::block_on(self.predict_host(image, opts, None))
    }

    /// [`Predictor::predict`] without blocking: the same passes and the same bits, awaiting
    /// the device instead of waiting on it (the only way on the web).
    pub async fn predict_async(&mut self, image: &RgbImage, opts: RunOptions) -> Result<Prediction> {
        self.predict_host(image, opts, None).await
    }

    /// [`Predictor::predict`], calling `progress(done, total)` each time a submission of
    /// passes has finished on the device (one batch first, then as many whole batches as
    /// about half a second holds, at most 256 passes, and at the end): a progress bar, or a
    /// way to stop. Returning false stops the prediction after the
    /// submission that ran, with [`Error::Cancelled`]; the predictor stays usable.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn predict_with_progress(
        &mut self,
        image: &RgbImage,
        opts: RunOptions,
        progress: &mut dyn FnMut(u32, u32) -> bool,
    ) -> Result<Prediction> {
        pollster::block_on(self.predict_host(image, opts, Some(progress)))
    }

    async fn predict_host(
        &mut self,
        image: &RgbImage,
        opts: RunOptions,
        progress: Option<&mut dyn FnMut(u32, u32) -> bool>,
    ) -> Result<Prediction> {
        if self.needs_host_io(image.width, image.height) {
            return self.predict_host_io(image, opts, progress).await;
        }
        let samples = self.submit(Input::Host(image), opts, true, progress)?;
        self.read_prediction(samples).await
    }

    /// [`Predictor::predict`] from an image already on the device.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn predict_gpu(&mut self, image: GpuImage<'_>, opts: RunOptions) -> Result<Prediction> {
        let samples = self.submit(Input::Gpu(image), opts, true, None)?;
        pollster::block_on(self.read_prediction(samples))
    }

    async fn read_prediction(&self, samples: u32) -> Result<Prediction> {
        let io = self.current_io()?;
        let planes: Vec<f32> = bytemuck::pod_collect_to_vec(
            &self
                .ctx
                .map_read_async(&io.readback, "prediction readback")
                .await?,
        );
        let n = io.width as usize * io.height as usize;
        Ok(Prediction {
            width: io.width,
            height: io.height,
            samples,
            depth: planes[..n].to_vec(),
            epistemic: planes[n..2 * n].to_vec(),
            aleatoric: planes[2 * n..3 * n].to_vec(),
            total: planes[3 * n..].to_vec(),
        })
    }

    /// Records and submits every pass; returns the number of samples.
    /// The samples of a prediction with `opts`: passes x members.
    fn samples(&self, opts: RunOptions) -> Result<u32> {
        if opts.passes == 0 {
            return Err(Error::invalid("passes", "expected at least 1, got 0"));
        }
        let members = self.members.len() as u32;
        opts.passes
            .checked_mul(members)
            .filter(|s| opts.first_pass.checked_add(opts.passes).is_some() && *s < u32::MAX)
            .ok_or_else(|| {
                Error::invalid(
                    "passes",
                    format!("{} passes x {members} members is too many", opts.passes),
                )
            })
    }

    /// Whether a `w` x `h` host image is too large for the device to hold its upload or its
    /// output planes in one binding (12 MP and more under WebGPU's default limits).
    fn needs_host_io(&self, w: u32, h: u32) -> bool {
        let limits = self.ctx.limits();
        let most = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let pixels = u64::from(w) * u64::from(h);
        16 * pixels > most || (3 * pixels).div_ceil(4) * 4 > most
    }

    /// A host image too large for the device's bindings: resized to the model's input on the
    /// host (preprocess.wgsl's definition, `preprocess::reference`), the passes on the GPU as
    /// always, and the model-size accumulators read back and resized to the image on the host
    /// (`finalize::reference_planes`). Host memory: the image, the 4 output planes and one f32
    /// plane of the image during the resize.
    async fn predict_host_io(
        &mut self,
        image: &RgbImage,
        opts: RunOptions,
        progress: Option<&mut dyn FnMut(u32, u32) -> bool>,
    ) -> Result<Prediction> {
        let samples = self.samples(opts)?;
        image.check()?;
        let (w, h) = (image.width, image.height);
        let (mh, mw) = (self.meta.height, self.meta.width);
        let input = preprocess::reference(&image.data, h, w, mh, mw, self.normalization());
        let ctx = self.ctx.clone();
        ctx.queue
            .write_buffer(&self.ws.input().buffer, 0, bytemuck::cast_slice(&input));
        self.record_passes(opts, samples, None, false, progress)?;
        let acc = ctx.read_f32_async(&self.ws.acc).await?;
        let n = elements(&[mh, mw]);
        let acc = Accumulators {
            mean: acc[..n].to_vec(),
            m2: acc[n..2 * n].to_vec(),
            alea_mean: acc[2 * n..3 * n].to_vec(),
            count: samples,
        };
        let [depth, epistemic, aleatoric, total] = finalize::reference_planes(&acc, mh, mw, h, w);
        Ok(Prediction {
            width: w,
            height: h,
            samples,
            depth,
            epistemic,
            aleatoric,
            total,
        })
    }

    fn submit(
        &mut self,
        input: Input<'_>,
        opts: RunOptions,
        readback: bool,
        progress: Option<&mut dyn FnMut(u32, u32) -> bool>,
    ) -> Result<u32> {
        let samples = self.samples(opts)?;
        let gpu_preprocess = self.prepare(input, samples)?;
        let io = self.current_io()?;
        let preprocess = match (&gpu_preprocess, &io.host) {
            (Some(p), _) => p,
            (None, Some(host)) => &host.preprocess,
            (None, None) => return Err(Error::internal("predictor", "no preprocessing step")),
        };
        self.record_passes(opts, samples, Some((preprocess, io)), readback, progress)?;
        Ok(samples)
    }

    /// Records and submits every pass of a prediction: with `gpu_io`, preprocessing before the
    /// first pass and the finalize step (and with `readback` the copy to the readback buffer)
    /// after the last; without, the input tensor must already hold the network input and the
    /// accumulators are the result. With `progress`, each submission is waited for and
    /// reported; a false answer stops before the next.
    fn record_passes(
        &self,
        opts: RunOptions,
        samples: u32,
        gpu_io: Option<(&Preprocess, &ImageIo)>,
        readback: bool,
        mut progress: Option<&mut dyn FnMut(u32, u32) -> bool>,
    ) -> Result<()> {
        let ctx = self.ctx.clone();

        let n_ops = self.ws.plan.ops.len();
        let repeat_from = self.ws.plan.repeat_from;
        // MC samples per dispatch (an ensemble's plan has 1: one member per dispatch).
        let batch = self.ws.plan.batch;
        let most = (PASSES_PER_SUBMISSION / batch).max(1) * batch;
        // Samples per submission, in whole batches (each starting at a pass of its own, so the
        // dispatches do not depend on it): the unit of progress reports and of stopping. With
        // progress, one batch first, then what the last submission's time per sample says fits
        // PROGRESS_SECONDS, so that a slow device still answers a stop within about that;
        // without, the most the pass table holds.
        let mut per_chunk = if progress.is_some() { batch } else { most };
        let mut q = 0u32;
        while q < samples {
            let chunk_end = q.saturating_add(per_chunk).min(samples);
            let started = progress.is_some().then(std::time::Instant::now);
            let starts: Vec<u32> = (q..chunk_end).step_by(batch as usize).collect();
            let table: Vec<PassInfo> = starts
                .iter()
                .map(|&s| PassInfo {
                    index: opts.first_pass + s % opts.passes,
                    count: s + 1,
                    samples: batch.min(chunk_end - s),
                    ..PassInfo::new(0, opts.seed)
                })
                .collect();
            ctx.scoped("recording a prediction", || {
                ctx.queue
                    .write_buffer(&self.table, 0, bytemuck::cast_slice(&table));
                let mut enc = ctx
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("prediction"),
                    });
                for (i, (&s, info)) in starts.iter().zip(&table).enumerate() {
                    let member = (s / opts.passes) as usize;
                    let entry = i as u64 * PASS_INFO_BYTES;
                    enc.copy_buffer_to_buffer(
                        &self.table,
                        entry,
                        &self.ws.pass_info,
                        0,
                        PASS_INFO_BYTES,
                    );
                    if s == 0 {
                        if let Some((preprocess, _)) = gpu_io {
                            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                                label: Some("preprocess"),
                                timestamp_writes: None,
                            });
                            preprocess.encode(&mut pass);
                        }
                        self.members[0].record(&mut enc, 0..repeat_from, 1);
                    }
                    self.members[member].record(&mut enc, repeat_from..n_ops, info.samples);
                }
                if let (true, Some((_, io))) = (chunk_end == samples, gpu_io) {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("finalize"),
                        timestamp_writes: None,
                    });
                    io.finalize.encode(&mut pass);
                    drop(pass);
                    if readback {
                        enc.copy_buffer_to_buffer(
                            &io.out.buffer,
                            0,
                            &io.readback,
                            0,
                            io.out.len as u64 * 4,
                        );
                    }
                }
                ctx.queue.submit([enc.finish()]);
                Ok(())
            })?;
            if let (Some(report), Some(started)) = (progress.as_mut(), started) {
                ctx.wait("a submission of passes")?;
                if !report(chunk_end, samples) && chunk_end < samples {
                    return Err(Error::Cancelled {
                        done: chunk_end,
                        of: samples,
                    });
                }
                let per_sample = started.elapsed().as_secs_f64() / f64::from(chunk_end - q);
                let fit = (PROGRESS_SECONDS / per_sample.max(1e-9)) as u32 / batch * batch;
                per_chunk = fit.clamp(batch, most);
            }
            q = chunk_end;
        }
        Ok(())
    }
}

/// Refuses a texture the preprocessing cannot read.
fn check_texture(texture: &wgpu::Texture) -> Result<()> {
    let bad = |reason: String| Err(Error::invalid("input texture", reason));
    if texture.format() != wgpu::TextureFormat::Rgba8Unorm {
        return bad(format!("expected format Rgba8Unorm, got {:?}", texture.format()));
    }
    if !texture.usage().contains(wgpu::TextureUsages::TEXTURE_BINDING) {
        return bad(format!("expected TEXTURE_BINDING usage, got {:?}", texture.usage()));
    }
    if texture.dimension() != wgpu::TextureDimension::D2
        || texture.depth_or_array_layers() != 1
        || texture.sample_count() != 1
    {
        return bad("expected one 2-D layer, not multisampled".into());
    }
    Ok(())
}
