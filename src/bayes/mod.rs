//! MC dropout and deep-ensemble sampling on the GPU: a [`GpuModel`] holds the weights on the
//! device; each [`Session`] on it records all M passes into one submission (the deterministic
//! prefix once, the stochastic suffix M times; every member in full for an ensemble), folds
//! each pass into per-pixel Welford accumulators in place, and finalizes the predictive
//! distribution at the image's size.

mod anytime;
mod input;
mod model;
mod profile;
pub(crate) mod session;

pub use input::{ImageView, Input, PixelFormat};
#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use model::{auto_batch, GpuModel, ModelConfig, AUTO_BATCH_BUDGET_BYTES};
#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use profile::{KernelTime, Timing};
#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use session::{
    MemoryReport, Prediction, RunOptions, Session, IMAGE_SIZES_CACHED, PASSES_PER_SUBMISSION,
};
