//! Subcommands of the `bayesdepth` binary (docs/specification.md section 10). Each is a thin layer over the
//! library.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod bench;
mod common;
mod compare;
mod eval;
mod icp;
mod info;
mod inspect;
mod plot;
mod predict;
mod probe;

#[derive(Parser)]
#[command(
    name = "bayesdepth",
    version,
    about = "Bayesian single-view depth on the GPU (wgpu)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The adapter in use, its limits and features.
    Info(info::Args),
    /// Architecture, widths, dropout sites and p, parameter count and metadata of a weight file.
    Inspect(inspect::Args),
    /// Depth and uncertainty maps for images.
    Predict(predict::Args),
    /// Depth and uncertainty metrics over a dataset folder.
    Eval(eval::Args),
    /// Pseudo-RGBD ICP over a dataset's pairs, keeping the least uncertain points.
    Icp(icp::Args),
    /// Latency, GFLOP/s and GPU memory; --profile times every kernel.
    Bench(bench::Args),
    /// Abs Rel, AUCE and AUSE against M (or N) for several `eval --json` results: a PNG and a
    /// table.
    Compare(compare::Args),
}

/// Parses the command line and runs the command. Call it from `main` before any other
/// thread exists: a command that opens the device may first set lavapipe's width and threads
/// ([`common::tune_lavapipe`]), which the others leave alone (its adapter probe would also
/// print the Vulkan loader's warnings on their stderr).
pub fn run() -> Result<()> {
    let cli = Cli::parse();
    if !matches!(cli.command, Command::Inspect(_) | Command::Compare(_)) {
        common::tune_lavapipe();
    }
    match cli.command {
        Command::Info(args) => info::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Predict(args) => predict::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Icp(args) => icp::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Compare(args) => compare::run(args),
    }
}
