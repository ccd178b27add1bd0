//! [`GpuModel`]: one model (MC dropout) or several (a deep ensemble) on a device, its weights
//! uploaded and its pipelines created once; [`Session`]s made from it predict.

use std::sync::Arc;

use crate::bayes::session::Session;
use crate::gpu::{DeviceProfile, GpuContext, WeightPrecision};
use crate::graph::{prepare_pipelines, HostMember, MemberWeights, Plan};
use crate::kernels::head::HeadSpec;
use crate::model::{DropoutSettings, Model, ModelMeta, Widths, SITE_COUNT};
use crate::{Error, Result};

/// Settings fixed when a model is put on the device (they decide which kernels exist). Start from
/// [`ModelConfig::default`] and change what differs with the `with_` methods.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub struct ModelConfig {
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
    /// How the conv and head weights are stored on the device ([`WeightPrecision`]): by
    /// default f16 where the kernels read textures and the values are f16 (half the weight
    /// memory, the same bits).
    pub weights: WeightPrecision,
    /// Members of an ensemble whose weights stay on the device (None: all, the default).
    /// With Some(k) for fewer than the members, each session holds k weight slots and writes
    /// every member into one in turn for each image, from packed copies in host memory: GPU
    /// memory does not grow with the members, at the time of the uploads, and the results
    /// are the resident ensemble's bit for bit. MC dropout has one member: no effect.
    pub resident: Option<u32>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            aleatoric_c: 2.0,
            dropout_p: None,
            dropout_sites: None,
            reuse_prefix: true,
            batch: None,
            weights: WeightPrecision::AsStored,
            resident: None,
        }
    }
}

/// Activation memory the automatic batch may take, in bytes.
pub const AUTO_BATCH_BUDGET_BYTES: u64 = 256 << 20;

/// The batch [`ModelConfig::batch`] = None picks on a device of `profile`: 8 samples per
/// dispatch on GPUs, where one sample of the deep layers cannot fill the device; 4 on CPU
/// adapters (on lavapipe as fast as 8, with half the activations); then halved
/// until the activations of a plan of that batch
/// (`activation_bytes(b)` gives their total, input textures included, and largest slot in
/// bytes) fit
/// [`AUTO_BATCH_BUDGET_BYTES`] and the binding limit.
pub fn auto_batch(
    profile: &DeviceProfile,
    activation_bytes: impl Fn(u32) -> Result<(u64, u64)>,
) -> Result<u32> {
    let mut batch: u32 = if profile.is_cpu() { 4 } else { 8 };
    while batch > 1 {
        let (total, largest) = activation_bytes(batch)?;
        if total <= AUTO_BATCH_BUDGET_BYTES && largest <= profile.max_storage_binding_bytes {
            break;
        }
        batch /= 2;
    }
    Ok(batch)
}

impl ModelConfig {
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

    /// Stores the weights on the device as `precision` says.
    pub fn with_weights(mut self, precision: WeightPrecision) -> Self {
        self.weights = precision;
        self
    }

    /// Keeps at most `members` ensemble members' weights on the device per session,
    /// streaming the others in per image (None: all resident; Some(0) is refused); see
    /// [`ModelConfig::resident`].
    pub fn with_resident(mut self, members: Option<u32>) -> Self {
        self.resident = members;
        self
    }
}

/// An ensemble whose members are written into a few weight slots per image
/// ([`ModelConfig::resident`]).
pub(crate) struct Streamed {
    pub(crate) members: Vec<HostMember>,
    /// Weight slots of each session (fewer than the members).
    pub(crate) slots: u32,
    pub(crate) precision: WeightPrecision,
}

/// A model on the device: every member's weights, packed for the context's conv path, and
/// the plan of one pass. `Send + Sync`: share it through an `Arc` and make one [`Session`] per
/// stream (camera, thread) with [`GpuModel::session`]; the weights are on the device once
/// however many sessions there are.
pub struct GpuModel {
    pub(crate) ctx: Arc<GpuContext>,
    /// Every member's weights on the device; empty when they are streamed.
    pub(crate) members: Vec<MemberWeights>,
    /// A streamed ensemble's members, packed in host memory, and the slots per session.
    pub(crate) streamed: Option<Streamed>,
    meta: ModelMeta,
    widths: Widths,
    dropout: DropoutSettings,
    pub(crate) head: HeadSpec,
    pub(crate) plan: Plan,
}

impl GpuModel {
    /// [`GpuModel::new`], then awaits the device's verdict on everything it created. On the
    /// web, where error scopes answer later, the way to build one.
    pub async fn new_async(
        ctx: Arc<GpuContext>,
        models: &[Model],
        config: ModelConfig,
    ) -> Result<Self> {
        let model = Self::new(ctx, models, config)?;
        model.ctx.settle().await?;
        Ok(model)
    }

    /// Puts a model on the device: one model is MC dropout (a file with several members, or
    /// several models, is a deep ensemble, whose members must agree on everything but
    /// dropout). Uploads the weights and creates the conv pipelines.
    pub fn new(ctx: Arc<GpuContext>, models: &[Model], config: ModelConfig) -> Result<Self> {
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
            let shared = |meta: &ModelMeta| {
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
        let head = HeadSpec {
            c_in: first.widths.dec[0],
            h: meta.height,
            w: meta.width,
            depth: meta.depth,
            scale: meta.scale,
            aleatoric_c: config.aleatoric_c,
        };
        let (members, streamed) = match config.resident {
            Some(0) => {
                return Err(Error::invalid(
                    "resident members",
                    "expected at least 1 member's weights on the device, got 0",
                ))
            }
            Some(k) if (k as usize) < weights.len() => {
                let hosts = weights
                    .iter()
                    .map(|w| HostMember::new(&ctx, &plan, w, config.weights))
                    .collect::<Result<Vec<_>>>()?;
                let hosts = HostMember::for_slots(hosts, config.weights);
                prepare_pipelines(&ctx, &plan, &hosts[0])?;
                let streamed = Streamed {
                    members: hosts,
                    slots: k,
                    precision: config.weights,
                };
                (Vec::new(), Some(streamed))
            }
            _ => (
                weights
                    .iter()
                    .map(|w| MemberWeights::new(&ctx, &plan, w, config.weights))
                    .collect::<Result<Vec<_>>>()?,
                None,
            ),
        };
        Ok(Self {
            ctx,
            members,
            streamed,
            meta,
            widths: first.widths,
            dropout,
            head,
            plan,
        })
    }

    /// A session on this model: its own activations, accumulators and image buffers, bound
    /// to the model's weights. Sessions on one model run at once from different threads.
    pub fn session(self: &Arc<Self>) -> Result<Session> {
        Session::new(self.clone())
    }

    /// [`GpuModel::session`], awaiting the device's verdict (the web's way).
    pub async fn session_async(self: &Arc<Self>) -> Result<Session> {
        let session = Session::new(self.clone())?;
        self.ctx.settle().await?;
        Ok(session)
    }

    /// The device this model is on.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// MC samples per dispatch of the repeated ops ([`ModelConfig::batch`], or the device's
    /// choice).
    pub fn batch(&self) -> u32 {
        self.plan.batch
    }

    /// The metadata of the (first) model.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The channel widths of the network.
    pub fn widths(&self) -> Widths {
        self.widths
    }

    /// The dropout in effect (the file's, with the config's overrides).
    pub fn dropout(&self) -> &DropoutSettings {
        &self.dropout
    }

    /// Number of ensemble members (1 for MC dropout).
    pub fn member_count(&self) -> usize {
        match &self.streamed {
            Some(s) => s.members.len(),
            None => self.members.len(),
        }
    }

    /// Members whose weights each session has on the device at once: all of them, or the
    /// slots of a streamed ensemble ([`ModelConfig::resident`]).
    pub fn resident_members(&self) -> usize {
        match &self.streamed {
            Some(s) => s.slots as usize,
            None => self.members.len(),
        }
    }

    /// Bytes of the weights the model holds on the device (counted once, however many
    /// sessions); a streamed ensemble's are in its sessions' slots instead
    /// ([`crate::MemoryReport::weights`] counts them).
    pub fn weight_bytes(&self) -> u64 {
        self.members.iter().map(|m| m.bytes).sum()
    }

    /// The plan of one pass (ops, tensors, buffer reuse).
    #[cfg(feature = "internals")]
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// Every conv of the network with its geometry on this model's device.
    #[cfg(feature = "diagnostics")]
    pub fn conv_layouts(&self) -> Vec<(String, crate::kernels::conv2d::ConvLayout)> {
        let geometry = self.ctx.conv_geometry();
        self.plan
            .ops
            .iter()
            .enumerate()
            .filter_map(|(i, op)| match &op.kind {
                crate::graph::OpKind::Conv { weights, spec, .. } => {
                    let tile = spec.winograd_on(&self.ctx, self.plan.samples_of(i));
                    Some((weights.clone(), spec.running_layout(geometry, tile, self.plan.samples_of(i))))
                }
                _ => None,
            })
            .collect()
    }

    /// FLOPs of one pass, and of its deterministic prefix (computed once per image).
    #[cfg(feature = "diagnostics")]
    pub fn flops_per_pass(&self) -> (u64, u64) {
        self.plan.flops()
    }
}
