//! `bayesdepth bench`: latency, GFLOP/s and GPU memory (docs/specification.md section 11), optionally the
//! time of every kernel of one pass (`--profile`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use bayesdepth::meta::{DropoutMode, DropoutSettings, Widths};
use bayesdepth::{Model, RgbImage, RunOptions};

use super::common::{self, ModelArgs};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    model: ModelArgs,
    /// Instead of a file: synthetic weights at the paper's widths (`paper`: encoder 64-512,
    /// decoder 16-256) or the demo model's (`demo`: 16-96 / 8-96).
    #[arg(long)]
    synthetic: Option<String>,
    /// Dropout variant of a synthetic model (p = 0.3).
    #[arg(long, default_value = "CEnc")]
    variant: String,
    /// Passes M of the predictions to time (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "1,8")]
    passes: Vec<u32>,
    /// Network input size HxW (default: the model's).
    #[arg(long)]
    size: Option<String>,
    /// Timed runs per measurement, after one warm-up.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Print the GPU time of every kernel of one pass (timestamp queries).
    #[arg(long)]
    profile: bool,
    /// Profile the very first pass instead, before any warm-up: where the driver compiles a
    /// pipeline at its first dispatch (lavapipe), each kernel's time then includes the
    /// compile of the pipeline it is the first to use (with `--no-shader-cache`, a cold
    /// start's compiles shader by shader).
    #[arg(long)]
    profile_first: bool,
    /// Disable Mesa's on-disk shader cache (MESA_SHADER_CACHE_DISABLE) for a truly cold start.
    #[arg(long)]
    no_shader_cache: bool,
    /// Also measure the adapter's FMA throughput and give the pass as a share of it (always
    /// done on a CPU adapter such as lavapipe, where it takes a second or two).
    #[arg(long)]
    probe: bool,
    #[arg(long)]
    json: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(u32, u32)> {
    let (h, w) = s
        .split_once('x')
        .with_context(|| format!("`--size {s}`: expected HxW"))?;
    Ok((
        h.trim().parse().with_context(|| format!("`--size {s}`"))?,
        w.trim().parse().with_context(|| format!("`--size {s}`"))?,
    ))
}

pub fn run(args: Args) -> Result<()> {
    if args.runs == 0 || args.passes.contains(&0) {
        bail!("`--runs` and every `--passes` must be at least 1");
    }
    if args.no_shader_cache {
        // Read by Mesa when the Vulkan driver loads, which happens below; single-threaded here.
        std::env::set_var("MESA_SHADER_CACHE_DISABLE", "true");
    }
    let start = Instant::now();
    let mut models = match args.synthetic.as_deref() {
        None => args.model.load()?,
        Some(kind) => {
            let widths = match kind {
                "paper" => Widths::PAPER,
                "demo" => Widths::DEMO,
                other => bail!("`--synthetic` must be `paper` or `demo`, got `{other}`"),
            };
            let dropout = DropoutSettings::variant(&args.variant, 0.3, DropoutMode::Element)?;
            let members = args.model.members.unwrap_or(1);
            (0..members)
                .map(|seed| Model::synthetic(widths, 192, 256, dropout.clone(), 1 + seed as u64))
                .collect()
        }
    };
    if let Some(size) = &args.size {
        let (h, w) = parse_size(size)?;
        for m in &mut models {
            m.meta.height = h;
            m.meta.width = w;
        }
    }
    let (h, w) = (models[0].meta.height, models[0].meta.width);
    let ctx = common::gpu()?;
    let adapter = ctx.adapter_info().name.clone();
    let mut predictor = common::session(ctx.clone(), &models, args.model.config()?)?;
    let setup_s = start.elapsed().as_secs_f64();
    let img = RgbImage::new(w, h, (0..w * h * 3).map(|i| (i * 37 % 251) as u8).collect())?;
    let first_profile = if args.profile_first {
        Some(predictor.profile_first_pass(&img, 0)?)
    } else {
        predictor.predict(&img, RunOptions::new(1).with_seed(0))?;
        None
    };
    let cold_s = start.elapsed().as_secs_f64();
    let (flops, prefix_flops) = predictor.model().flops_per_pass();
    let info = ctx.adapter_info();
    let probe = args.probe || info.device_type == wgpu::DeviceType::Cpu;
    // The probe runs before and after the timings and the faster counts: a neighbour's load
    // on a shared host slows one of them.
    let fma_before = probe.then(|| super::probe::fma_gflops(&ctx)).transpose()?;
    let mut predictions = Vec::new();
    for &m in &args.passes {
        predictions.push(predictor.time_predictions(&img, m, args.runs)?);
    }
    // M = 1 is the pass itself: timed once when --passes asks for it too.
    let pass = match predictions.iter().find(|t| t.passes == 1) {
        Some(t) => t.clone(),
        None => predictor.time_predictions(&img, 1, args.runs)?,
    };
    let memory = predictor.memory();
    let gflops = flops as f64 / pass.median_s / 1e9;
    let driver = format!("{} {}", info.driver, info.driver_info);
    let host = super::probe::host_cpu();
    let fma = match fma_before {
        Some(before) => Some(before.max(super::probe::fma_gflops(&ctx)?)),
        None => None,
    };

    println!("adapter:      {adapter}");
    println!("driver:       {driver}");
    if let Some(note) = super::common::lavapipe_note() {
        println!("lavapipe:     {note}");
    }
    println!(
        "host cpu:     {}, {}, {} threads",
        host.model, host.isa, host.threads
    );
    let geometry = ctx.conv_geometry();
    if geometry.path == bayesdepth::ConvPath::Tiled {
        let tile = geometry.register_tile;
        println!(
            "convs:        Tiled path, {} lanes at most, {}x{} register tiles (pixels x channels a lane)",
            geometry.lanes, tile.pixels, tile.channels
        );
    } else {
        println!(
            "convs:        {:?} path, {} lanes, {:?} reads, {} pixels a lane",
            geometry.path, geometry.lanes, geometry.reads, geometry.pixels
        );
    }
    if let Some(fma) = fma {
        println!(
            "fma probe:    {fma:.1} GFLOP/s (8 vec4 accumulators, workgroups of 8; the faster of one run before the timings and one after); the pass below at {:.0}% of it",
            100.0 * gflops / fma
        );
    }
    let resident = if predictor.model().resident_members() < predictor.model().member_count() {
        format!(
            ", {} resident (streamed)",
            predictor.model().resident_members()
        )
    } else {
        String::new()
    };
    println!("model:        {} ({} member(s){resident}), widths {:?} / {:?}, input {h}x{w}, dropout {} at {} sites, batch {} sample(s) per dispatch", super::eval::model_name(&models), predictor.model().member_count(), predictor.model().widths().enc, predictor.model().widths().dec, predictor.model().dropout().variant, predictor.model().dropout().sites.len(), predictor.model().batch());
    println!(
        "one pass:     {:.2} GFLOP (deterministic prefix {:.2} GFLOP, computed once per image)",
        flops as f64 / 1e9,
        prefix_flops as f64 / 1e9
    );
    println!(
        "cold start:   {:.2} s (load, {} pipelines, first {}: {:.2} s before the first){}",
        cold_s,
        ctx.pipeline_count(),
        if args.profile_first {
            "profiled pass"
        } else {
            "pass"
        },
        setup_s,
        if args.no_shader_cache {
            ", shader cache off"
        } else {
            ""
        }
    );
    println!("pass (M=1):   median {:.1} ms, min {:.1}, max {:.1} ({gflops:.2} GFLOP/s, including upload, finalize and readback)", pass.median_s * 1e3, pass.min_s * 1e3, pass.max_s * 1e3);
    for t in &predictions {
        println!(
            "M={:<4}       median {:.1} ms, min {:.1}, max {:.1}",
            t.passes,
            t.median_s * 1e3,
            t.min_s * 1e3,
            t.max_s * 1e3
        );
    }
    let mib = |b: u64| b as f64 / 1048576.0;
    println!(
        "gpu memory:   weights {:.2} MiB, activations {:.2}, input textures {:.2}, winograd {:.2}, accumulators {:.2}, staging {:.2}, uniforms {:.3}; total {:.2} MiB",
        mib(memory.weights), mib(memory.activations), mib(memory.input_textures), mib(memory.winograd), mib(memory.accumulators), mib(memory.staging), mib(memory.uniforms), mib(memory.total())
    );
    let profile = if args.profile || args.profile_first {
        let times = match first_profile {
            Some(times) => times,
            None => predictor.profile(&img, 0)?,
        };
        // A Winograd conv's stage lines follow its own, which sums them.
        let lines = || times.iter().filter(|t| t.stage.is_none());
        let total: f64 = lines().map(|t| t.seconds).sum();
        let between: f64 = lines().map(|t| t.before_s).sum();
        println!(
            "\nprofile of {} {} (GPU timestamps), total {:.1} ms in the kernels, {:.1} ms between them (\"before\": input copies into textures, the driver's work between passes):",
            if args.profile_first {
                "the first"
            } else {
                "one"
            },
            if predictor.model().batch() > 1 {
                format!("batch of {} samples", predictor.model().batch())
            } else {
                "pass".to_string()
            },
            total * 1e3,
            between * 1e3
        );
        println!(
            "{:<28} {:>9} {:>8} {:>9} {:>9}",
            "kernel", "ms", "GFLOP", "GFLOP/s", "before"
        );
        for t in &times {
            let rate = if t.seconds > 0.0 {
                t.flops as f64 / t.seconds / 1e9
            } else {
                0.0
            };
            let label = match t.stage {
                Some(stage) => format!("  {stage}"),
                None => t.label.clone(),
            };
            println!(
                "{:<28} {:>9.2} {:>8.3} {:>9.2} {:>9.2}",
                label,
                t.seconds * 1e3,
                t.flops as f64 / 1e9,
                rate,
                t.before_s * 1e3
            );
        }
        Some(times)
    } else {
        None
    };
    if let Some(path) = &args.json {
        let doc = serde_json::json!({
            "adapter": adapter, "driver": driver, "conv_geometry": geometry, "host_cpu": host, "fma_probe_gflops": fma, "height": h, "width": w, "flops_per_pass": flops, "prefix_flops": prefix_flops,
            "cold_start_s": cold_s, "setup_s": setup_s, "profile_first": args.profile_first, "shader_cache": !args.no_shader_cache, "pass": pass, "gflops": gflops,
            "predictions": predictions, "memory": memory, "profile": profile, "batch": predictor.model().batch(),
            "members": predictor.model().member_count(), "resident_members": predictor.model().resident_members(),
        });
        common::write_all_or_nothing(&[(path.clone(), serde_json::to_vec_pretty(&doc)?)])?;
    }
    Ok(())
}
