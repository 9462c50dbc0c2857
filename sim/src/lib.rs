//! `sim`: the zero-gravity intra-vehicular cabin the policies are trained and measured in.
//!
//! What it is for: a rapier3d world with zero gravity, a 7-DOF Panda-like arm and a
//! two-finger gripper mounted on a cabin wall, the five manipulation tasks (hatch, stow,
//! cap, panel, drawer) with their observations, shaped rewards and success predicates, a
//! parallel `VecEnv`, and the episode/dataset types that demonstrations are stored in.
//!
//! What it is not for: choosing actions (that is `expert` and `train`) or running a
//! network. It may depend on rapier3d, nalgebra and serde, and never on `expert`, `train`
//! or `tools`.
//!
//! Status: the world and tasks arrive with the sim issue; until then this crate holds only
//! the task names every other crate agrees on.

/// The command-line and file names of the five tasks, in the paper's order (I–V).
pub const TASK_NAMES: [&str; 5] = ["hatch", "stow", "cap", "panel", "drawer"];
