//! `expert`: scripted experts that solve every cabin task and record demonstrations.
//!
//! What it is for: a phase machine per task that picks the current target from the
//! observation (and documented privileged sim state), a clarabel QP solved every control
//! step that turns the target into the same 7-D action a policy produces, and parallel
//! demonstration generation with DART-style noise injection.
//!
//! What it is not for: learning or network inference. It may depend on `sim`, clarabel
//! and nalgebra, and never on `train` or `tools`.
//!
//! Status: arrives with the expert issue; nothing is implemented yet.
