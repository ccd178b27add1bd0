//! Binds a [`Plan`] to GPU buffers and records it. [`MemberWeights`] holds one member's weights
//! on the device (uploaded once per model, shared by every session); [`Workspace`] holds what
//! all members share within one session (activation slots, accumulators, the per-pass
//! uniform); [`MemberNet`] holds one member's kernels bound to both, every bind group created
//! once, when the session is made.

use std::collections::BTreeMap;
use std::ops::Range;

use crate::gpu::{GpuContext, StorageBuffer, WeightPrecision};
use crate::graph::plan::{OpKind, Plan, TensorId};
use crate::kernels::conv2d::{Conv2d, Conv2dIo, Conv2dWeights, ConvBatch, HostConv, InputTextures};
use crate::kernels::dropout::{self, DropoutOp};
use crate::kernels::head::{self, Head, HeadSpec, HeadWeights, HostHead};
use crate::kernels::maxpool::{self, MaxPool};
use crate::kernels::winograd::WinogradScratch;
use crate::kernels::PASS_INFO_BYTES;
use crate::model::NetWeights;
use crate::{Error, Result};

/// Buffers shared by every member: activation slots, accumulators, the per-pass uniform.
pub struct Workspace {
    pub plan: Plan,
    slots: Vec<StorageBuffer>,
    /// Accumulators: 3 planes (mean, m2, aleatoric mean) at the model's size.
    pub acc: StorageBuffer,
    /// The [`crate::kernels::PassInfo`] uniform every stochastic kernel binds.
    pub pass_info: wgpu::Buffer,
    /// The textures convs copy their inputs into where the device reads through textures
    /// (none where no conv does).
    inputs: Option<InputTextures>,
    /// The buffers between a Winograd conv's kernels, sized for the largest (none where no
    /// conv runs Winograd).
    winograd: Option<WinogradScratch>,
}

impl Workspace {
    pub fn new(ctx: &GpuContext, plan: Plan) -> Result<Self> {
        let slots = plan
            .slot_len
            .iter()
            .enumerate()
            .map(|(i, &len)| ctx.storage_zeroed(&format!("activation slot {i}"), len))
            .collect::<Result<Vec<_>>>()?;
        let acc = ctx.storage_zeroed("accumulators", 3 * (plan.height * plan.width) as usize)?;
        let pass_info = ctx.scoped("creating `pass info`", || {
            Ok(ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("pass info"),
                size: PASS_INFO_BYTES,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }))
        })?;
        // Sized for the largest input of each kind that a conv, the head, the maxpool or the
        // dropout reads through a texture (a Winograd conv's input transform reads them there
        // too), and the Winograd scratch
        // for the largest Winograd conv of a batch (the prefix's run one sample).
        let geometry = ctx.conv_geometry();
        let (mut a_floats, mut b_floats) = (0, 0);
        let (mut v_floats, mut sum_floats) = (0, 0);
        let mut texture = crate::kernels::winograd::ScratchTextures::default();
        for (i, op) in plan.ops.iter().enumerate() {
            match &op.kind {
                OpKind::Conv { spec, a, b, residual, .. } => {
                    let samples = plan.samples_of(i);
                    let (v, sums, tex) = match spec.winograd_on(ctx, samples) {
                        crate::Winograd::Off => (0, 0, Default::default()),
                        _ => spec.winograd_scratch(geometry, samples),
                    };
                    v_floats = v_floats.max(v);
                    sum_floats = sum_floats.max(sums);
                    texture = texture.or(tex);
                    if spec.input_textures(geometry) || tex.sums {
                        a_floats = a_floats.max(plan.tensors[*a].len);
                        b_floats = b_floats.max(b.map_or(0, |b| plan.tensors[b].len));
                    }
                    // A Winograd output transform's residual, copied into texture b.
                    if let Some(r) = residual.filter(|_| spec.residual_texture(tex)) {
                        b_floats = b_floats.max(plan.tensors[r].len);
                    }
                }
                OpKind::Head { src, .. } if head::reads_textures(ctx, plan.width) => {
                    a_floats = a_floats.max(plan.tensors[*src].len);
                }
                OpKind::MaxPool { src, w, .. } if maxpool::reads_textures(ctx, *w) => {
                    a_floats = a_floats.max(plan.tensors[*src].len);
                }
                OpKind::Dropout { src, plane, .. } if dropout::reads_textures(ctx, *plane) => {
                    a_floats = a_floats.max(plan.tensors[*src].len);
                }
                _ => {}
            }
        }
        let inputs = (a_floats > 0)
            .then(|| InputTextures::new(ctx, a_floats, b_floats))
            .transpose()?;
        let winograd = (v_floats > 0)
            .then(|| WinogradScratch::new(ctx, v_floats, sum_floats, texture))
            .transpose()?;
        Ok(Self {
            plan,
            slots,
            acc,
            pass_info,
            inputs,
            winograd,
        })
    }

    /// The buffer holding tensor `t`, with the tensor's own length.
    pub fn tensor(&self, t: TensorId) -> StorageBuffer {
        StorageBuffer {
            buffer: self.slots[self.plan.slot_of[t]].buffer.clone(),
            len: self.plan.tensors[t].len,
        }
    }

    /// The network input tensor (written by preprocess).
    pub fn input(&self) -> StorageBuffer {
        self.tensor(0)
    }

    /// Bytes of the activation slots.
    pub fn activation_bytes(&self) -> u64 {
        self.slots.iter().map(|s| s.len.max(1) as u64 * 4).sum()
    }

    /// Bytes of the textures convs copy their inputs into.
    pub fn input_texture_bytes(&self) -> u64 {
        self.inputs.as_ref().map_or(0, InputTextures::len_bytes)
    }

    /// Bytes of the Winograd convs' scratch.
    pub fn winograd_bytes(&self) -> u64 {
        self.winograd.as_ref().map_or(0, WinogradScratch::len_bytes)
    }

    /// Bytes of the accumulators.
    pub fn accumulator_bytes(&self) -> u64 {
        self.acc.len as u64 * 4
    }
}

enum Step {
    Conv(Conv2d),
    Pool(MaxPool),
    Dropout(DropoutOp),
    // One a member, and the largest by far.
    Head(Box<Head>),
}

/// One member's weights packed on the host for the context's conv geometry, as they are
/// uploaded: every conv of a plan by name, and the head's. A streamed ensemble keeps its
/// members this way and writes one at a time into a [`MemberWeights`] slot.
pub struct HostMember {
    convs: BTreeMap<String, HostConv>,
    head: Option<(HostHead, [f32; 2])>,
}

impl HostMember {
    /// Packs the weights of every conv (and the head) that `plan` runs, rounded as
    /// `precision` says.
    pub fn new(
        ctx: &GpuContext,
        plan: &Plan,
        weights: &NetWeights,
        precision: WeightPrecision,
    ) -> Result<Self> {
        let missing = |name: &str| Error::internal("network", format!("no weights for `{name}`"));
        let mut convs = BTreeMap::new();
        let mut head = None;
        for (i, op) in plan.ops.iter().enumerate() {
            match &op.kind {
                OpKind::Conv {
                    weights: name,
                    spec,
                    ..
                } if !convs.contains_key(name) => {
                    let t = weights.conv(name).ok_or_else(|| missing(name))?;
                    let winograd = spec.winograd_on(ctx, plan.samples_of(i));
                    let w = HostConv::new(
                        ctx, name, &t.weight, &t.bias, t.c_out, t.c_in, t.k, precision, winograd,
                    )?;
                    convs.insert(name.clone(), w);
                }
                OpKind::Head { c_in, .. } if head.is_none() => {
                    let t = weights
                        .conv("dec.head0")
                        .ok_or_else(|| missing("dec.head0"))?;
                    let w = HostHead::new(ctx, "dec.head0.weight", &t.weight, *c_in, plan.width, precision)?;
                    head = Some((w, [t.bias[0], t.bias[1]]));
                }
                _ => {}
            }
        }
        Ok(Self { convs, head })
    }

    /// `members` as a streamed ensemble keeps them: each weight texture as the bytes of the
    /// format all of them share, `rgba16float` where `precision` allows it and every
    /// member's values there are f16, else `rgba32float` (written into a slot as they are).
    pub fn for_slots(members: Vec<HostMember>, precision: WeightPrecision) -> Vec<HostMember> {
        let narrow = precision != WeightPrecision::F32;
        let half: BTreeMap<String, bool> = members
            .first()
            .map(|first| {
                first
                    .convs
                    .keys()
                    .map(|name| {
                        let all = members
                            .iter()
                            .all(|m| m.convs.get(name).is_some_and(HostConv::all_f16));
                        (name.clone(), narrow && all)
                    })
                    .collect()
            })
            .unwrap_or_default();
        let head_half = narrow
            && members
                .iter()
                .all(|m| m.head.as_ref().is_some_and(|(h, _)| h.all_f16()));
        members
            .into_iter()
            .map(|m| HostMember {
                convs: m
                    .convs
                    .into_iter()
                    .map(|(name, c)| {
                        let h = half.get(&name).copied().unwrap_or(false);
                        (name, c.into_bytes(h))
                    })
                    .collect(),
                head: m.head.map(|(h, bias)| (h.into_bytes(head_half), bias)),
            })
            .collect()
    }

    /// The head's bias (None: the plan has no head).
    pub fn head_bias(&self) -> Option<[f32; 2]> {
        self.head.as_ref().map(|(_, b)| *b)
    }
}

/// One member's weights on the device, packed for the context's conv geometry: every conv
/// of `plan` by name, and the head's. Resident (one per member, uploaded once), or a slot that
/// the members of a streamed ensemble are written into in turn.
pub struct MemberWeights {
    convs: BTreeMap<String, Conv2dWeights>,
    head: Option<(HeadWeights, [f32; 2])>,
    /// Bytes of the weight buffers and textures.
    pub bytes: u64,
}

impl MemberWeights {
    /// Uploads the weights of every conv (and the head) that `plan` runs, and creates every
    /// distinct conv pipeline the plan needs (on [`crate::ContextOptions::compile_threads`]
    /// threads), so that the sessions made later find them in the context's cache.
    pub fn new(
        ctx: &GpuContext,
        plan: &Plan,
        weights: &NetWeights,
        precision: WeightPrecision,
    ) -> Result<Self> {
        let host = HostMember::new(ctx, plan, weights, precision)?;
        prepare_pipelines(ctx, plan, &host)?;
        Self::upload(ctx, &host, precision)
    }

    /// Uploads `member`'s packed weights (textures as `precision` says, or in the format
    /// [`HostMember::for_slots`] gave them: then any member of its set can be written in).
    pub fn upload(ctx: &GpuContext, member: &HostMember, precision: WeightPrecision) -> Result<Self> {
        let mut convs = BTreeMap::new();
        let mut bytes = 0;
        for (name, host) in &member.convs {
            let w = Conv2dWeights::upload(ctx, host, precision)?;
            bytes += w.len_bytes();
            convs.insert(name.clone(), w);
        }
        let head = match &member.head {
            Some((host, bias)) => {
                let w = HeadWeights::upload(ctx, host, precision)?;
                bytes += w.len_bytes();
                Some((w, *bias))
            }
            None => None,
        };
        Ok(Self { convs, head, bytes })
    }

    /// Writes `member`'s weights into this slot (its layout; the head's bias goes to the
    /// [`MemberNet`] bound to it, [`MemberNet::set_head_bias`]). Lands before the next
    /// submission's work and after all submitted before.
    pub fn write(&self, ctx: &GpuContext, member: &HostMember) -> Result<()> {
        for (name, w) in &self.convs {
            let host = member.convs.get(name).ok_or_else(|| {
                Error::internal("weight slot", format!("the member has no `{name}`"))
            })?;
            w.write(ctx, host)?;
        }
        if let (Some((w, _)), Some((host, _))) = (&self.head, &member.head) {
            w.write(ctx, host)?;
        }
        Ok(())
    }
}

/// Creates every distinct conv pipeline `plan` needs for weights packed as `member`'s (on
/// [`crate::ContextOptions::compile_threads`] threads), so that the sessions made later find
/// them in the context's cache.
pub fn prepare_pipelines(ctx: &GpuContext, plan: &Plan, member: &HostMember) -> Result<()> {
    let mut sources = Vec::new();
    for (i, op) in plan.ops.iter().enumerate() {
        if let OpKind::Conv { spec, weights, .. } = &op.kind {
            let conv = member.convs.get(weights);
            let half = conv.is_some_and(HostConv::half_storage);
            let winograd = conv.map_or(crate::Winograd::Off, HostConv::winograd);
            sources.extend(spec.sources(ctx.conv_geometry(), half, winograd, plan.samples_of(i))?);
        }
    }
    ctx.prepare_pipelines(&sources)
}

/// One member's kernels, bound to its [`MemberWeights`] and a session's [`Workspace`].
pub struct MemberNet {
    steps: Vec<Step>,
    /// Bytes of its kernels' parameter uniforms.
    pub uniform_bytes: u64,
}

impl MemberNet {
    pub fn new(
        ctx: &GpuContext,
        ws: &Workspace,
        weights: &MemberWeights,
        head_spec: HeadSpec,
    ) -> Result<Self> {
        let mut steps = Vec::with_capacity(ws.plan.ops.len());
        let missing = |name: &str| Error::internal("network", format!("no weights for `{name}`"));
        let plan = &ws.plan;
        for (i, op) in plan.ops.iter().enumerate() {
            // The repeated ops compute a batch of samples per dispatch, the prefix one.
            let samples = if i >= plan.repeat_from { plan.batch } else { 1 };
            let per_sample = |t: TensorId| plan.tensors[t].per_sample;
            let step = match &op.kind {
                OpKind::Conv {
                    weights: name,
                    spec,
                    a: a_id,
                    b: b_id,
                    residual: residual_id,
                } => {
                    let (a, b, residual) = (a_id, b_id, residual_id);
                    let w = weights.convs.get(name).ok_or_else(|| missing(name))?;
                    let (a, b, residual) = (
                        ws.tensor(*a),
                        b.map(|b| ws.tensor(b)),
                        residual.map(|r| ws.tensor(r)),
                    );
                    let dst = ws.tensor(op.out.ok_or_else(|| missing("conv output"))?);
                    let io = Conv2dIo {
                        a: &a,
                        b: b.as_ref(),
                        residual: residual.as_ref(),
                        dst: &dst,
                        pass_info: &ws.pass_info,
                        batch: ConvBatch {
                            samples,
                            a: per_sample(*a_id),
                            b: b_id.is_some_and(per_sample),
                            residual: residual_id.is_some_and(per_sample),
                        },
                        textures: ws.inputs.as_ref(),
                        scratch: ws.winograd.as_ref(),
                    };
                    Step::Conv(Conv2d::new(ctx, name, *spec, w, io)?)
                }
                OpKind::MaxPool { src, c, h, w } => {
                    let dst = ws.tensor(op.out.ok_or_else(|| missing("maxpool output"))?);
                    if samples > 1 && !per_sample(*src) {
                        return Err(Error::internal(
                            "network",
                            "a batched maxpool reads a tensor of the prefix",
                        ));
                    }
                    Step::Pool(MaxPool::batched(
                        ctx,
                        &ws.tensor(*src),
                        &dst,
                        samples,
                        (*c, *h, *w),
                        ws.inputs.as_ref(),
                    )?)
                }
                OpKind::Dropout {
                    src,
                    dropout,
                    c,
                    plane,
                } => {
                    let dst = ws.tensor(op.out.ok_or_else(|| missing("dropout output"))?);
                    Step::Dropout(DropoutOp::new(
                        ctx,
                        *dropout,
                        &ws.tensor(*src),
                        &dst,
                        &ws.pass_info,
                        samples,
                        (*c, *plane),
                        ws.inputs.as_ref(),
                    )?)
                }
                OpKind::Head { src, c_in } => {
                    let (w, bias) = weights.head.as_ref().ok_or_else(|| missing("dec.head0"))?;
                    let spec = HeadSpec {
                        c_in: *c_in,
                        ..head_spec
                    };
                    Step::Head(Box::new(Head::new(
                        ctx,
                        spec,
                        &ws.tensor(*src),
                        if per_sample(*src) { samples } else { 1 },
                        w,
                        *bias,
                        &ws.acc,
                        &ws.pass_info,
                        ws.inputs.as_ref(),
                    )?))
                }
            };
            steps.push(step);
        }
        let uniform_bytes = steps
            .iter()
            .map(|step| match step {
                Step::Conv(c) => c.uniform_bytes(),
                Step::Pool(p) => p.uniform_bytes(),
                Step::Dropout(d) => d.uniform_bytes(),
                Step::Head(h) => h.uniform_bytes(),
            })
            .sum();
        Ok(Self {
            steps,
            uniform_bytes,
        })
    }

    /// Rewrites its head's bias: the member streamed into the weights it is bound to.
    pub fn set_head_bias(&self, ctx: &GpuContext, bias: [f32; 2]) {
        for step in &self.steps {
            if let Step::Head(h) = step {
                h.set_bias(ctx, bias);
            }
        }
    }

    /// Records ops `range` of the plan into `enc`, the repeated ones for the first `samples`
    /// samples of their batch (the head folds as many as the pass info says): consecutive
    /// kernels in one compute pass, a new one after each conv's input copies.
    pub fn record(&self, enc: &mut wgpu::CommandEncoder, range: Range<usize>, samples: u32) {
        let mut pass: Option<wgpu::ComputePass<'static>> = None;
        for k in range {
            if self.copies_inputs(k) {
                drop(pass.take());
                self.encode_inputs(enc, k, samples);
            }
            let pass = pass.get_or_insert_with(|| {
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("ops"),
                    timestamp_writes: None,
                })
                .forget_lifetime()
            });
            self.encode(pass, k..k + 1, samples);
        }
    }

    /// Whether op `k` copies its inputs into textures before it runs.
    pub fn copies_inputs(&self, k: usize) -> bool {
        match &self.steps[k] {
            Step::Conv(c) => c.copies_inputs(),
            Step::Head(h) => h.copies_input(),
            Step::Pool(p) => p.copies_input(),
            Step::Dropout(d) => d.copies_input(),
        }
    }

    /// Records the input copies of op `k` for `samples` samples (outside a compute pass).
    pub fn encode_inputs(&self, enc: &mut wgpu::CommandEncoder, k: usize, samples: u32) {
        match &self.steps[k] {
            Step::Conv(c) => c.encode_inputs(enc, samples),
            Step::Head(h) => h.encode_input(enc),
            Step::Pool(p) => p.encode_input(enc, samples),
            Step::Dropout(d) => d.encode_input(enc),
        }
    }

    /// The dispatches op `k` records, by name, where it records more than one (a Winograd
    /// conv's three stages); else empty.
    #[cfg_attr(any(target_arch = "wasm32", not(feature = "diagnostics")), allow(dead_code))]
    pub fn stages(&self, k: usize) -> &'static [&'static str] {
        match &self.steps[k] {
            Step::Conv(c) if c.stages().len() > 1 => c.stages(),
            _ => &[],
        }
    }

    /// The GEMM FLOPs per sample of stage `stage` of op `k` (see [`Conv2d::stage_flops`]).
    #[cfg_attr(any(target_arch = "wasm32", not(feature = "diagnostics")), allow(dead_code))]
    pub fn stage_flops(&self, k: usize, stage: usize) -> Option<u64> {
        match &self.steps[k] {
            Step::Conv(c) => c.stage_flops(stage),
            _ => None,
        }
    }

    /// Records stage `stage` of op `k` ([`MemberNet::stages`]) for `samples` samples.
    #[cfg_attr(any(target_arch = "wasm32", not(feature = "diagnostics")), allow(dead_code))]
    pub fn encode_stage(&self, pass: &mut wgpu::ComputePass<'_>, k: usize, stage: usize, samples: u32) {
        if let Step::Conv(c) = &self.steps[k] {
            c.encode_stage(pass, stage, samples);
        }
    }

    /// Records ops `range` of the plan into `pass` (see [`MemberNet::record`]; the input
    /// copies of its convs must be recorded before the pass).
    pub fn encode(&self, pass: &mut wgpu::ComputePass<'_>, range: Range<usize>, samples: u32) {
        for step in &self.steps[range] {
            match step {
                Step::Conv(c) => c.encode_samples(pass, samples),
                Step::Pool(p) => p.encode_samples(pass, samples),
                Step::Dropout(d) => d.encode_samples(pass, samples),
                Step::Head(h) => h.encode(pass),
            }
        }
    }
}
