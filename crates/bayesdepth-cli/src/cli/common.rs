//! What the subcommands share: opening the device, choosing the model(s), atomic file output.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::OnceLock;

use anyhow::{bail, Context, Result};
use bayesdepth::{GpuContext, Model, RunOptions};

/// Model selection shared by every command that runs a network.
#[derive(clap::Args, Clone, Debug)]
pub struct ModelArgs {
    /// Weight file (repeat for a deep ensemble). Default: the shipped demo model.
    #[arg(long = "model", value_name = "FILE")]
    pub models: Vec<PathBuf>,
    /// Override the file's dropout probability p.
    #[arg(long)]
    pub dropout_p: Option<f32>,
    /// Override the dropout sites: comma-separated ids (docs/specification.md section 3), a variant name
    /// (CEnc, CDec, ...), or `none` to switch dropout off.
    #[arg(long)]
    pub dropout_sites: Option<String>,
    /// Aleatoric variance factor c in v = c b^2 (2: Laplace variance; 1: the paper's formula).
    #[arg(long, default_value_t = 2.0)]
    pub aleatoric_c: f32,
    /// MC samples per dispatch (default: chosen from the device: 8 on GPUs, 4 on CPUs); GPU
    /// memory grows with it, not with the passes. Ensembles run one member per dispatch.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub batch: Option<u32>,
    /// Use only the first N ensemble members, counted over the `--model` files in order (an
    /// ensemble of 1 to 5 from one file of 3 and two of 1, say). With `bench --synthetic`:
    /// an ensemble of N synthetic members.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub members: Option<u32>,
    /// How the conv weights are stored on the device: `as-stored` (f16 where the file's
    /// values are f16, as f16 textures or f16 pairs in storage buffers: half the memory, the
    /// same bits), `f32`, or `f16` (every weight rounded to f16 on load: for f32 files, at an
    /// error docs/performance.md measures).
    #[arg(long, default_value = "as-stored", value_parser = parse_weights)]
    pub weights: bayesdepth::WeightPrecision,
    /// Ensembles: keep only K members' weights on the device, writing each member into one
    /// of K slots per image from host memory (GPU memory then does not grow with the
    /// members; the results are the same bits). Default: every member resident.
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u32).range(1..))]
    pub resident: Option<u32>,
}

fn parse_weights(text: &str) -> std::result::Result<bayesdepth::WeightPrecision, String> {
    bayesdepth::WeightPrecision::from_name(text).map_err(|e| e.to_string())
}

impl ModelArgs {
    /// The models named, or the shipped demo model, built into the binary ([`Model::demo`])
    /// so that every command works without `--model` from any directory
    /// (models/demo_cenc.md).
    pub fn load(&self) -> Result<Vec<Model>> {
        let models = if self.models.is_empty() {
            vec![Model::demo()?]
        } else {
            // Each error names its file.
            self.models
                .iter()
                .map(Model::load)
                .collect::<std::result::Result<Vec<_>, _>>()?
        };
        match self.members {
            None => Ok(models),
            Some(n) => first_members(models, n as usize),
        }
    }

    pub fn config(&self) -> Result<bayesdepth::ModelConfig> {
        let sites = match self.dropout_sites.as_deref() {
            None => None,
            Some(text) => Some(parse_sites(text)?),
        };
        Ok(bayesdepth::ModelConfig::default()
            .with_aleatoric_c(self.aleatoric_c)
            .with_dropout_p(self.dropout_p)
            .with_dropout_sites(sites)
            .with_reuse_prefix(true)
            .with_batch(self.batch)
            .with_weights(self.weights)
            .with_resident(self.resident))
    }
}

/// The first `n` members of `models`, counted over the files in order.
fn first_members(models: Vec<Model>, n: usize) -> Result<Vec<Model>> {
    let total: usize = models.iter().map(Model::member_count).sum();
    if n > total {
        bail!("`--members {n}`: the model file(s) hold {total} member(s) in all");
    }
    let mut left = n;
    let mut kept = Vec::new();
    for mut model in models {
        if left == 0 {
            break;
        }
        let take = left.min(model.member_count());
        model.keep_members(take)?;
        left -= take;
        kept.push(model);
    }
    Ok(kept)
}

fn parse_sites(text: &str) -> Result<Vec<u32>> {
    if let Some(sites) = bayesdepth::diagnostics::variant_sites(text) {
        return Ok(sites);
    }
    text.split(',')
        .map(|s| {
            s.trim().parse::<u32>().with_context(|| {
                format!(
                    "`--dropout-sites {text}`: expected a variant name or comma-separated site ids"
                )
            })
        })
        .collect()
}

/// The lavapipe variables this process set ([`tune_lavapipe`]).
static LAVAPIPE_SET: OnceLock<Vec<bayesdepth::LavapipeSetting>> = OnceLock::new();

/// Sets the lavapipe variables that measured faster on this host where the user left them
/// unset ([`bayesdepth::lavapipe_env`]: 512-bit vectors on Mesa 22 on an AMD Zen 5 or later
/// with AVX-512, two worker threads a CPU on Mesa 22 with at most 2 CPUs). Called first
/// thing (from `cli::run`, from `main`): it sets variables, so no other thread may exist yet,
/// and the driver reads them when an instance loads it.
pub fn tune_lavapipe() {
    let env = bayesdepth::lavapipe_env();
    for setting in &env {
        // SAFETY: called from `main` (through `cli::run`) before any other thread is spawned,
        // and the probe left no instance (nor driver thread) behind, so nothing reads the
        // environment while it changes.
        unsafe { std::env::set_var(setting.var, &setting.value) };
    }
    let _ = LAVAPIPE_SET.set(env);
}

/// What `info` and `bench` say of lavapipe where [`tune_lavapipe`] set its variables.
pub fn lavapipe_note() -> Option<String> {
    let set = LAVAPIPE_SET.get().filter(|set| !set.is_empty())?;
    let each: Vec<String> = set
        .iter()
        .map(|s| format!("{}={} ({})", s.var, s.value, s.why))
        .collect();
    Some(format!(
        "{} set by bayesdepth, where it measured faster; set the variables to choose yourself",
        each.join(", ")
    ))
}

/// The device, as the environment asks ([`bayesdepth::ContextOptions::from_env`]); the
/// pipelines compile on one thread per core unless `BAYESDEPTH_COMPILE_THREADS` says.
pub fn gpu() -> Result<Arc<GpuContext>> {
    let options = bayesdepth::ContextOptions::default()
        .with_compile_threads_per_core()
        .with_env()?;
    let ctx = GpuContext::new(options).map_err(|e| match e.kind() {
        // The fix is the machine's: say what to install where nothing was found.
        bayesdepth::ErrorKind::NoAdapter => anyhow::anyhow!(
            "{e} (on a machine without a gpu, install Mesa's lavapipe: \
             `apt-get install mesa-vulkan-drivers` on Debian and Ubuntu)"
        ),
        _ => anyhow::Error::new(e),
    });
    Ok(Arc::new(ctx.context("opening the gpu")?))
}

/// `models` on `ctx` and one session on them.
pub fn session(
    ctx: Arc<GpuContext>,
    models: &[bayesdepth::Model],
    config: bayesdepth::ModelConfig,
) -> bayesdepth::Result<bayesdepth::Session> {
    Arc::new(bayesdepth::GpuModel::new(ctx, models, config)?).session()
}

/// Writes several files so that either all of them appear or none: each goes to a temporary
/// name in the same folder first, and only when every write succeeded are they renamed.
pub fn write_all_or_nothing(files: &[(PathBuf, Vec<u8>)]) -> Result<()> {
    Ok(bayesdepth_eval::io::outputs::write_all_or_nothing(files)?)
}

/// A progress bar on a terminal; hidden when stderr is not one.
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{msg} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}

/// `opts` with the anytime options of `--budget-ms` and `--until-converged`, checked.
pub fn anytime(
    opts: RunOptions,
    budget_ms: Option<f64>,
    until_converged: Option<f32>,
) -> Result<RunOptions> {
    let mut opts = opts;
    if let Some(ms) = budget_ms {
        opts = opts.with_budget_ms(ms).context("`--budget-ms`")?;
    }
    if let Some(tol) = until_converged {
        opts = opts.with_until_converged(tol);
    }
    Ok(opts)
}
