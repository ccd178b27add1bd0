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
        let mut labels: Vec<(String, u64)> = vec![("preprocess".into(), 0)];
        labels.extend(ops.iter().enumerate().map(|(i, op)| {
            let label = match &op.kind {
                OpKind::Conv { weights, .. } => weights.clone(),
                OpKind::MaxPool { .. } => "enc.maxpool".into(),
                OpKind::Dropout { dropout, .. } => format!("dropout (site {})", dropout.site),
                OpKind::Head { .. } => "dec.head0 + welford".into(),
            };
            let samples = if i >= repeat_from { batch } else { 1 };
            (label, op.flops() * u64::from(samples))
        }));
        labels.push(("finalize".into(), 0));
        let count = 2 * labels.len() as u32;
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
                for k in 0..labels.len() as u32 {
                    // A conv's input copies go before its timed pass (they are not timed).
                    if (1..labels.len() - 1).contains(&(k as usize)) {
                        self.members[0].encode_inputs(enc, k as usize - 1, batch);
                    }
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("profiled kernel"),
                        timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                            query_set: &set,
                            beginning_of_pass_write_index: Some(2 * k),
                            end_of_pass_write_index: Some(2 * k + 1),
                        }),
                    });
                    let k = k as usize;
                    if k == 0 {
                        preprocess.encode(&mut pass);
                    } else if k == labels.len() - 1 {
                        io.finalize.encode(&mut pass);
                    } else {
                        self.members[0].encode(&mut pass, k - 1..k, batch);
                    }
                }
                enc.resolve_query_set(&set, 0..count, &resolve, 0);
            })?;
        }
        let bytes = ctx.read_bytes(&resolve, 0, u64::from(count) * 8)?;
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes);
        let period_ns = f64::from(ctx.queue.get_timestamp_period());
        Ok(labels
            .into_iter()
            .enumerate()
            .map(|(k, (label, flops))| KernelTime {
                label,
                flops,
                seconds: ticks[2 * k + 1].saturating_sub(ticks[2 * k]) as f64 * period_ns * 1e-9,
            })
            .collect())
    }
}
