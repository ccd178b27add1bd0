//! MC dropout and ensembles at full width (encoder 64-512, decoder 16-256) and 192x256 on the
//! adapter `GpuContext::new` picks, with synthetic weights. Prints:
//! - the speedup of prefix reuse for CDec at M = 8 and 32 (reuse vs recompute every pass,
//!   one sample per dispatch);
//! - batched MC samples (B per dispatch): CEnc M = 8 against one pass, CDec M = 32 against 32
//!   full unbatched passes, and activation memory by B and M;
//! - GPU memory by class for MC dropout at M = 1..24 and for ensembles of N = 1..24 members.
//!
//! Run: `cargo bench --bench bayes` (a few minutes on lavapipe). BAYESDEPTH_BENCH_QUICK=1 runs
//! a reduced set.

use std::sync::Arc;

use bayesdepth::meta::{DropoutMode, DropoutSettings, Widths};
use bayesdepth::{
    ContextOptions, GpuContext, GpuModel, Model, ModelConfig, RgbImage, RunOptions, Session,
};

const H: u32 = 192;
const W: u32 = 256;

fn dropout(variant: &str, p: f32) -> DropoutSettings {
    DropoutSettings::variant(variant, p, DropoutMode::Element).unwrap()
}

fn frame() -> RgbImage {
    let data = (0..W * H * 3).map(|i| (i * 31 % 255) as u8).collect();
    RgbImage::new(W, H, data).unwrap()
}

fn median_secs(p: &mut Session, img: &RgbImage, passes: u32, runs: usize) -> f64 {
    p.time_predictions(img, passes, runs).unwrap().median_s
}

/// `models` on `ctx` and one session on them.
fn session(
    ctx: Arc<GpuContext>,
    models: &[Model],
    config: ModelConfig,
) -> bayesdepth::Result<Session> {
    Arc::new(GpuModel::new(ctx, models, config)?).session()
}

fn mib(b: u64) -> f64 {
    b as f64 / (1024.0 * 1024.0)
}

fn main() {
    let quick = std::env::var("BAYESDEPTH_BENCH_QUICK").is_ok();
    let options = ContextOptions::from_env().expect("valid bayesdepth environment variables");
    let ctx = Arc::new(GpuContext::new(options).expect("a gpu adapter"));
    println!("adapter: {}", ctx.adapter_info().name);
    let img = frame();

    println!("\nprefix reuse, CDec p = 0.5, full width, {H}x{W} (median of 3 after warm-up):");
    println!(
        "{:>4} {:>12} {:>12} {:>8}",
        "M", "reuse [s]", "recompute [s]", "speedup"
    );
    let cdec = Model::synthetic(Widths::PAPER, H, W, dropout("CDec", 0.5), 1);
    let one = ModelConfig::default().with_batch(Some(1));
    let mut reuse = session(ctx.clone(), std::slice::from_ref(&cdec), one.clone()).unwrap();
    let mut full = session(
        ctx.clone(),
        std::slice::from_ref(&cdec),
        one.clone().with_reuse_prefix(false),
    )
    .unwrap();
    let (flops, prefix) = reuse.model().plan().flops();
    println!(
        "(one pass {:.2} GFLOP, of which the reused prefix {:.2})",
        flops as f64 / 1e9,
        prefix as f64 / 1e9
    );
    let mut full_32 = 0.0;
    for m in if quick { vec![8] } else { vec![8, 32] } {
        let a = median_secs(&mut reuse, &img, m, 3);
        let b = median_secs(&mut full, &img, m, 3);
        println!("{m:>4} {a:>12.3} {b:>12.3} {:>7.2}x", b / a);
        full_32 = b * 32.0 / f64::from(m);
    }
    drop((reuse, full));

    let batches: Vec<u32> = if quick { vec![1, 4] } else { vec![1, 2, 4, 8] };
    println!("\nbatched MC samples, full width, {H}x{W} (median of 3 after warm-up):");
    let cenc = Model::synthetic(Widths::PAPER, H, W, dropout("CEnc", 0.3), 2);
    let mut single = session(ctx.clone(), std::slice::from_ref(&cenc), one.clone()).unwrap();
    let pass = median_secs(&mut single, &img, 1, 3);
    drop(single);
    println!("CEnc p = 0.3, one pass (B = 1): {:.3} s", pass);
    println!("{:>3} {:>14} {:>12}", "B", "M = 8 [s]", "/ one pass");
    for &b in &batches {
        let config = ModelConfig::default().with_batch(Some(b));
        let mut p = session(ctx.clone(), std::slice::from_ref(&cenc), config).unwrap();
        let t = median_secs(&mut p, &img, 8, 3);
        println!("{b:>3} {t:>14.3} {:>11.2}x", t / pass);
    }
    let m = if quick { 8 } else { 32 };
    println!(
        "CDec p = 0.5, M = {m} (prefix reused) against {m} full unbatched passes ({:.3} s, from \
         the recompute column above):",
        full_32 * f64::from(m) / 32.0
    );
    println!(
        "{:>3} {:>14} {:>12}",
        "B",
        format!("M = {m} [s]"),
        "speedup"
    );
    for &b in &batches {
        let config = ModelConfig::default().with_batch(Some(b));
        let mut p = session(ctx.clone(), std::slice::from_ref(&cdec), config).unwrap();
        let t = median_secs(&mut p, &img, m, 3);
        println!(
            "{b:>3} {t:>14.3} {:>11.2}x",
            full_32 * f64::from(m) / 32.0 / t
        );
    }
    println!("activation memory [MiB] by B (CEnc; the same at M = 1 and M = 64):");
    println!("{:>3} {:>11} {:>8}", "B", "activations", "total");
    for &b in &batches {
        let config = ModelConfig::default().with_batch(Some(b));
        let mut p = session(ctx.clone(), std::slice::from_ref(&cenc), config).unwrap();
        p.predict(&img, RunOptions::new(1).with_seed(0)).unwrap();
        let r1 = p.memory();
        p.predict(&img, RunOptions::new(64).with_seed(0)).unwrap();
        assert_eq!(r1, p.memory(), "memory grew with M at B = {b}");
        println!(
            "{b:>3} {:>11.2} {:>8.2}",
            mib(r1.activations),
            mib(r1.total())
        );
    }

    println!("\nGPU memory [MiB], MC dropout (CEnc p = 0.3), one model, by passes M:");
    println!(
        "{:>4} {:>8} {:>11} {:>12} {:>8} {:>8} {:>8}",
        "M", "weights", "activations", "accumulators", "staging", "uniforms", "total"
    );
    let mut mc = session(
        ctx.clone(),
        std::slice::from_ref(&cenc),
        ModelConfig::default(),
    )
    .unwrap();
    for m in if quick {
        vec![1, 2]
    } else {
        vec![1, 2, 4, 8, 16, 24]
    } {
        mc.predict(&img, RunOptions::new(m).with_seed(0)).unwrap();
        let r = mc.memory();
        println!(
            "{m:>4} {:>8.2} {:>11.2} {:>12.2} {:>8.2} {:>8.3} {:>8.2}",
            mib(r.weights),
            mib(r.activations),
            mib(r.accumulators),
            mib(r.staging),
            mib(r.uniforms),
            mib(r.total())
        );
    }
    drop(mc);

    println!("\nGPU memory [MiB], deep ensemble (no dropout), by members N (one prediction each):");
    println!(
        "{:>4} {:>8} {:>11} {:>12} {:>8} {:>8} {:>8}",
        "N", "weights", "activations", "accumulators", "staging", "uniforms", "total"
    );
    for n in if quick {
        vec![1u32, 2]
    } else {
        vec![1u32, 2, 4, 8, 16, 24]
    } {
        let members: Vec<Model> = (0..n)
            .map(|i| {
                Model::synthetic(
                    Widths::PAPER,
                    H,
                    W,
                    dropout("none", 0.0),
                    100 + u64::from(i),
                )
            })
            .collect();
        let mut e = session(ctx.clone(), &members, ModelConfig::default()).unwrap();
        e.predict(&img, RunOptions::new(1).with_seed(0)).unwrap();
        let r = e.memory();
        println!(
            "{n:>4} {:>8.2} {:>11.2} {:>12.2} {:>8.2} {:>8.3} {:>8.2}",
            mib(r.weights),
            mib(r.activations),
            mib(r.accumulators),
            mib(r.staging),
            mib(r.uniforms),
            mib(r.total())
        );
    }
}
