//! The only module that talks to wgpu directly: the device context (own or borrowed), buffer
//! helpers with size checks, readback, error scopes and the pipeline cache. Everything above it
//! (kernels, graph, bayes) goes through these helpers, so that every wgpu error becomes an
//! [`Error`](crate::Error) and no default handler can panic in a user's process.

mod context;
mod handoff;
mod options;

pub(crate) use context::{is_f16, texel_rows, TexelTexture, Wait};
#[cfg(not(target_arch = "wasm32"))]
pub use context::{lavapipe_env, LavapipeSetting};
#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use context::{
    lavapipe_prefers_512_bits, lavapipe_prefers_more_threads, texture_width, ConvGeometry, ConvPath, ConvReads, DeviceProfile,
    GpuContext, HostIsa, HostVendor, RegisterTile, StorageBuffer, WeightPrecision, Winograd,
    WinogradAuto, ACTIVATION_TEXTURE_WIDTH, LAVAPIPE_THREADS_ENV, LAVAPIPE_THREADS_PER_CPU, LAVAPIPE_WIDE_BITS, LAVAPIPE_WIDTH_ENV, WEIGHT_TEXTURE_WIDTH,
};
#[cfg_attr(not(feature = "diagnostics"), allow(unused_imports))]
pub use options::{
    ContextOptions, ADAPTER_ENV, COMPILE_THREADS_ENV, CONV_PATH_ENV, CONV_PIXELS_ENV, CONV_READS_ENV,
    DEVICE_BINDING_BYTES, PHILOX_ENV, REGISTER_TILE_ENV, WINOGRAD_ENV,
};
