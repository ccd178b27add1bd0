//! `bayesdepth compare`: one chart per metric with a curve per model, from the JSON files
//! of `eval --json` (docs/results.md: the variants against M, the ensemble against N), and
//! the charted values as a table on stdout.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use serde_json::Value;

use super::plot::{self, MetricsAt};

#[derive(clap::Args)]
pub struct Args {
    /// NAME=FILE[,FILE...]: a curve named NAME through every row of the files.
    #[arg(required = true, value_name = "NAME=FILES")]
    models: Vec<String>,
    /// The x axis: `passes` (M, MC dropout) or `members` (N, an ensemble at one pass each).
    #[arg(long, default_value = "passes")]
    against: String,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> Result<()> {
    let x = match args.against.as_str() {
        "passes" => ("passes M", "M"),
        "members" => ("ensemble members N (one pass each)", "N"),
        other => bail!("`--against` must be `passes` or `members`, got `{other}`"),
    };
    let mut models = Vec::new();
    for spec in &args.models {
        let (name, files) = spec
            .split_once('=')
            .with_context(|| format!("`{spec}`: expected NAME=FILE[,FILE...]"))?;
        let mut points = Vec::new();
        for file in files.split(',') {
            let text =
                std::fs::read_to_string(file).with_context(|| format!("reading `{file}`"))?;
            let doc: Value =
                serde_json::from_str(&text).with_context(|| format!("parsing `{file}`"))?;
            let rows = doc["rows"]
                .as_array()
                .with_context(|| format!("`{file}` has no `rows`: not an `eval --json` file"))?;
            for row in rows {
                points.push(metrics_at(row).with_context(|| format!("a row of `{file}`"))?);
            }
        }
        points.sort_by(|a, b| a.samples.total_cmp(&b.samples));
        models.push((name.to_string(), points));
    }
    println!(
        "{:<10} {:>3} {:>8} {:>8} {:>8}",
        "Model", x.1, "Abs Rel", "AUCE", "AUSE"
    );
    for (name, points) in &models {
        for p in points {
            println!(
                "{name:<10} {:>3} {:>8.4} {:>8.4} {:>8.4}",
                p.samples, p.abs_rel, p.auce, p.ause
            );
        }
    }
    plot::save(&args.out, &plot::against_samples(x, "", &models))
}

fn metrics_at(row: &Value) -> Result<MetricsAt> {
    let number = |v: &Value, what: &str| {
        v.as_f64()
            .with_context(|| format!("`{what}` is missing or not a number"))
    };
    Ok(MetricsAt {
        samples: number(&row["samples"], "samples")?,
        abs_rel: number(&row["depth"]["abs_rel"], "depth.abs_rel")?,
        auce: number(&row["uncertainty"]["auce"], "uncertainty.auce")?,
        ause: number(&row["uncertainty"]["ause_rmse"], "uncertainty.ause_rmse")?,
    })
}
