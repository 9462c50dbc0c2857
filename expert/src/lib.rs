//! `expert`: scripted experts that solve every cabin task and record demonstrations.
//!
//! What it is for: a phase machine per task that picks the current target from the
//! observation (and documented privileged sim state), a clarabel QP solved every control
//! step that turns the target into the same 7-D action a policy produces ([`mpc`]), and
//! parallel demonstration generation with DART-style noise injection.
//!
//! What it is not for: learning or network inference. It may depend on `sim`, clarabel
//! and nalgebra, and never on `train` or `tools`.

pub mod generate;
pub mod mpc;
pub mod npz;
pub mod policy;
mod tasks;

pub use generate::{GenConfig, Generated, generate};
pub use policy::Expert;
pub use tasks::make_expert;

/// Errors of the experts.
#[derive(Debug, thiserror::Error)]
pub enum ExpertError {
    /// The QP ended with a status other than `Solved`/`AlmostSolved`.
    #[error("MPC QP not solved: clarabel status {0:?}")]
    Qp(clarabel::solver::SolverStatus),
    /// A configuration value is out of range, or clarabel refused the problem data.
    #[error("expert configuration: {0}")]
    Config(&'static str),
    /// A mode name the task's expert does not have.
    #[error("unknown expert mode {mode:?}; this task's expert has: {known}")]
    UnknownMode {
        /// The name asked for.
        mode: String,
        /// The expert's modes, comma-separated.
        known: String,
    },
    /// Reading or writing a file failed (the message names the file).
    #[error("{0}")]
    Io(String),
    /// The simulator refused a step.
    #[error(transparent)]
    Sim(#[from] sim::SimError),
}

/// Result with [`ExpertError`].
pub type Result<T> = std::result::Result<T, ExpertError>;
