//! Timing for `bayesdepth bench` and the benchmarks: wall-clock latency of whole
//! predictions, and per-kernel GPU times of one pass (`--profile`) from timestamp queries, each
//! kernel in its own compute pass with begin and end timestamps.

#[cfg(all(not(target_arch = "wasm32"), feature = "diagnostics"))]
use {
    crate::bayes::{Input, RunOptions, Session},
    crate::graph::OpKind,
    crate::kernels::PassInfo,
    crate::RgbImage,
    crate::{Error, Result},
    std::time::Instant,
};

/// Wall-clock latency of `predict` with a given number of passes, over several runs.
#[derive(Clone, Debug, serde::Serialize)]
#[non_exhaustive]
#[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
pub struct Timing {
    pub passes: u32,
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
}

/// The GPU time of one kernel launch.
#[derive(Clone, Debug, serde::Serialize)]
#[non_exhaustive]
#[cfg_attr(not(feature = "diagnostics"), allow(dead_code))]
pub struct KernelTime {
    pub label: String,
    pub flops: u64,
    pub seconds: f64,
    /// The GPU time from the end of the timed kernel before it (0 for the first) to its start:
    /// its input copies into textures and the driver's work between two compute passes,
    /// which `seconds` leaves out. A Winograd conv's line sums its stages'.
    pub before_s: f64,
    /// A stage of the kernel before it (a Winograd conv's input transform, GEMM or output
    /// transform, whose times the conv's line sums), or None for a kernel of its own.
    pub stage: Option<&'static str>,
}

// Timing waits on the device between runs: native only.
#[cfg(all(not(target_arch = "wasm32"), feature = "diagnostics"))]
impl Session {
    /// Times `runs` predictions of `passes` passes (seeds 1..=runs) after one warm-up
    /// prediction (seed 0), including upload, finalize and readback.
    pub fn time_predictions(
        &mut self,
        image: &RgbImage,
        passes: u32,
        runs: usize,
    ) -> Result<Timing> {
        if runs == 0 {
            return Err(Error::invalid("timing runs", "must be at least 1"));
        }
        let options = |seed| RunOptions::new(passes).with_seed(seed);
        self.predict(image, options(0))?;
        let mut t = Vec::with_capacity(runs);
        for r in 1..=runs as u64 {
            let start = Instant::now();
            self.predict(image, options(r))?;
            t.push(start.elapsed().as_secs_f64());
        }
        t.sort_by(f64::total_cmp);
        Ok(Timing {
            passes,
            median_s: t[t.len() / 2],
            min_s: t[0],
            max_s: t[t.len() - 1],
        })
    }

    /// Times every kernel of one full pass of member 0 (preprocess, every op, finalize); with
    /// a batch of B samples per dispatch, of one batch (the repeated ops compute B samples,
    /// their FLOPs counted B times).
    pub fn profile(&mut self, image: &RgbImage, seed: u64) -> Result<Vec<KernelTime>> {
        // The pass runs twice and the second is timed: lavapipe compiles a pipeline at its
        // first dispatch, so a kernel that the timed predictions before never dispatched
        // would otherwise be timed with its compile.
        self.profile_runs(image, seed, 2)
    }

    /// [`Session::profile`] of the session's very first pass, where a driver that compiles a
    /// pipeline at its first dispatch (lavapipe) adds that compile to the kernel that first
    /// dispatches it: where a cold start's time goes, shader by shader. Call it before any
    /// prediction.
    pub fn profile_first_pass(&mut self, image: &RgbImage, seed: u64) -> Result<Vec<KernelTime>> {
        self.profile_runs(image, seed, 1)
    }

    fn profile_runs(&mut self, image: &RgbImage, seed: u64, runs: u32) -> Result<Vec<KernelTime>> {
        if !self.ctx.has_timestamps() {
            return Err(Error::invalid(
                "profile",
                "the device has no TIMESTAMP_QUERY feature",
            ));
        }
        self.prepare(Input::from(image), 1)?;
        let ctx = self.ctx.clone();
        let io = self.current_io()?;
        let preprocess = io
            .host
            .as_ref()
            .map(|host| &host.preprocess)
            .ok_or_else(|| Error::internal("session", "no upload buffer"))?;
        let batch = self.ws.plan.batch;
        let repeat_from = self.ws.plan.repeat_from;
        ctx.queue.write_buffer(
            &self.ws.pass_info,
            0,
            bytemuck::bytes_of(&PassInfo {
                samples: batch,
                ..PassInfo::new(0, seed)
            }),
        );
        let ops = &self.ws.plan.ops;
        let net = &self.members[0];
        // What is timed, in order: a pass of its own for each kernel, and for each stage of a
        // kernel that has several (whose line then sums them).
        let mut timed: Vec<Timed> = vec![Timed::new("preprocess", 0, Record::Preprocess)];
        for (i, op) in ops.iter().enumerate() {
            let label = match &op.kind {
                OpKind::Conv { weights, .. } => weights.clone(),
                OpKind::MaxPool { .. } => "enc.maxpool".into(),
                OpKind::Dropout { dropout, .. } => format!("dropout (site {})", dropout.site),
                OpKind::Head { .. } => "dec.head0 + welford".into(),
            };
            let samples = u64::from(if i >= repeat_from { batch } else { 1 });
            let stages = net.stages(i);
            if stages.is_empty() {
                timed.push(Timed::new(label, op.flops() * samples, Record::Op(i)));
                continue;
            }
            timed.push(Timed::new(label.clone(), op.flops() * samples, Record::Sum(stages.len())));
            for (s, &stage) in stages.iter().enumerate() {
                let flops = net.stage_flops(i, s).unwrap_or(0) * samples;
                timed.push(Timed {
                    stage: Some(stage),
                    ..Timed::new(label.clone(), flops, Record::Stage(i, s))
                });
            }
        }
        timed.push(Timed::new("finalize", 0, Record::Finalize));
        let passes: Vec<usize> = (0..timed.len())
            .filter(|&t| !matches!(timed[t].record, Record::Sum(_)))
            .collect();
        let count = 2 * passes.len() as u32;
        let (set, resolve) = ctx.scoped("profiling", || {
            let set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("profile"),
                ty: wgpu::QueryType::Timestamp,
                count,
            });
            let size = u64::from(count) * 8;
            let resolve = ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("profile resolve"),
                size,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            Ok((set, resolve))
        })?;
        for _ in 0..runs {
            ctx.run("profiled pass", |enc| {
                for (q, &t) in passes.iter().enumerate() {
                    let q = q as u32;
                    // A conv's input copies go before its (first) timed pass, untimed.
                    match timed[t].record {
                        Record::Op(k) | Record::Stage(k, 0) => net.encode_inputs(enc, k, batch),
                        _ => {}
                    }
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("profiled kernel"),
                        timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                            query_set: &set,
                            beginning_of_pass_write_index: Some(2 * q),
                            end_of_pass_write_index: Some(2 * q + 1),
                        }),
                    });
                    match timed[t].record {
                        Record::Preprocess => preprocess.encode(&mut pass),
                        Record::Finalize => io.finalize.encode(&mut pass),
                        Record::Op(k) => net.encode(&mut pass, k..k + 1, batch),
                        Record::Stage(k, s) => net.encode_stage(&mut pass, k, s, batch),
                        Record::Sum(_) => {}
                    }
                }
                enc.resolve_query_set(&set, 0..count, &resolve, 0);
            })?;
        }
        let bytes = ctx.read_bytes(&resolve, 0, u64::from(count) * 8)?;
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes);
        let period_ns = f64::from(ctx.queue.get_timestamp_period());
        let span = |from: u64, to: u64| to.saturating_sub(from) as f64 * period_ns * 1e-9;
        let mut seconds = vec![0.0; timed.len()];
        let mut before = vec![0.0; timed.len()];
        for (q, &t) in passes.iter().enumerate() {
            seconds[t] = span(ticks[2 * q], ticks[2 * q + 1]);
            if q > 0 {
                before[t] = span(ticks[2 * q - 1], ticks[2 * q]);
            }
        }
        for t in 0..timed.len() {
            if let Record::Sum(n) = timed[t].record {
                seconds[t] = seconds[t + 1..=t + n].iter().sum();
                before[t] = before[t + 1..=t + n].iter().sum();
            }
        }
        Ok(timed
            .into_iter()
            .zip(seconds.into_iter().zip(before))
            .map(|(t, (seconds, before_s))| KernelTime {
                label: t.label,
                flops: t.flops,
                seconds,
                before_s,
                stage: t.stage,
            })
            .collect())
    }
}

/// One line of a profile: what it times and how it is recorded.
#[cfg(all(not(target_arch = "wasm32"), feature = "diagnostics"))]
struct Timed {
    label: String,
    flops: u64,
    stage: Option<&'static str>,
    record: Record,
}

#[cfg(all(not(target_arch = "wasm32"), feature = "diagnostics"))]
impl Timed {
    fn new(label: impl Into<String>, flops: u64, record: Record) -> Self {
        Self {
            label: label.into(),
            flops,
            stage: None,
            record,
        }
    }
}

/// How a profile line is recorded: a timed pass of its own, or (`Sum`) the sum of the `n`
/// stage lines after it.
#[cfg(all(not(target_arch = "wasm32"), feature = "diagnostics"))]
#[derive(Clone, Copy)]
enum Record {
    Preprocess,
    Finalize,
    Op(usize),
    Stage(usize, usize),
    Sum(usize),
}
