//! `bayesdepth predict IMAGE...`: depth and uncertainty maps per image (docs/specification.md section 10).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use bayesdepth::{RunOptions, Session};
use bayesdepth_eval::io::outputs::{write_prediction, AllOrNothing, Planes, Ply};
use bayesdepth_eval::io::ply::{Intrinsics, DEFAULT_FOV_X_DEG};

use super::common::{self, ModelArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Input images (PNG or JPEG, any size).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    /// MC dropout passes M (ensembles: passes per member).
    #[arg(long, default_value_t = 16)]
    passes: u32,
    /// Seed of the dropout masks.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Anytime MC dropout: run as many of the passes as fit in MS milliseconds of wall-clock
    /// time per image, in whole batches (at least one). The JSON summary's `samples` says how
    /// many ran; the result is that of `--passes` with that count.
    #[arg(long, value_name = "MS")]
    budget_ms: Option<f64>,
    /// Anytime MC dropout: stop, in whole batches, once the mean relative change of the
    /// per-pixel standard deviation over the latest batch falls below TOL (at most
    /// `--passes`).
    #[arg(long, value_name = "TOL")]
    until_converged: Option<f32>,
    /// Output folder (created if missing).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Also write STEM.ply: points in the camera frame with the input pixel's colour (red,
    /// green, blue) and their total variance.
    #[arg(long)]
    ply: bool,
    /// With --ply: keep only the fraction q (0 < q <= 1) of the valid points with the lowest
    /// total variance, as the paper's Fig. 6 does.
    #[arg(long, default_value_t = 1.0, value_parser = parse_fraction)]
    ply_keep: f64,
    /// Pinhole intrinsics for --ply (intrinsics.json of docs/specification.md section 9; scaled to each
    /// image's size). Default: a centred camera with a 60 degree horizontal field of view.
    #[arg(long)]
    intrinsics: Option<PathBuf>,
    /// Write a JSON summary of what was written.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    if args.passes == 0 {
        bail!("`--passes` must be at least 1, got 0");
    }
    // Checked before the device opens.
    let opts = common::anytime(
        RunOptions::new(args.passes).with_seed(args.seed),
        args.budget_ms,
        args.until_converged,
    )?;
    // Ctrl-C only raises a flag: the prediction running stops after its current submission
    // of passes, nothing of an unfinished image is written, and the run ends with an error.
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    let stems = stems(&args.images)?;
    let intrinsics = args
        .intrinsics
        .as_deref()
        .map(Intrinsics::load)
        .transpose()?;
    let models = args.model.load()?;
    let ctx = common::gpu()?;
    let mut predictor =
        common::session(ctx, &models, args.model.config()?).context("building the predictor")?;
    let bars = indicatif::MultiProgress::new();
    let bar = bars.add(common::progress(args.images.len() as u64, "predict"));
    let mut summary = Vec::new();
    let mut failures = Vec::new();
    let mut interrupted = false;
    // Like a batch tool: every image that can be predicted is, each failure is one line on
    // stderr (and an entry of the JSON summary), and the exit status says whether any failed.
    for (path, stem) in args.images.iter().zip(&stems) {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let passes = bars.add(common::progress(0, "passes"));
        let mut report = |done: u32, total: u32| {
            passes.set_length(u64::from(total));
            passes.set_position(u64::from(done));
            !stop.load(Ordering::SeqCst)
        };
        let result = predict_one(
            &mut predictor,
            &args,
            opts,
            intrinsics,
            path,
            stem,
            &mut report,
        );
        passes.finish_and_clear();
        bars.remove(&passes);
        match result {
            Ok(entry) => summary.push(entry),
            Err(e) if is_cancelled(&e) => {
                interrupted = true;
                break;
            }
            Err(e) => {
                bar.suspend(|| eprintln!("error: {e:#}"));
                failures.push(serde_json::json!({"image": path, "error": format!("{e:#}")}));
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    if let Some(json) = &args.json {
        let doc = serde_json::json!({"model": models.iter().map(|m| m.path.clone()).collect::<Vec<_>>(), "passes": args.passes, "seed": args.seed, "images": summary, "failures": failures});
        common::write_all_or_nothing(&[(json.clone(), serde_json::to_vec_pretty(&doc)?)])?;
    }
    if !summary.is_empty() {
        println!("wrote {} image(s) to {}", summary.len(), args.out.display());
    }
    if interrupted {
        bail!(
            "interrupted: {} of {} image(s) written, nothing of the one that was running",
            summary.len(),
            args.images.len()
        );
    }
    if !failures.is_empty() {
        bail!(
            "{} of {} image(s) failed (listed above)",
            failures.len(),
            args.images.len()
        );
    }
    Ok(())
}

/// Whether `e` is a prediction stopped by Ctrl-C.
fn is_cancelled(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<bayesdepth::Error>()
            .is_some_and(|e| e.kind() == bayesdepth::ErrorKind::Cancelled)
    })
}

/// Reads, predicts (with `opts`) and writes one image, reporting the passes to `progress`
/// (false: stop); returns its entry of the JSON summary.
fn predict_one(
    predictor: &mut Session,
    args: &Args,
    opts: RunOptions,
    intrinsics: Option<Intrinsics>,
    path: &Path,
    stem: &str,
    progress: &mut dyn FnMut(u32, u32) -> bool,
) -> Result<serde_json::Value> {
    // The error names the image itself.
    let image = bayesdepth_eval::io::read_rgb(path)?;
    let start = std::time::Instant::now();
    let pred = predictor
        .predict_with_progress(&image, opts, progress)
        .with_context(|| format!("predicting `{}`", path.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    if (pred.width, pred.height) != (image.width, image.height) {
        bail!(
            "`{}`: the prediction is {}x{}, the image {}x{}",
            path.display(),
            pred.width,
            pred.height,
            image.width,
            image.height
        );
    }
    let k = intrinsics.map_or_else(
        || Intrinsics::from_fov(pred.width, pred.height, DEFAULT_FOV_X_DEG),
        |k| k.scaled_to(pred.width, pred.height),
    );
    let ply = args.ply.then_some(Ply {
        intrinsics: &k,
        rgb: &image.data,
        keep: args.ply_keep,
    });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating `{}`", args.out.display()))?;
    let mut set = AllOrNothing::default();
    write_prediction(&mut set, &args.out, stem, Planes::of(&pred), ply)?;
    let files = set.commit()?;
    Ok(serde_json::json!({
        "image": path,
        "width": pred.width,
        "height": pred.height,
        "samples": pred.samples,
        "seconds": seconds,
        "mean_depth_m": mean(&pred.depth),
        "mean_total_std_m": mean(&pred.total.iter().map(|v| v.sqrt()).collect::<Vec<_>>()),
        "files": files,
    }))
}

fn parse_fraction(text: &str) -> std::result::Result<f64, String> {
    match text.parse::<f64>() {
        Ok(q) if q > 0.0 && q <= 1.0 => Ok(q),
        _ => Err(format!("expected a fraction 0 < q <= 1, got `{text}`")),
    }
}

fn mean(v: &[f32]) -> f64 {
    v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len().max(1) as f64
}

/// Output stems: the file stems, which must be distinct.
fn stems(images: &[PathBuf]) -> Result<Vec<String>> {
    let mut seen = std::collections::BTreeMap::new();
    let mut out = Vec::with_capacity(images.len());
    for img in images {
        let stem = img
            .file_stem()
            .and_then(|s| s.to_str())
            .with_context(|| format!("`{}` has no usable file name", img.display()))?
            .to_string();
        if let Some(prev) = seen.insert(stem.clone(), img.clone()) {
            bail!(
                "`{}` and `{}` would write the same outputs `{stem}_*`",
                prev.display(),
                img.display()
            );
        }
        out.push(stem);
    }
    Ok(out)
}
