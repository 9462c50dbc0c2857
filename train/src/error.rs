//! The one error type of the `train` crate.

use std::path::PathBuf;

/// Everything that can go wrong while training, exporting or evaluating.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    Config(&'static str),
    /// The network does not fit infer-core's format.
    #[error("model does not fit the infer-core format: {0}")]
    Spec(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A file exists but its content is wrong (message names the problem).
    #[error("{path}: {reason}")]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The simulator refused something.
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// A safetensors file could not be imported (the source names the key or tensor).
    #[error("safetensors import: {0}")]
    Import(#[from] crate::import::ImportError),
    /// infer-core refused a blob or an input.
    #[error("infer-core: {0}")]
    Infer(String),
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
