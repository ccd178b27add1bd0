//! `bayesdepth eval --data DIR`: the depth and uncertainty metrics of docs/specification.md section 7 over a
//! dataset folder, printed as a table in the paper's layout.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use bayesdepth::RunOptions;
use bayesdepth_eval::io::dataset::Dataset;
use bayesdepth_eval::metrics::{
    DepthAccumulator, DepthMetrics, DepthRange, SetAccumulator, UncertaintyMetrics,
};

use super::common::{self, ModelArgs};
use super::plot;

#[derive(clap::Args)]
pub struct Args {
    /// Dataset folder (docs/specification.md section 9).
    #[arg(long)]
    data: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// Passes M, or a comma-separated list (e.g. 1,2,4,8,16,32) for metrics against M.
    /// Ensembles: passes per member.
    #[arg(long, default_value = "16", value_delimiter = ',')]
    passes: Vec<u32>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Valid ground truth lies strictly between these (metres); default max: the model's.
    #[arg(long, default_value_t = 1e-3)]
    min_depth: f64,
    #[arg(long)]
    max_depth: Option<f64>,
    /// Name of the model in the table (default: the file stem, or `ensemble(N)`).
    #[arg(long)]
    name: Option<String>,
    /// Write the metrics and curves as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write PNG plots: calibration, sparsification, and metrics against M.
    #[arg(long)]
    plots: Option<PathBuf>,
    /// Evaluate only the first N frames.
    #[arg(long)]
    limit: Option<usize>,
    /// Also score the constant predictor: the mean valid depth of this (training) folder's
    /// ground truth, predicted everywhere.
    #[arg(long)]
    baseline_from: Option<PathBuf>,
}

/// Mean valid ground-truth depth of a dataset folder.
fn mean_depth(dir: &std::path::Path, range: DepthRange) -> Result<f64> {
    let data = Dataset::open(dir).with_context(|| format!("opening `{}`", dir.display()))?;
    let (mut sum, mut n) = (0.0f64, 0u64);
    for i in 0..data.len() {
        for d in data.depth(i)?.2 {
            let d = f64::from(d);
            if d > range.min_m && d < range.max_m {
                sum += d;
                n += 1;
            }
        }
    }
    if n == 0 {
        bail!("no valid depth in `{}`", dir.display());
    }
    Ok(sum / n as f64)
}

#[derive(serde::Serialize)]
pub struct Row {
    pub model: String,
    pub passes: u32,
    pub samples: u32,
    pub images: usize,
    pub depth: DepthMetrics,
    pub uncertainty: UncertaintyMetrics,
}

pub fn run(args: Args) -> Result<()> {
    if args.passes.contains(&0) {
        bail!("`--passes` must be at least 1, got 0");
    }
    let data = Dataset::open(&args.data)
        .with_context(|| format!("opening dataset `{}`", args.data.display()))?;
    let models = args.model.load()?;
    let name = args.name.clone().unwrap_or_else(|| model_name(&models));
    let range = DepthRange {
        min_m: args.min_depth,
        max_m: args
            .max_depth
            .unwrap_or(f64::from(models[0].meta.max_depth_m)),
    };
    let mut predictor = common::session(common::gpu()?, &models, args.model.config()?)?;
    let frames = args.limit.unwrap_or(data.len()).min(data.len());
    let baseline = args
        .baseline_from
        .as_deref()
        .map(|d| mean_depth(d, range))
        .transpose()?;
    let mut baseline_acc = DepthAccumulator::default();
    let bar = common::progress((frames * args.passes.len()) as u64, "eval");
    let mut rows = Vec::new();
    for &passes in &args.passes {
        let mut set = SetAccumulator::new(range);
        let mut samples = 0;
        for i in 0..frames {
            let rgb = data.rgb(i)?;
            let (w, h, gt) = data.depth(i)?;
            if (w, h) != (rgb.width, rgb.height) {
                bail!(
                    "frame `{}`: depth is {w}x{h} but the image is {}x{}",
                    data.frames[i],
                    rgb.width,
                    rgb.height
                );
            }
            let p = predictor.predict(&rgb, RunOptions::new(passes).with_seed(args.seed))?;
            samples = p.samples;
            set.add(&gt, &p.depth, &p.total)?;
            if let (Some(b), true) = (baseline, rows.is_empty()) {
                baseline_acc.add(&gt, &vec![b as f32; gt.len()], range);
            }
            bar.inc(1);
        }
        let Some(metrics) = set.finish() else {
            bail!(
                "no valid ground-truth pixel in `{}` (range {} .. {} m)",
                args.data.display(),
                range.min_m,
                range.max_m
            );
        };
        rows.push(Row {
            model: name.clone(),
            passes,
            samples,
            images: metrics.images,
            depth: metrics.depth,
            uncertainty: metrics.uncertainty,
        });
    }
    bar.finish_and_clear();
    print!("{}", table(&rows));
    for r in &rows {
        println!(
            "{} M={}: Spearman rank correlation of |error| and predicted sigma {:.3} over {} pixels",
            r.model, r.samples, r.uncertainty.spearman_error_sigma, r.uncertainty.pixels
        );
    }
    let baseline_row = baseline.and_then(|b| baseline_acc.mean().map(|m| (b, m)));
    if let Some((b, m)) = &baseline_row {
        println!(
            "constant {b:.3} m everywhere: abs_rel {:.4}, rmse {:.4}, a1 {:.4}",
            m.abs_rel, m.rmse, m.a1
        );
    }
    if let Some(path) = &args.json {
        let baseline = baseline_row.map(
            |(b, m)| serde_json::json!({"depth_m": b, "from": args.baseline_from, "metrics": m}),
        );
        let doc = serde_json::json!({"data": args.data, "range": range, "seed": args.seed, "rows": rows, "constant_baseline": baseline});
        common::write_all_or_nothing(&[(path.clone(), serde_json::to_vec_pretty(&doc)?)])?;
    }
    if let Some(dir) = &args.plots {
        plot::write_eval_plots(dir, &rows)?;
    }
    Ok(())
}

/// The model's name in tables: the file stem, or `ensemble(N)`.
pub fn model_name(models: &[bayesdepth::Model]) -> String {
    bayesdepth_eval::metrics::model_name(models)
}

/// The paper's table layout.
pub fn table(rows: &[Row]) -> String {
    let mut out = format!(
        "{:<20} {:>4} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}\n",
        "Model",
        "M",
        "Abs Rel",
        "Sq Rel",
        "RMSE",
        "RMSE log",
        "d<1.25",
        "d<1.25^2",
        "d<1.25^3",
        "AUCE",
        "AUSE"
    );
    for r in rows {
        let d = &r.depth;
        out.push_str(&format!(
            "{:<20} {:>4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4}\n",
            r.model, r.samples, d.abs_rel, d.sq_rel, d.rmse, d.rmse_log, d.a1, d.a2, d.a3, r.uncertainty.auce, r.uncertainty.ause_rmse
        ));
    }
    out
}
