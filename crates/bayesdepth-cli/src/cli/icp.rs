//! `bayesdepth icp --data DIR`: pseudo-RGBD ICP over the dataset's pairs with the fraction q of
//! least uncertain points (docs/specification.md section 8), as the paper's Table IV.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use bayesdepth::{Prediction, RunOptions};
use bayesdepth_eval::icp::{
    estimate_normals, icp, lowest_variance, pose_error, DAffine3, IcpParams, Method,
};
use bayesdepth_eval::io::dataset::Dataset;
use bayesdepth_eval::io::ply::Intrinsics;

use super::common::{self, ModelArgs};

#[derive(clap::Args)]
pub struct Args {
    /// Dataset folder with poses.txt and pairs.txt (docs/specification.md section 9).
    #[arg(long)]
    data: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    /// MC dropout passes M (ensembles: per member).
    #[arg(long, default_value_t = 16)]
    passes: u32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fractions q of the valid points to keep, lowest total variance first.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.3,0.5,0.75,0.9,0.95,0.99,1.0"
    )]
    percentiles: Vec<f64>,
    /// Use ground-truth depth for the points (still ranked by predicted variance), to separate
    /// ICP error from depth error.
    #[arg(long)]
    oracle: bool,
    /// `plane` (point-to-plane, default) or `point` (point-to-point).
    #[arg(long, default_value = "plane")]
    method: String,
    /// Maximum correspondence distance, metres.
    #[arg(long, default_value_t = 0.2)]
    max_distance: f64,
    /// Pairs with fewer valid points than this (after selection) are reported, not used.
    #[arg(long, default_value_t = 100)]
    min_points: usize,
    /// Keep every k-th pixel in each direction (speed; 1 keeps all).
    #[arg(long, default_value_t = 2)]
    stride: u32,
    /// Name of the model in the table.
    #[arg(long)]
    name: Option<String>,
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(serde::Serialize)]
struct PairResult {
    source: usize,
    target: usize,
    points: (usize, usize),
    status: &'static str,
    translation_error_m: Option<f64>,
    rotation_error_deg: Option<f64>,
    fitness: Option<f64>,
    iterations: Option<usize>,
}

#[derive(serde::Serialize)]
struct Row {
    q: f64,
    pairs: usize,
    used: usize,
    too_few_points: usize,
    not_converged: usize,
    rmse_t_m: Option<f64>,
    rmse_r_deg: Option<f64>,
    results: Vec<PairResult>,
}

/// Valid points of one frame and their predicted total variance.
fn frame_cloud(
    data: &Dataset,
    i: usize,
    pred: &Prediction,
    oracle: bool,
    stride: u32,
    max_depth: f64,
) -> Result<(Vec<[f64; 3]>, Vec<f64>)> {
    let k: Intrinsics = data.intrinsics.scaled_to(pred.width, pred.height);
    let gt = if oracle { Some(data.depth(i)?.2) } else { None };
    let mut pts = Vec::new();
    let mut var = Vec::new();
    for v in (0..pred.height).step_by(stride as usize) {
        for u in (0..pred.width).step_by(stride as usize) {
            let idx = (v * pred.width + u) as usize;
            let d = f64::from(gt.as_ref().map_or(pred.depth[idx], |g| g[idx]));
            if !(d.is_finite() && d > 1e-3 && d < max_depth) {
                continue;
            }
            pts.push(k.back_project(u, v, d));
            var.push(f64::from(pred.total[idx]));
        }
    }
    Ok((pts, var))
}

pub fn run(args: Args) -> Result<()> {
    let method = match args.method.as_str() {
        "plane" => Method::PointToPlane,
        "point" => Method::PointToPoint,
        other => bail!("`--method` must be `plane` or `point`, got `{other}`"),
    };
    if let Some(q) = args.percentiles.iter().find(|q| !(**q > 0.0 && **q <= 1.0)) {
        bail!("`--percentiles` must lie in (0, 1], got {q}");
    }
    if args.stride == 0 {
        bail!("`--stride` must be at least 1");
    }
    let data = Dataset::open(&args.data)
        .with_context(|| format!("opening dataset `{}`", args.data.display()))?;
    let Some(poses) = data.poses.clone() else {
        bail!("`{}` has no poses.txt", args.data.display())
    };
    if data.pairs.is_empty() {
        bail!("`{}` has no pairs (pairs.txt)", args.data.display());
    }
    let models = args.model.load()?;
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| super::eval::model_name(&models));
    let max_depth = f64::from(models[0].meta.max_depth_m);
    let mut predictor = common::session(common::gpu()?, &models, args.model.config()?)?;
    let params = IcpParams {
        method,
        max_correspondence_distance: args.max_distance,
        ..Default::default()
    };

    let mut frames: Vec<usize> = data.pairs.iter().flat_map(|&(i, j)| [i, j]).collect();
    frames.sort_unstable();
    frames.dedup();
    let bar = common::progress((frames.len() + data.pairs.len()) as u64, "icp");
    let mut clouds = BTreeMap::new();
    for &f in &frames {
        let pred = predictor.predict(
            &data.rgb(f)?,
            RunOptions::new(args.passes).with_seed(args.seed),
        )?;
        clouds.insert(
            f,
            frame_cloud(&data, f, &pred, args.oracle, args.stride, max_depth)?,
        );
        bar.inc(1);
    }
    let mut rows: Vec<Row> = args
        .percentiles
        .iter()
        .map(|&q| Row {
            q,
            pairs: data.pairs.len(),
            used: 0,
            too_few_points: 0,
            not_converged: 0,
            rmse_t_m: None,
            rmse_r_deg: None,
            results: vec![],
        })
        .collect();
    for &(i, j) in &data.pairs {
        // Align view j (source) to view i (target): the estimate is the pose of j in i.
        let truth = poses[i].inverse() * poses[j];
        let (tp, tv) = &clouds[&i];
        let (sp, sv) = &clouds[&j];
        for row in rows.iter_mut() {
            let target = lowest_variance(tp, tv, row.q);
            let source = lowest_variance(sp, sv, row.q);
            let mut r = PairResult {
                source: j,
                target: i,
                points: (source.len(), target.len()),
                status: "ok",
                translation_error_m: None,
                rotation_error_deg: None,
                fitness: None,
                iterations: None,
            };
            if source.len() < args.min_points || target.len() < args.min_points {
                r.status = "too few points";
                row.too_few_points += 1;
            } else {
                let normals =
                    (method == Method::PointToPlane).then(|| estimate_normals(&target, 30));
                let res = icp(
                    &source,
                    &target,
                    normals.as_deref(),
                    DAffine3::IDENTITY,
                    &params,
                )?;
                r.fitness = Some(res.fitness);
                r.iterations = Some(res.iterations);
                let (et, er) = pose_error(&truth, &res.transformation);
                r.translation_error_m = Some(et);
                r.rotation_error_deg = Some(er);
                if !res.converged {
                    r.status = "not converged";
                    row.not_converged += 1;
                }
            }
            row.results.push(r);
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    for row in rows.iter_mut() {
        let used: Vec<&PairResult> = row.results.iter().filter(|r| r.status == "ok").collect();
        row.used = used.len();
        // Root mean square of one error over the used pairs (None when no pair was used).
        let rms = |error: fn(&PairResult) -> Option<f64>| {
            let n = used.len() as f64;
            (n > 0.0).then(|| {
                (used
                    .iter()
                    .map(|r| error(r).unwrap_or(0.0).powi(2))
                    .sum::<f64>()
                    / n)
                    .sqrt()
            })
        };
        row.rmse_t_m = rms(|r| r.translation_error_m);
        row.rmse_r_deg = rms(|r| r.rotation_error_deg);
    }
    let depth_source = if args.oracle {
        "ground truth"
    } else {
        "predicted"
    };
    println!(
        "{name}, {} depth, {:?}, M = {}, {} pairs",
        depth_source,
        method,
        args.passes,
        data.pairs.len()
    );
    println!(
        "{:>6} {:>12} {:>14} {:>6} {:>10} {:>14}",
        "q", "RMSE t [m]", "RMSE r [deg]", "used", "too few", "not converged"
    );
    let fmt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |v| format!("{v:.p$}"));
    for row in &rows {
        println!(
            "{:>6.2} {:>12} {:>14} {:>6} {:>10} {:>14}",
            row.q,
            fmt(row.rmse_t_m, 4),
            fmt(row.rmse_r_deg, 3),
            row.used,
            row.too_few_points,
            row.not_converged
        );
    }
    if let Some(path) = &args.json {
        let doc = serde_json::json!({"model": name, "data": args.data, "oracle": args.oracle, "passes": args.passes, "params": params, "stride": args.stride, "rows": rows});
        common::write_all_or_nothing(&[(path.clone(), serde_json::to_vec_pretty(&doc)?)])?;
    }
    Ok(())
}
