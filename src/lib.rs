//! bayesdepth: Bayesian single-view depth (MC dropout and deep ensembles) on the GPU through
//! wgpu compute shaders.
//!
//! This is the core crate: the GPU context, the kernels, model loading, the device-resident
//! [`GpuModel`] and the per-stream [`Session`]. It reads no image files, draws no plots and
//! reads no environment variable unless asked ([`ContextOptions::from_env`]);
//! `bayesdepth-eval` (metrics, ICP, file formats) and `bayesdepth-cli` (the `bayesdepth`
//! binary) build on it.
//!
//! ```no_run
//! use std::sync::Arc;
//! use bayesdepth::{ContextOptions, GpuContext, GpuModel, ImageView, Model, ModelConfig, PixelFormat, RunOptions};
//!
//! # fn main() -> bayesdepth::Result<()> {
//! let ctx = Arc::new(GpuContext::new(ContextOptions::default())?);
//! let model = Model::load("models/demo_cenc.safetensors")?;
//! // The weights go to the device once; every camera gets a session of its own.
//! let model = Arc::new(GpuModel::new(ctx, &[model], ModelConfig::default())?);
//! let mut session = model.session()?;
//! let frame = vec![128u8; 256 * 192 * 4];
//! let view = ImageView::packed(&frame, 256, 192, PixelFormat::Bgra8)?;
//! let p = session.predict(view, RunOptions::new(16).with_seed(7))?;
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

pub mod error;
mod image;

pub use bayes::{
    GpuModel, ImageView, Input, MemoryReport, ModelConfig, PixelFormat, Prediction, RunOptions,
    Session,
};
pub use error::{Error, ErrorKind, Result};
#[cfg(not(target_arch = "wasm32"))]
pub use gpu::{lavapipe_env, LavapipeSetting};
pub use gpu::{
    lavapipe_prefers_512_bits, lavapipe_prefers_more_threads, ContextOptions, ConvPath, ConvReads,
    GpuContext, HostIsa, HostVendor, RegisterTile, WeightPrecision, Winograd, WinogradAuto,
    LAVAPIPE_THREADS_ENV, LAVAPIPE_THREADS_PER_CPU, LAVAPIPE_WIDE_BITS, LAVAPIPE_WIDTH_ENV,
};
pub use image::RgbImage;
pub use model::Model;

/// What a model file says besides its weights: [`ModelMeta`](meta::ModelMeta) (input size and
/// normalization, dropout, head activations, depth range), the channel widths, the dropout
/// variants and the stored dtype.
pub mod meta {
    pub use crate::arch::VARIANTS;
    pub use crate::kernels::conv2d::DropoutMode;
    pub use crate::kernels::head::{DepthActivation, ScaleActivation};
    pub use crate::model::{DropoutSettings, ModelMeta, StoredDtype, Widths};
}

/// What `bayesdepth info` and `bayesdepth bench` report, unstable (the `diagnostics` feature):
/// the device's profile and the conv geometry chosen from it, timings and per-kernel profiles,
/// the automatic batch, the environment variables [`ContextOptions::from_env`] reads.
#[cfg(feature = "diagnostics")]
pub mod diagnostics {
    pub use crate::bayes::{
        auto_batch, KernelTime, Timing, AUTO_BATCH_BUDGET_BYTES, IMAGE_SIZES_CACHED,
        PASSES_PER_SUBMISSION,
    };
    pub use crate::gpu::{
        texture_width, ConvGeometry, DeviceProfile, ACTIVATION_TEXTURE_WIDTH, ADAPTER_ENV,
        COMPILE_THREADS_ENV, CONV_PATH_ENV, CONV_PIXELS_ENV, CONV_READS_ENV, DEVICE_BINDING_BYTES,
        PHILOX_ENV, REGISTER_TILE_ENV, WEIGHT_TEXTURE_WIDTH, WINOGRAD_ENV,
    };
    pub use crate::kernels::conv2d::{tiled_pixels, ConvLayout};
    pub use crate::model::{site_name, variant_sites, SITE_COUNT};
}
#[cfg(feature = "demo-model")]
pub use model::{DEMO_MODEL, DEMO_MODEL_NAME};
