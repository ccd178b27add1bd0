//! Subcommands of the `bayesdepth` binary (DESIGN section 10). Each is a thin layer over the
//! library.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod info;
mod inspect;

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
}

pub fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Info(args) => info::run(args),
        Command::Inspect(args) => inspect::run(args),
    }
}
