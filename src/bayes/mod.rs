//! MC dropout and deep-ensemble sampling on the GPU: the [`Predictor`] records all M passes
//! into one submission (the deterministic prefix once, the stochastic suffix M times; every
//! member in full for an ensemble), folds each pass into per-pixel Welford accumulators in
//! place, and finalizes the predictive distribution at the image's size.

pub(crate) mod predictor;
mod profile;

pub use predictor::{
    auto_batch, GpuImage, MemoryReport, Prediction, Predictor, PredictorConfig, RunOptions,
    AUTO_BATCH_BUDGET_BYTES, IMAGE_SIZES_CACHED,
};
pub use profile::{KernelTime, Timing};
