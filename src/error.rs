//! The library's one error type, grouped by layer. Messages are lowercase, name the thing that
//! was wrong in backticks and say "expected X, got Y" where there is an expectation.
//! [`Error::kind`] sorts the variants into what a caller can act on.

use std::path::PathBuf;

/// Everything a caller of the library cannot rule out: the device, files, weights, bad input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    // ---- device -------------------------------------------------------------------------
    /// No adapter could be found (or the one asked for is absent).
    #[error("no gpu adapter found: {0}")]
    NoAdapter(String),
    /// The adapter refused to create a device.
    #[error("could not create a device on `{adapter}`: {reason}")]
    DeviceRequest { adapter: String, reason: String },
    /// The device ran out of memory (wgpu's `OutOfMemory`, captured by an error scope). A
    /// caller can degrade: a smaller input, fewer ensemble members, another session freed.
    /// wgpu's own error is the `source()`.
    #[error("gpu out of memory during {during}")]
    OutOfMemory {
        during: String,
        #[source]
        cause: WgpuCause,
    },
    /// A wgpu validation or internal error captured by an error scope; wgpu's own error (and
    /// its chain) is the `source()`.
    #[error("gpu error during {during}")]
    Gpu {
        during: String,
        kind: GpuErrorKind,
        #[source]
        cause: WgpuCause,
    },
    /// The device was lost (its device-lost callback fired, or a wait found it gone): every
    /// later call on it fails the same way; a caller recreates the context.
    #[error("gpu device lost during {during}: {reason}")]
    DeviceLost { during: String, reason: String },
    /// A wait for the device ran past the caller's timeout. The work goes on on the device;
    /// the session that waited stays usable.
    #[error("gpu did not finish {during} within {waited:?}")]
    Timeout {
        during: String,
        waited: std::time::Duration,
    },
    /// Mapping a buffer for readback failed.
    #[error("gpu readback of `{buffer}` failed: {reason}")]
    Readback { buffer: String, reason: String },
    /// A request exceeds one of the device's limits (a binding's size, a dispatch's
    /// workgroups): `requested` and `limit` are in `unit`.
    #[error("`{what}` needs {requested} {unit}, more than the device's limit `{limit_name}` of {limit} {unit}")]
    DeviceLimit {
        what: String,
        requested: u64,
        limit: u64,
        unit: &'static str,
        limit_name: &'static str,
    },

    // ---- input --------------------------------------------------------------------------
    /// An argument is outside of what is supported; `what` names the argument.
    #[error("invalid {what}: {reason}")]
    InvalidInput { what: String, reason: String },
    /// Buffers or images whose shapes do not fit together.
    #[error("shape mismatch in `{what}`: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },

    // ---- weight files -------------------------------------------------------------------
    /// A weight file is malformed or does not describe a supported network (`reason` names
    /// the field).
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
    /// Reading a file failed. The message names the file; the cause is the error's
    /// `source()`, printed after it by a caller that prints the chain (`{:#}` with anyhow).
    #[error("reading `{path}`")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    // ---- bayesdepth itself --------------------------------------------------------------
    /// A fault of bayesdepth's own (an unfilled shader template hole, a poisoned lock, a
    /// state the code should not reach): a bug to report, not something a caller caused.
    #[error("internal error in {what}: {reason}")]
    Internal { what: String, reason: String },
    /// The caller's progress callback asked to stop ([`crate::Session::predict_with_progress`]):
    /// `done` of `of` samples had run. Nothing of the prediction is returned.
    #[error("prediction cancelled after {done} of {of} samples")]
    Cancelled { done: u32, of: u32 },
}

/// What kind of failure an [`Error`] is, for callers that act on it rather than print it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// No adapter, or the adapter would not create a device.
    NoAdapter,
    /// The device ran out of memory.
    OutOfMemory,
    /// A request exceeds a device limit ([`Error::DeviceLimit`]).
    DeviceLimit,
    /// Another device failure: validation, internal, failed readback.
    Device,
    /// The device was lost ([`Error::DeviceLost`]).
    DeviceLost,
    /// A wait ran past its timeout ([`Error::Timeout`]).
    Timeout,
    /// Bad input: an argument, an image's size or bytes.
    InvalidInput,
    /// A weight file that is malformed or does not fit the architecture.
    InvalidModel,
    /// A file could not be read.
    Io,
    /// A bug in bayesdepth.
    Internal,
    /// The caller stopped the work.
    Cancelled,
}

/// The kind of a wgpu error that was not out-of-memory.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum GpuErrorKind {
    /// wgpu's validation rejected a call.
    Validation,
    /// wgpu or the driver failed internally.
    Internal,
}

/// A wgpu error as its chain of causes, each its own message. (wgpu's error is `Send` but not
/// `Sync`; this copy keeps every level of it and is both, so [`Error`] can be shared.)
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WgpuCause {
    message: String,
    source: Option<Box<WgpuCause>>,
}

impl WgpuCause {
    /// A cause of one level.
    pub(crate) fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
            source: None,
        }
    }

    /// The chain of `e`, each level once (a level whose text its parent already repeats is
    /// skipped), each message on one line.
    pub(crate) fn of(e: &(dyn std::error::Error + 'static)) -> Self {
        let mut levels: Vec<String> = Vec::new();
        let mut next = Some(e);
        while let Some(level) = next {
            let text = one_line(&level.to_string());
            if !levels.iter().any(|l| l.contains(&text)) && !text.is_empty() {
                levels.push(text);
            }
            next = level.source();
        }
        let mut chain: Option<Box<WgpuCause>> = None;
        for message in levels.into_iter().rev() {
            chain = Some(Box::new(WgpuCause {
                message,
                source: chain,
            }));
        }
        chain.map_or_else(|| WgpuCause::new("wgpu gave no message"), |c| *c)
    }
}

impl std::fmt::Display for WgpuCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for WgpuCause {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.source
            .as_deref()
            .map(|s| s as &(dyn std::error::Error + 'static))
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// Which kind of failure this is.
    pub fn kind(&self) -> ErrorKind {
        match self {
            Error::NoAdapter(_) | Error::DeviceRequest { .. } => ErrorKind::NoAdapter,
            Error::OutOfMemory { .. } => ErrorKind::OutOfMemory,
            Error::DeviceLimit { .. } => ErrorKind::DeviceLimit,
            Error::Gpu { .. } | Error::Readback { .. } => ErrorKind::Device,
            Error::DeviceLost { .. } => ErrorKind::DeviceLost,
            Error::Timeout { .. } => ErrorKind::Timeout,
            Error::InvalidInput { .. } | Error::Shape { .. } => ErrorKind::InvalidInput,
            Error::Weights { .. } | Error::Tensor { .. } => ErrorKind::InvalidModel,
            Error::Io { .. } => ErrorKind::Io,
            Error::Internal { .. } => ErrorKind::Internal,
            Error::Cancelled { .. } => ErrorKind::Cancelled,
        }
    }

    /// A wgpu error caught while doing `during`, sorted by wgpu's own kind, its chain kept.
    pub(crate) fn from_wgpu(during: &str, e: &wgpu::Error) -> Self {
        let cause = WgpuCause::of(e);
        let during = during.to_string();
        match e {
            wgpu::Error::OutOfMemory { .. } => Error::OutOfMemory { during, cause },
            wgpu::Error::Validation { .. } => Error::Gpu {
                during,
                kind: GpuErrorKind::Validation,
                cause,
            },
            _ => Error::Gpu {
                during,
                kind: GpuErrorKind::Internal,
                cause,
            },
        }
    }

    pub(crate) fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidInput {
            what: what.into(),
            reason: reason.into(),
        }
    }

    pub(crate) fn internal(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Internal {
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

/// `text` on one line: its lines trimmed and joined by spaces.
fn one_line(text: &str) -> String {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error with a chain, as wgpu's are.
    #[derive(Debug)]
    struct Level(&'static str, Option<Box<Level>>);

    impl std::fmt::Display for Level {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }

    impl std::error::Error for Level {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            self.1.as_deref().map(|l| l as _)
        }
    }

    #[test]
    fn wgpu_causes_keep_every_level_once() {
        let e = Level(
            "Validation Error\n\nCaused by:\n  In a bind group",
            Some(Box::new(Level(
                "In a bind group",
                Some(Box::new(Level("buffer `x` is too small", None))),
            ))),
        );
        let cause = WgpuCause::of(&e);
        let levels: Vec<String> =
            std::iter::successors(Some(&cause as &dyn std::error::Error), |c| c.source())
                .map(|c| c.to_string())
                .collect();
        assert_eq!(
            levels,
            [
                "Validation Error Caused by: In a bind group",
                "buffer `x` is too small"
            ]
        );
    }

    #[test]
    fn kinds_sort_the_variants() {
        let limit = Error::DeviceLimit {
            what: "x".into(),
            requested: 2,
            limit: 1,
            unit: "bytes",
            limit_name: "max_buffer_size",
        };
        assert_eq!(limit.kind(), ErrorKind::DeviceLimit);
        assert_eq!(
            limit.to_string(),
            "`x` needs 2 bytes, more than the device's limit `max_buffer_size` of 1 bytes"
        );
        assert_eq!(
            Error::invalid("passes", "0").kind(),
            ErrorKind::InvalidInput
        );
        assert_eq!(Error::internal("a", "b").kind(), ErrorKind::Internal);
        let oom = Error::OutOfMemory {
            during: "d".into(),
            cause: WgpuCause::new("m"),
        };
        assert_eq!(oom.kind(), ErrorKind::OutOfMemory);
        // The message is this layer's; the wgpu text is the source, once.
        assert_eq!(oom.to_string(), "gpu out of memory during d");
        let source = std::error::Error::source(&oom).map(|s| s.to_string());
        assert_eq!(source.as_deref(), Some("m"));
    }
}
