//! The library's one error type, grouped by layer. Messages are lowercase, name the thing that
//! was wrong in backticks and say "expected X, got Y" where there is an expectation.

use std::path::PathBuf;

/// Everything a caller of the library cannot rule out: the device, files, weights, bad input.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    // ---- device -------------------------------------------------------------------------
    /// No adapter could be found (or the one named by `WGPU_ADAPTER_NAME` is absent).
    #[error("no gpu adapter found: {0}")]
    NoAdapter(String),
    /// The adapter refused to create a device.
    #[error("could not create a device on `{adapter}`: {reason}")]
    DeviceRequest { adapter: String, reason: String },
    /// A wgpu validation, out-of-memory or internal error, captured by an error scope.
    #[error("gpu error during {during}: {message}")]
    Gpu { during: String, message: String },
    /// Mapping a buffer for readback failed or the device was lost while waiting.
    #[error("gpu readback of `{buffer}` failed: {reason}")]
    Readback { buffer: String, reason: String },
    /// A buffer would exceed what the device can bind or allocate.
    #[error("`{what}` needs {len_bytes} bytes, more than the device's limit `{limit_name}` of {limit_bytes} bytes")]
    TooLarge {
        what: String,
        len_bytes: u64,
        limit_name: &'static str,
        limit_bytes: u64,
    },

    // ---- kernels and shapes -------------------------------------------------------------
    /// A kernel was called with tensors whose shapes do not fit together.
    #[error("shape mismatch in `{what}`: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
    /// A parameter is outside of what is supported.
    #[error("invalid {what}: {reason}")]
    Invalid { what: String, reason: String },
    /// A shader template hole was left unfilled or a value was given for no hole.
    #[error("shader template `{shader}`: {reason}")]
    Template { shader: String, reason: String },

    // ---- weight files -------------------------------------------------------------------
    /// A weight file is malformed or does not describe a supported network.
    #[error("weight file `{path}`: {reason}")]
    Weights { path: PathBuf, reason: String },
    /// A tensor in a weight file does not match the architecture.
    #[error("weight file `{path}`: tensor `{tensor}`: expected {expected}, got {got}")]
    Tensor {
        path: PathBuf,
        tensor: String,
        expected: String,
        got: String,
    },

    // ---- files --------------------------------------------------------------------------
    /// Reading or writing a file failed.
    #[error("`{path}`: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An image could not be decoded or encoded.
    #[error("image `{path}`: {reason}")]
    Image { path: PathBuf, reason: String },
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn shape(
        what: impl Into<String>,
        expected: impl std::fmt::Display,
        got: impl std::fmt::Display,
    ) -> Self {
        Error::Shape {
            what: what.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }
}
