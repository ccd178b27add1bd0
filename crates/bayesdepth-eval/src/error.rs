//! The crate's error type: files, images and arguments, plus the core's errors passed through.

use std::path::PathBuf;

/// What evaluation, ICP and the file formats cannot rule out.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading a file failed. The message names the file; the cause is the error's
    /// `source()`, printed after it by a caller that prints the chain.
    #[error("reading `{path}`")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// Writing (or renaming into) an output file failed; nothing of its set was left behind.
    #[error("writing `{path}`")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An image could not be decoded or encoded.
    #[error("image `{path}`: {reason}")]
    Image { path: PathBuf, reason: String },
    /// An argument or a file's content is outside of what is supported.
    #[error("invalid {what}: {reason}")]
    Invalid { what: String, reason: String },
    /// An error of the core runtime.
    #[error(transparent)]
    Core(#[from] bayesdepth::Error),
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
            what: what.into(),
            reason: reason.into(),
        }
    }
}
