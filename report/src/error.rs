//! The one error type of the `report` crate.

use std::path::PathBuf;

/// Everything that can go wrong while reading run folders or writing a report.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file or folder could not be read or written.
    #[error("{context} {}: {source}", path.display())]
    Io {
        /// What was being done ("reading", "creating").
        context: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// A run file exists but its content is wrong (the message names the problem).
    #[error("{}: {reason}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The runs folder holds no evaluated method.
    #[error("no <task>/<method>/eval.json under {} (run scripts/ablation.sh first)", runs.display())]
    NoRuns {
        /// The runs folder.
        runs: PathBuf,
    },
    /// The trainer refused something (blob pricing, file writing).
    #[error(transparent)]
    Train(#[from] train::Error),
    /// The simulator refused something (an episode file).
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// A plot could not be drawn.
    #[error("plot: {0}")]
    Plot(String),
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An I/O error on `path` while `context` ("reading", "creating").
    pub(crate) fn io(
        context: &'static str,
        path: &std::path::Path,
        source: std::io::Error,
    ) -> Self {
        Self::Io {
            context,
            path: path.to_path_buf(),
            source,
        }
    }

    /// A content error in the file at `path`.
    pub(crate) fn bad(path: &std::path::Path, reason: impl Into<String>) -> Self {
        Self::BadFile {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}
