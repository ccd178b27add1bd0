//! bayesdepth: Bayesian single-view depth (MC dropout and deep ensembles) on the GPU through
//! wgpu compute shaders.
//!
//! This is the core crate: the GPU context, the kernels, model loading and the [`Predictor`].
//! It reads no image files and draws no plots; `bayesdepth-eval` (metrics, ICP, file formats)
//! and `bayesdepth-cli` (the `bayesdepth` binary) build on it.
//!
//! ```no_run
//! use std::sync::Arc;
//! use bayesdepth::{GpuContext, Model, Predictor, PredictorConfig, RgbImage, RunOptions};
//!
//! # fn main() -> bayesdepth::Result<()> {
//! let ctx = Arc::new(GpuContext::new()?);
//! let model = Model::load("models/demo_cenc.safetensors")?;
//! let mut predictor = Predictor::new(ctx, &[model], PredictorConfig::default())?;
//! let image = RgbImage::new(256, 192, vec![128; 256 * 192 * 3])?;
//! let p = predictor.predict(&image, RunOptions::new(16).with_seed(7))?;
//! // p.depth, p.epistemic, p.aleatoric, p.total: Vec<f32> at the image's size
//! # Ok(()) }
//! ```
//!
//! Errors are one enum, [`Error`]; [`Error::kind`] sorts them into what a caller can act on
//! (out of memory, a device limit, bad input, a bad model file, ...). The crate logs through
//! the `log` facade and never prints.
//!
//! The modules behind the public types (`gpu`, `kernels`, `graph`, `model`, `bayes`) are
//! private; the `internals` feature exposes them, unstable, for this repository's own tests
//! and benchmarks.

/// Declares the internal modules: private, or public (and hidden from the docs) with the
/// `internals` feature.
macro_rules! internal_modules {
    ($($name:ident),* $(,)?) => {
        $(
            #[cfg(feature = "internals")]
            #[doc(hidden)]
            pub mod $name;
            #[cfg(not(feature = "internals"))]
            pub(crate) mod $name;
        )*
    };
}

internal_modules!(arch, bayes, gpu, graph, kernels, model);

mod error;
mod image;

pub use arch::VARIANTS;
pub use bayes::{
    auto_batch, GpuImage, KernelTime, MemoryReport, Prediction, Predictor, PredictorConfig,
    RunOptions, Timing, AUTO_BATCH_BUDGET_BYTES, IMAGE_SIZES_CACHED,
};
pub use error::{Error, ErrorKind, GpuErrorKind, Result};
pub use gpu::{
    texture_width, ConvGeometry, ConvPath, ConvReads, DeviceProfile, GpuContext, StorageBuffer,
    ACTIVATION_TEXTURE_WIDTH, CONV_PATH_ENV, CONV_READS_ENV, PHILOX_ENV, WEIGHT_TEXTURE_WIDTH,
};
pub use image::RgbImage;
pub use kernels::conv2d::{ConvLayout, DropoutMode};
pub use model::{site_name, variant_sites, DropoutSettings, Model, ModelMeta, Widths, SITE_COUNT};
#[cfg(feature = "demo-model")]
pub use model::{DEMO_MODEL, DEMO_MODEL_NAME};
