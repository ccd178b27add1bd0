//! [`Session`]: one stream's predictions on a [`GpuModel`]: its activations, accumulators,
//! pass table and image buffers, bound to the model's weights.

use std::sync::Arc;
use std::time::Duration;

use crate::bayes::anytime::StopRule;
use crate::bayes::input::{texture_view, ImageView, Input};
use crate::bayes::model::GpuModel;
use crate::gpu::{GpuContext, StorageBuffer, Wait};
use crate::graph::{MemberNet, MemberWeights, Workspace};
use crate::kernels::elements;
use crate::kernels::finalize::{self, Finalize};
use crate::kernels::preprocess::{self, Normalization, Preprocess, Source};
use crate::kernels::welford_update::Accumulators;
use crate::kernels::{PassInfo, PASS_INFO_BYTES};
use crate::model::{DropoutSettings, ModelMeta};
use crate::{Error, Result};

/// Pass-table entries (one per batch of samples) one submission carries; a prediction of more is split into
/// several submissions. Fixed, so that memory does not grow with M.
pub const PASSES_PER_SUBMISSION: u32 = 256;

/// About how long one submission of a prediction with progress runs, in seconds.
const PROGRESS_SECONDS: f64 = 0.5;

/// Settings of one prediction: `RunOptions::new(passes).with_seed(seed)`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct RunOptions {
    /// MC dropout: the number of passes M. Ensemble: passes per member (usually 1).
    pub passes: u32,
    /// Seed of the dropout masks.
    pub seed: u64,
    /// Pass index of the first pass (the RNG counter); passes use first_pass..first_pass + M.
    pub first_pass: u32,
    /// The longest a blocking call waits for the device (None, the default: as long as it
    /// takes); past it, [`Error::Timeout`] and the session stays usable.
    pub timeout: Option<Duration>,
    /// Anytime MC dropout: stop, in whole batches, where one more batch, as long as the
    /// latest, would end past this wall-clock time from the first batch's submission (at
    /// least one batch runs; the upload before and the finalize and readback after are not
    /// counted). `passes` is then the most.
    pub budget: Option<Duration>,
    /// Anytime MC dropout: stop, in whole batches, once the mean relative change of the
    /// per-pixel standard deviation (at the model's size) over the latest batch falls below
    /// this (from the second batch on). `passes` is then the most.
    pub until_converged: Option<f32>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            passes: 8,
            seed: 0,
            first_pass: 0,
            timeout: None,
            budget: None,
            until_converged: None,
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

    /// The longest a wait for the device may take.
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = Some(timeout);
        self
    }

    /// As many MC samples of the `passes` as fit in `budget` ([`RunOptions::budget`]).
    pub fn with_budget(mut self, budget: Duration) -> Self {
        self.budget = Some(budget);
        self
    }

    /// [`RunOptions::with_budget`] from a number of milliseconds, as the CLI and the Python
    /// package take it: a negative, NaN or infinite one is an error, not a panic.
    pub fn with_budget_ms(self, ms: f64) -> Result<Self> {
        if !(ms.is_finite() && ms >= 0.0) {
            return Err(Error::invalid(
                "budget",
                format!("expected a number of milliseconds of at least 0, got {ms}"),
            ));
        }
        Ok(self.with_budget(Duration::from_secs_f64(ms / 1e3)))
    }

    /// Samples until the per-pixel standard deviation settles within `tolerance`
    /// ([`RunOptions::until_converged`]).
    pub fn with_until_converged(mut self, tolerance: f32) -> Self {
        self.until_converged = Some(tolerance);
        self
    }

    /// Whether the prediction may stop before its passes.
    pub fn is_anytime(&self) -> bool {
        self.budget.is_some() || self.until_converged.is_some()
    }
}

/// The predictive distribution at the image's size, read back to the CPU. Row-major planes.
/// [`Session::predict_into`] refills one in place (its planes keep their capacity).
#[derive(Clone, Debug, Default, PartialEq)]
#[non_exhaustive]
pub struct Prediction {
    pub width: u32,
    pub height: u32,
    /// Number of samples folded in (M, or members x passes; for an anytime prediction the
    /// passes it ran, a whole number of batches unless it ran them all).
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

/// GPU memory held by a session, in bytes, by class: its own, and the weights of its model
/// (shared by every session on the model, on the device once).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
#[non_exhaustive]
pub struct MemoryReport {
    /// Weights of every member, as repacked for the kernels: the model's, shared by all its
    /// sessions; for a streamed ensemble ([`crate::ModelConfig::resident`]), the session's
    /// own weight slots.
    pub weights: u64,
    /// Activation slots after reuse.
    pub activations: u64,
    /// The two textures convs copy their inputs into where the device reads through
    /// textures ([`crate::ConvReads::Texture`]); 0 elsewhere.
    pub input_textures: u64,
    /// The transformed inputs and GEMM sums between a Winograd conv's kernels, one pair for
    /// every Winograd conv of the network ([`crate::Winograd`]); 0 where none runs.
    pub winograd: u64,
    /// The per-pixel accumulators (3 floats per pixel at the model's size).
    pub accumulators: u64,
    /// Image upload, output planes, readback staging and the pass table.
    pub staging: u64,
    /// Kernel parameter uniforms and the per-pass uniform.
    pub uniforms: u64,
}

impl MemoryReport {
    /// Everything, the shared weights included.
    pub fn total(&self) -> u64 {
        self.weights
            + self.activations
            + self.input_textures
            + self.winograd
            + self.accumulators
            + self.staging
            + self.uniforms
    }
}

/// Image sizes whose buffers a session keeps, the least recently used dropped first: two
/// or three cameras of different sizes do not rebuild them on every switch.
pub const IMAGE_SIZES_CACHED: usize = 4;

/// The buffers of one image size: the output planes and their readback, the finalize step,
/// and (made at the first host image of this size) the upload buffer with its preprocessing.
pub(crate) struct ImageIo {
    width: u32,
    height: u32,
    pub(crate) host: Option<HostUpload>,
    /// The preprocessing of the last GPU input of this size, bound to it: a camera that
    /// renders into the same texture every frame rebinds nothing.
    gpu: Option<(GpuSource, Preprocess)>,
    out: StorageBuffer,
    readback: wgpu::Buffer,
    pub(crate) finalize: Finalize,
    out_bytes: u64,
}

/// The device-side image a GPU input's preprocessing step is bound to (the handle keeps it
/// alive until another image of that size replaces it).
#[derive(PartialEq, Eq)]
enum GpuSource {
    Texture(wgpu::Texture),
    Buffer(wgpu::Buffer),
}

pub(crate) struct HostUpload {
    rgb: StorageBuffer,
    pub(crate) preprocess: Preprocess,
}


/// A prediction recorded and submitted, waiting to be read back.
enum Started {
    /// On the device: the output planes at the image's size.
    Device { samples: u32 },
    /// An image too large for the device's bindings: the accumulators at the model's size,
    /// resized to `w` x `h` on the host.
    HostIo { samples: u32, w: u32, h: u32 },
}

/// One stream's predictions on a [`GpuModel`] (made by [`GpuModel::session`]). Each session
/// has its own buffers, so sessions on one model predict at once from different threads;
/// one session predicts one image at a time (`&mut self`).
///
/// One way in, over any [`Input`]: [`Session::predict`] (blocking, native),
/// [`Session::predict_into`] (the same into the caller's planes),
/// [`Session::predict_async`] (a `Send` future), [`Session::predict_with_progress`],
/// and [`Session::run`] / [`Session::encode`], which leave the result on the device.
pub struct Session {
    model: Arc<GpuModel>,
    pub(crate) ctx: Arc<GpuContext>,
    pub(crate) ws: Workspace,
    /// One net per member, bound to the model's weights; or, for a streamed ensemble, one
    /// per weight slot of `slots`.
    pub(crate) members: Vec<MemberNet>,
    /// A streamed ensemble's weight slots, the session's own (empty otherwise).
    slots: Vec<MemberWeights>,
    table: wgpu::Buffer,
    /// Most recently used last; at most [`IMAGE_SIZES_CACHED`].
    pub(crate) io: Vec<ImageIo>,
    /// A host image's packed words, kept from one upload to the next.
    words: Vec<u32>,
    /// This session's latest submission: what its waits wait for.
    last: Option<wgpu::SubmissionIndex>,
    /// What anytime predictions read the time from (None: a monotonic clock of the host).
    clock: Option<Clock>,
}

/// A clock for anytime predictions: the time since some fixed instant.
type Clock = Box<dyn Fn() -> Duration + Send + Sync>;

impl Session {
    /// A session on `model` (see [`GpuModel::session`]).
    pub fn new(model: Arc<GpuModel>) -> Result<Self> {
        let ctx = model.ctx.clone();
        let ws = Workspace::new(&ctx, model.plan.clone())?;
        let slots = match &model.streamed {
            Some(streamed) => (0..streamed.slots)
                .map(|_| MemberWeights::upload(&ctx, &streamed.members[0], streamed.precision))
                .collect::<Result<Vec<_>>>()?,
            None => Vec::new(),
        };
        let weights = if slots.is_empty() {
            &model.members
        } else {
            &slots
        };
        let members = weights
            .iter()
            .map(|w| MemberNet::new(&ctx, &ws, w, model.head))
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
            model,
            ctx,
            ws,
            members,
            slots,
            table,
            io: Vec::new(),
            words: Vec::new(),
            last: None,
            clock: None,
        })
    }

    /// Reads the time of anytime predictions ([`RunOptions::budget`]) from `clock`, the time
    /// since some fixed instant, instead of the host's monotonic clock: for tests that must not
    /// depend on the machine's speed, and in the browser, which has no clock of the standard
    /// library's (there a budget needs one: `performance.now()` or `Date.now()`).
    pub fn set_clock(&mut self, clock: impl Fn() -> Duration + Send + Sync + 'static) {
        self.clock = Some(Box::new(clock));
    }

    /// The model this session predicts with.
    pub fn model(&self) -> &Arc<GpuModel> {
        &self.model
    }

    /// The device this session runs on.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    fn meta(&self) -> &ModelMeta {
        self.model.meta()
    }

    /// The dropout in effect.
    pub fn dropout(&self) -> &DropoutSettings {
        self.model.dropout()
    }

    /// GPU memory held now, by class: this session's own, and its model's weights.
    pub fn memory(&self) -> MemoryReport {
        let (mut io_bytes, mut io_uniforms) = (0, 0);
        for io in &self.io {
            io_bytes += io.out_bytes * 2;
            io_uniforms += io.finalize.uniform_bytes();
            if let Some(host) = &io.host {
                io_bytes += host.rgb.len as u64 * 4;
                io_uniforms += host.preprocess.uniform_bytes();
            }
            if let Some((_, preprocess)) = &io.gpu {
                io_uniforms += preprocess.uniform_bytes();
            }
        }
        let member_uniforms: u64 = self.members.iter().map(|m| m.uniform_bytes).sum();
        let slots: u64 = self.slots.iter().map(|s| s.bytes).sum();
        MemoryReport {
            weights: self.model.weight_bytes() + slots,
            activations: self.ws.activation_bytes(),
            input_textures: self.ws.input_texture_bytes(),
            winograd: self.ws.winograd_bytes(),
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
        let (mh, mw) = (self.meta().height, self.meta().width);
        let finalize = Finalize::new(ctx, &self.ws.acc, mh, mw, &out, h, w, 1)?;
        self.io.push(ImageIo {
            width: w,
            height: h,
            host: None,
            gpu: None,
            out,
            readback,
            finalize,
            out_bytes,
        });
        Ok(())
    }

    fn normalization(&self) -> Normalization {
        Normalization {
            mean: self.meta().mean,
            std: self.meta().std,
        }
    }

    /// The buffers of the image being predicted (the most recent entry).
    pub(crate) fn current_io(&self) -> Result<&ImageIo> {
        self.io
            .last()
            .ok_or_else(|| Error::internal("session", "no image buffers"))
    }

    /// Sizes the image buffers for `input`, uploads a host image, binds the preprocessing
    /// step of a GPU input (kept while the same image comes again), and sets the number of
    /// samples the finalize step divides by.
    pub(crate) fn prepare(&mut self, input: Input<'_>, samples: u32) -> Result<()> {
        self.ctx.check_lost("preparing a prediction")?;
        let (w, h) = input.size();
        if w == 0 || h == 0 {
            return Err(Error::invalid("image", format!("expected a non-empty image, got {w}x{h}")));
        }
        self.select_io(w, h)?;
        let norm = self.normalization();
        let (mh, mw) = (self.meta().height, self.meta().width);
        let ctx = self.ctx.clone();
        let dst = self.ws.input();
        let io = self
            .io
            .last_mut()
            .ok_or_else(|| Error::internal("session", "no image buffers"))?;
        io.finalize.set_passes(&ctx, samples);
        match input {
            Input::Host(view) => {
                view.check()?;
                if io.host.is_none() {
                    let words = (w as usize * h as usize * 3).div_ceil(4);
                    let rgb = ctx.storage_zeroed(&format!("image {w}x{h}"), words)?;
                    let preprocess = Preprocess::new(&ctx, &rgb, h, w, &dst, mh, mw, norm)?;
                    io.host = Some(HostUpload { rgb, preprocess });
                }
                let host = io
                    .host
                    .as_ref()
                    .ok_or_else(|| Error::internal("session", "no upload buffer"))?;
                // The upload buffer and its step were made for this size: only the bytes
                // change from one image to the next.
                view.pack_into(&mut self.words);
                ctx.queue
                    .write_buffer(&host.rgb.buffer, 0, bytemuck::cast_slice(&self.words));
                Ok(())
            }
            Input::Texture(texture) => {
                let key = GpuSource::Texture(texture.clone());
                if io.gpu.as_ref().is_some_and(|(k, _)| *k == key) {
                    return Ok(());
                }
                let view = texture_view(&ctx, texture)?;
                let src = Source::Texture(&view);
                let step = Preprocess::with_source(&ctx, src, h, w, &dst, mh, mw, norm)?;
                io.gpu = Some((key, step));
                Ok(())
            }
            Input::Rgb8Buffer { buffer, .. } => {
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
                let key = GpuSource::Buffer(buffer.clone());
                if io.gpu.as_ref().is_some_and(|(k, _)| *k == key) {
                    return Ok(());
                }
                let src = Source::Words(buffer);
                let step = Preprocess::with_source(&ctx, src, h, w, &dst, mh, mw, norm)?;
                io.gpu = Some((key, step));
                Ok(())
            }
        }
    }

    /// Runs a prediction and leaves it on the device: the returned buffer holds 4 planes of
    /// `height x width` f32 (depth, epistemic, aleatoric, total), valid for work submitted
    /// after this call on the same queue, until the session's next call. A host image too
    /// large for the device's bindings is refused (see [`Session::predict`]).
    pub fn run<'a>(&mut self, input: impl Into<Input<'a>>, opts: RunOptions) -> Result<&wgpu::Buffer> {
        let submitted = self.submit(input.into(), opts, false, NO_PROGRESS, true);
        #[cfg(not(target_arch = "wasm32"))]
        pollster::block_on(submitted)?;
        // The browser cannot block: what waits between batches is refused there.
        #[cfg(target_arch = "wasm32")]
        {
            refuse_anytime(opts, "run", "cannot wait in the browser")?;
            ready(submitted)
                .ok_or_else(|| Error::internal("run", "a prediction waited in the browser"))??;
        }
        Ok(&self.current_io()?.out.buffer)
    }

    /// Records a whole prediction into the host's `encoder` without submitting it, and hands
    /// back the buffer its 4 planes will be in (as [`Session::run`]) once the host submits.
    /// One encoder holds at most one submission's passes ([`PASSES_PER_SUBMISSION`] batches
    /// of samples; more is refused), and one prediction per session: the pass table and
    /// image buffers are the session's own, so record the next one after submitting.
    pub fn encode<'a>(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        input: impl Into<Input<'a>>,
        opts: RunOptions,
    ) -> Result<&wgpu::Buffer> {
        let samples = self.samples(opts)?;
        refuse_anytime(opts, "encode", "records without submitting")?;
        if self.model.streamed.is_some() {
            return Err(Error::invalid(
                "encode",
                "a streamed ensemble writes each member's weights into its slot between \
                 submissions, which one encoder cannot hold (use run, or keep the members \
                 resident)",
            ));
        }
        let most = self.samples_per_submission();
        if samples > most {
            return Err(Error::invalid(
                "passes",
                format!(
                    "one encoder holds at most {most} samples on this session, got {samples} \
                     (use run, which splits them into submissions)"
                ),
            ));
        }
        let input = input.into();
        self.prepare(input, samples)?;
        let io = self.current_io()?;
        let preprocess = io.preprocess(&input)?;
        let ctx = self.ctx.clone();
        ctx.scoped("recording a prediction", || {
            self.record_chunk(encoder, opts, 0, samples, true, Some((preprocess, io)), false);
            Ok(())
        })?;
        Ok(&self.current_io()?.out.buffer)
    }

    /// Runs a prediction and reads it back. A host image whose upload or output planes the
    /// device cannot hold in one binding is resized on the host, within 1e-5 of the GPU's
    /// resize ([`Session::run`] refuses it).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn predict<'a>(&mut self, input: impl Into<Input<'a>>, opts: RunOptions) -> Result<Prediction> {
        let mut out = Prediction::default();
        self.predict_into(input, opts, &mut out)?;
        Ok(out)
    }

    /// [`Session::predict`] into the caller's `out`, whose planes are refilled in place: in
    /// steady state (the same image size) nothing of the size of a plane is allocated.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn predict_into<'a>(
        &mut self,
        input: impl Into<Input<'a>>,
        opts: RunOptions,
        out: &mut Prediction,
    ) -> Result<()> {
        pollster::block_on(async {
            let started = self.start(input.into(), opts, NO_PROGRESS, true).await?;
            self.finish(started, opts, out, true).await
        })
    }

    /// [`Session::predict`] as a `Send` future: the same passes and the same bits, anytime
    /// predictions included (the waits between their batches are awaited). On the web the
    /// browser answers the readback and wakes it. Natively it never blocks the calling
    /// thread: each poll polls the device once and asks to be polled again, so the executor
    /// spins on it while the device works; on a CPU adapter, which computes on the host's
    /// cores, that spinning takes a core from it, and a blocking [`Session::predict`] on a
    /// thread of its own (`tokio::task::spawn_blocking`) is faster.
    pub async fn predict_async<'a>(
        &mut self,
        input: impl Into<Input<'a>>,
        opts: RunOptions,
    ) -> Result<Prediction> {
        let started = self.start(input.into(), opts, NO_PROGRESS, false).await?;
        let mut out = Prediction::default();
        self.finish(started, opts, &mut out, false).await?;
        Ok(out)
    }

    /// [`Session::predict`], calling `progress(done, total)` each time a submission of
    /// passes has finished on the device (one batch first, then as many whole batches as
    /// about half a second holds, at most 256 passes, and at the end): a progress bar, or a
    /// way to stop. Returning false stops the prediction after the
    /// submission that ran, with [`Error::Cancelled`]; the session stays usable.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn predict_with_progress<'a>(
        &mut self,
        input: impl Into<Input<'a>>,
        opts: RunOptions,
        progress: &mut dyn FnMut(u32, u32) -> bool,
    ) -> Result<Prediction> {
        let mut out = Prediction::default();
        pollster::block_on(async {
            let started = self.start(input.into(), opts, Some(progress), true).await?;
            self.finish(started, opts, &mut out, true).await
        })?;
        Ok(out)
    }

    /// Records and submits a prediction, on the device where it fits, else through the
    /// host-side resize; waits between batches (progress, anytime) block with `blocking`.
    async fn start<P: FnMut(u32, u32) -> bool>(
        &mut self,
        input: Input<'_>,
        opts: RunOptions,
        progress: Option<P>,
        blocking: bool,
    ) -> Result<Started> {
        let (w, h) = input.size();
        if let Input::Host(view) = input {
            if self.needs_host_io(w, h) {
                let samples = self.start_host_io(view, opts, progress, blocking).await?;
                return Ok(Started::HostIo { samples, w, h });
            }
        }
        let samples = self.submit(input, opts, true, progress, blocking).await?;
        Ok(Started::Device { samples })
    }

    /// Reads a started prediction back into `out`, waiting for this session's last
    /// submission (blocking or not, at most `opts.timeout`).
    async fn finish(
        &mut self,
        started: Started,
        opts: RunOptions,
        out: &mut Prediction,
        blocking: bool,
    ) -> Result<()> {
        let ctx = self.ctx.clone();
        let wait = Wait {
            index: self.last.clone(),
            timeout: opts.timeout,
            blocking,
        };
        match started {
            Started::Device { samples } => {
                let io = self.current_io()?;
                let (w, h) = (io.width, io.height);
                let n = w as usize * h as usize;
                let filled = ctx
                    .mapped(&io.readback, "prediction readback", wait, |bytes| {
                        let planes: &[f32] = bytemuck::try_cast_slice(bytes).map_err(|e| {
                            Error::internal("prediction readback", e.to_string())
                        })?;
                        if planes.len() < 4 * n {
                            return Err(Error::internal(
                                "prediction readback",
                                format!("{} floats for 4 planes of {n}", planes.len()),
                            ));
                        }
                        refill(&mut out.depth, &planes[..n]);
                        refill(&mut out.epistemic, &planes[n..2 * n]);
                        refill(&mut out.aleatoric, &planes[2 * n..3 * n]);
                        refill(&mut out.total, &planes[3 * n..4 * n]);
                        Ok(())
                    })
                    .await;
                filled??;
                out.width = w;
                out.height = h;
                out.samples = samples;
                Ok(())
            }
            Started::HostIo { samples, w, h } => {
                let acc = ctx.read_f32_async(&self.ws.acc, wait).await?;
                let (mh, mw) = (self.meta().height, self.meta().width);
                let n = elements(&[mh, mw]);
                let acc = Accumulators {
                    mean: acc[..n].to_vec(),
                    m2: acc[n..2 * n].to_vec(),
                    alea_mean: acc[2 * n..3 * n].to_vec(),
                    count: samples,
                };
                let [depth, epistemic, aleatoric, total] =
                    finalize::reference_planes(&acc, mh, mw, h, w);
                *out = Prediction {
                    width: w,
                    height: h,
                    samples,
                    depth,
                    epistemic,
                    aleatoric,
                    total,
                };
                Ok(())
            }
        }
    }

    /// The samples of a prediction with `opts`: passes x members.
    fn samples(&self, opts: RunOptions) -> Result<u32> {
        if opts.passes == 0 {
            return Err(Error::invalid("passes", "expected at least 1, got 0"));
        }
        let members = self.model.member_count() as u32;
        if opts.is_anytime() && members > 1 {
            return Err(Error::invalid(
                "anytime prediction",
                format!(
                    "a budget or a convergence tolerance stops MC dropout passes; this is an \
                     ensemble of {members} members, which runs them all"
                ),
            ));
        }
        if let Some(tol) = opts.until_converged {
            if !(tol.is_finite() && tol >= 0.0) {
                return Err(Error::invalid(
                    "convergence tolerance",
                    format!("expected a finite value of at least 0, got {tol}"),
                ));
            }
        }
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

    /// The most samples one submission runs (whole batches whose pass info the table holds).
    fn samples_per_submission(&self) -> u32 {
        let batch = self.ws.plan.batch;
        (PASSES_PER_SUBMISSION / batch).max(1) * batch
    }

    /// Whether a `w` x `h` host image is too large for the device to hold its upload or its
    /// output planes in one binding.
    fn needs_host_io(&self, w: u32, h: u32) -> bool {
        let limits = self.ctx.limits();
        let most = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        let pixels = u64::from(w) * u64::from(h);
        16 * pixels > most || (3 * pixels).div_ceil(4) * 4 > most
    }

    /// A host image too large for the device's bindings: resized to the model's input on the
    /// host (preprocess.wgsl's definition, `preprocess::reference`) and the passes recorded
    /// on the GPU as always; [`Session::finish`] reads the model-size accumulators back and
    /// resizes them to the image on the host (`finalize::reference_planes`). Host memory:
    /// the image, the 4 output planes and one f32 plane of the image during the resize.
    async fn start_host_io<P: FnMut(u32, u32) -> bool>(
        &mut self,
        view: ImageView<'_>,
        opts: RunOptions,
        progress: Option<P>,
        blocking: bool,
    ) -> Result<u32> {
        let samples = self.samples(opts)?;
        self.ctx.check_lost("preparing a prediction")?;
        view.check()?;
        let (w, h) = view.size();
        let (mh, mw) = (self.meta().height, self.meta().width);
        let input = preprocess::reference(&view.to_rgb(), h, w, mh, mw, self.normalization());
        self.ctx
            .queue
            .write_buffer(&self.ws.input().buffer, 0, bytemuck::cast_slice(&input));
        let (last, done) = self
            .record_passes(opts, samples, None, false, progress, blocking)
            .await?;
        self.last = last;
        Ok(done)
    }

    async fn submit<P: FnMut(u32, u32) -> bool>(
        &mut self,
        input: Input<'_>,
        opts: RunOptions,
        readback: bool,
        progress: Option<P>,
        blocking: bool,
    ) -> Result<u32> {
        let samples = self.samples(opts)?;
        self.prepare(input, samples)?;
        let io = self.current_io()?;
        let preprocess = io.preprocess(&input)?;
        let (last, done) = self
            .record_passes(opts, samples, Some((preprocess, io)), readback, progress, blocking)
            .await?;
        self.last = last;
        Ok(done)
    }

    /// Records and submits every pass of a prediction: with `gpu_io`, preprocessing before the
    /// first pass and the finalize step (and with `readback` the copy to the readback buffer)
    /// after the last; without, the input tensor must already hold the network input and the
    /// accumulators are the result. With `progress`, each submission is waited for (at most
    /// `opts.timeout`) and reported; a false answer stops before the next. An anytime
    /// prediction ([`RunOptions::is_anytime`]) submits one batch at a time, waits for each and
    /// stops where its [`StopRule`] says, then finalizes what ran. The waits block with
    /// `blocking`, else they are awaited. Returns the last submission and the samples that ran.
    async fn record_passes<P: FnMut(u32, u32) -> bool>(
        &self,
        opts: RunOptions,
        samples: u32,
        gpu_io: Option<(&Preprocess, &ImageIo)>,
        readback: bool,
        mut progress: Option<P>,
        blocking: bool,
    ) -> Result<(Option<wgpu::SubmissionIndex>, u32)> {
        let ctx = self.ctx.clone();
        let batch = self.ws.plan.batch;
        let most = self.samples_per_submission();
        let mut stop = self.stop_rule(opts)?;
        // Samples per submission, in whole batches (each starting at a pass of its own, so the
        // dispatches do not depend on it): the unit of progress reports and of stopping. With
        // progress, one batch first, then what the last submission's time per sample says fits
        // PROGRESS_SECONDS, so that a slow device still answers a stop within about that;
        // anytime, one batch each; else the most the pass table holds.
        let mut per_chunk = if progress.is_some() || stop.is_some() {
            batch
        } else {
            most
        };
        let submit = |q: u32, chunk_end: u32, finish: bool| {
            ctx.scoped("recording a prediction", || {
                let mut enc = ctx
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("prediction"),
                    });
                self.record_chunk(&mut enc, opts, q, chunk_end, finish, gpu_io, readback);
                Ok(ctx.queue.submit([enc.finish()]))
            })
        };
        let mut last = None;
        let mut q = 0u32;
        while q < samples {
            let mut chunk_end = q.saturating_add(per_chunk).min(samples);
            if let Some(streamed) = &self.model.streamed {
                // A member's samples are submitted after its weights are written into its
                // slot, and never with another member's.
                let member = q / opts.passes;
                chunk_end = chunk_end.min((member + 1) * opts.passes);
                if q.is_multiple_of(opts.passes) {
                    let slot = (member % streamed.slots) as usize;
                    let host = &streamed.members[member as usize];
                    ctx.scoped("writing a member into its weight slot", || {
                        self.slots[slot].write(&ctx, host)
                    })?;
                    if let Some(bias) = host.head_bias() {
                        self.members[slot].set_head_bias(&ctx, bias);
                    }
                }
            }
            // Progress comes through the native blocking calls alone (the browser's clock is
            // not the standard library's).
            let started = progress.is_some().then(std::time::Instant::now);
            let index = submit(q, chunk_end, chunk_end == samples)?;
            last = Some(index.clone());
            if progress.is_some() || stop.is_some() {
                let wait = Wait {
                    index: Some(index),
                    timeout: opts.timeout,
                    blocking,
                };
                ctx.finished(wait, "a submission of passes").await?;
            }
            if let (Some(report), Some(started)) = (progress.as_mut(), started) {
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
            if let Some(rule) = stop.as_mut() {
                per_chunk = batch;
                if q < samples && self.stops_after(rule, q, opts, blocking).await? {
                    // The finalize step divides by the samples that ran, as a prediction of
                    // that many passes does.
                    if let Some((_, io)) = gpu_io {
                        io.finalize.set_passes(&ctx, q);
                    }
                    last = Some(submit(q, q, true)?);
                    return Ok((last, q));
                }
            }
        }
        Ok((last, samples))
    }

    /// The stop rule of an anytime prediction (None for one that runs all its passes).
    fn stop_rule(&self, opts: RunOptions) -> Result<Option<StopRule>> {
        if !opts.is_anytime() {
            return Ok(None);
        }
        #[cfg(target_arch = "wasm32")]
        if opts.budget.is_some() && self.clock.is_none() {
            return Err(Error::invalid(
                "anytime prediction",
                "a budget in the browser needs the page's clock (Session::set_clock)",
            ));
        }
        Ok(Some(StopRule::new(
            opts.budget,
            opts.until_converged,
            self.now(),
        )))
    }

    /// The session's clock: [`Session::set_clock`]'s, or the host's monotonic one (in the
    /// browser, without a clock set, always zero: only a budget reads it, and it is refused).
    fn now(&self) -> Duration {
        if let Some(clock) = &self.clock {
            return clock();
        }
        #[cfg(not(target_arch = "wasm32"))]
        {
            static ORIGIN: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
            ORIGIN.get_or_init(std::time::Instant::now).elapsed()
        }
        #[cfg(target_arch = "wasm32")]
        Duration::ZERO
    }

    /// Asks `rule` whether to stop after `done` samples, which have run: with a tolerance,
    /// the deviation comes from the accumulators' M2 plane, read back.
    async fn stops_after(
        &self,
        rule: &mut StopRule,
        done: u32,
        opts: RunOptions,
        blocking: bool,
    ) -> Result<bool> {
        let deviation = if rule.needs_deviation() {
            let n = self.ws.acc.len as u64 / 3;
            let wait = Wait {
                index: None,
                timeout: opts.timeout,
                blocking,
            };
            let bytes = self
                .ctx
                .read_bytes_async(&self.ws.acc.buffer, n * 4, n * 4, wait)
                .await?;
            let m2: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
            Some(crate::bayes::anytime::deviation(&m2, done))
        } else {
            None
        };
        Ok(rule.after_batch(self.now(), deviation))
    }

    /// Writes the pass table of samples `q..chunk_end` and records them into `enc`: the
    /// prefix and the preprocessing with the first sample, and with `finish` (the last
    /// samples) the finalize step and the readback copy.
    #[allow(clippy::too_many_arguments)]
    fn record_chunk(
        &self,
        enc: &mut wgpu::CommandEncoder,
        opts: RunOptions,
        q: u32,
        chunk_end: u32,
        finish: bool,
        gpu_io: Option<(&Preprocess, &ImageIo)>,
        readback: bool,
    ) {
        let n_ops = self.ws.plan.ops.len();
        let repeat_from = self.ws.plan.repeat_from;
        // MC samples per dispatch (an ensemble's plan has 1: one member per dispatch).
        let batch = self.ws.plan.batch;
        let starts = (q..chunk_end).step_by(batch as usize);
        let table: Vec<PassInfo> = starts
            .clone()
            .map(|s| PassInfo {
                index: opts.first_pass + s % opts.passes,
                count: s + 1,
                samples: batch.min(chunk_end - s),
                ..PassInfo::new(0, opts.seed)
            })
            .collect();
        if !table.is_empty() {
            self.ctx
                .queue
                .write_buffer(&self.table, 0, bytemuck::cast_slice(&table));
        }
        // A streamed ensemble's member runs on the net of its slot.
        let nets = self.members.len() as u32;
        for (i, (s, info)) in starts.zip(&table).enumerate() {
            let member = ((s / opts.passes) % nets) as usize;
            let entry = i as u64 * PASS_INFO_BYTES;
            enc.copy_buffer_to_buffer(&self.table, entry, &self.ws.pass_info, 0, PASS_INFO_BYTES);
            if s == 0 {
                if let Some((preprocess, _)) = gpu_io {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("preprocess"),
                        timestamp_writes: None,
                    });
                    preprocess.encode(&mut pass);
                }
                self.members[0].record(enc, 0..repeat_from, 1);
            }
            self.members[member].record(enc, repeat_from..n_ops, info.samples);
        }
        if let (true, Some((_, io))) = (finish, gpu_io) {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("finalize"),
                timestamp_writes: None,
            });
            io.finalize.encode(&mut pass);
            drop(pass);
            if readback {
                enc.copy_buffer_to_buffer(&io.out.buffer, 0, &io.readback, 0, io.out.len as u64 * 4);
            }
        }
    }
}

impl ImageIo {
    /// The preprocessing step [`Session::prepare`] bound for `input`.
    fn preprocess(&self, input: &Input<'_>) -> Result<&Preprocess> {
        let step = match input {
            Input::Host(_) => self.host.as_ref().map(|h| &h.preprocess),
            _ => self.gpu.as_ref().map(|(_, p)| p),
        };
        step.ok_or_else(|| Error::internal("session", "no preprocessing step"))
    }
}

/// No progress callback (the calls without one).
const NO_PROGRESS: Option<fn(u32, u32) -> bool> = None;

/// The output of a future that finishes without waiting, polled once (None where it would
/// wait): the browser's [`Session::run`], which must not block.
#[cfg(target_arch = "wasm32")]
fn ready<F: std::future::Future>(future: F) -> Option<F::Output> {
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    match std::pin::pin!(future).poll(&mut cx) {
        std::task::Poll::Ready(out) => Some(out),
        std::task::Poll::Pending => None,
    }
}

/// Refuses an anytime prediction in `call`, which `why`.
fn refuse_anytime(opts: RunOptions, call: &str, why: &str) -> Result<()> {
    if opts.is_anytime() {
        return Err(Error::invalid(
            "anytime prediction",
            format!("{call} {why}, so it cannot stop on a budget or on convergence; use predict"),
        ));
    }
    Ok(())
}

/// Refills `dst` with `src`, keeping its allocation where it is large enough.
fn refill(dst: &mut Vec<f32>, src: &[f32]) {
    dst.clear();
    dst.extend_from_slice(src);
}
