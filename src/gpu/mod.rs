//! The only module that talks to wgpu directly: the device context (own or borrowed), buffer
//! helpers with size checks, readback, error scopes and the pipeline cache. Everything above it
//! (kernels, graph, bayes) goes through these helpers, so that every wgpu error becomes an
//! [`Error`](crate::Error) and no default handler can panic in a user's process.

mod context;
mod handoff;

pub(crate) use context::TexelTexture;
pub use context::{
    ConvGeometry, ConvPath, DeviceProfile, GpuContext, StorageBuffer, ConvReads, CONV_PATH_ENV,
    PHILOX_ENV, CONV_READS_ENV, WEIGHT_TEXTURE_WIDTH, ACTIVATION_TEXTURE_WIDTH, texture_width,
};
