//! The one error type of the `sim` crate.
//!
//! What it is for: every fallible public call in `sim` (task lookup, stepping with a bad
//! action, reading a dataset file) returns [`SimError`] with a message that names the
//! problem. What it is not for: physics failures — a validated world never fails to step.

use std::path::PathBuf;

/// Everything that can go wrong when using the simulator.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A task name that is not one of [`crate::TASK_NAMES`].
    #[error("unknown task `{name}`; valid task names are: {}", crate::TASK_NAMES.join(", "))]
    UnknownTask {
        /// The name that was asked for.
        name: String,
    },
    /// An action with the wrong number of entries.
    #[error("action has {got} entries, the task expects {expected}")]
    ActionLength {
        /// Entries the task expects.
        expected: usize,
        /// Entries that were given.
        got: usize,
    },
    /// An action entry that is NaN or infinite.
    #[error("action entry {index} is not finite ({value})")]
    NonFiniteAction {
        /// Index of the offending entry.
        index: usize,
        /// Its value.
        value: f32,
    },
    /// `step` was called before the first `reset`.
    #[error("the environment must be reset before it is stepped")]
    NotReset,
    /// Invalid parameters (for example a zero time step).
    #[error("invalid parameter: {0}")]
    InvalidParams(String),
    /// A `VecEnv` call with a different number of actions or seeds than environments.
    #[error("got {got} {what} for {expected} environments")]
    BatchSize {
        /// What was counted ("actions", "seeds").
        what: &'static str,
        /// Number of environments.
        expected: usize,
        /// Number given.
        got: usize,
    },
    /// An episode that does not fit the dataset's task (wrong task, lengths or dims).
    #[error("invalid episode: {0}")]
    InvalidEpisode(String),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Dataset shards that do not form one complete generation run.
    #[error("cannot merge the shards: {0}")]
    Shards(String),
    /// A dataset file could not be decoded or does not match what the caller expects.
    #[error("{path}: {reason}")]
    BadDataset {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// Result alias of the `sim` crate.
pub type Result<T> = std::result::Result<T, SimError>;
