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

pub mod bench;
pub mod controller;
pub mod env;
pub mod error;
pub mod grasp;
pub mod params;
pub mod record;
pub mod robot;
pub mod tasks;
pub mod vec_env;
pub mod world;

pub use env::{Env, Obs, Step, StepInfo};
pub use error::{Result, SimError};
pub use params::Params;
pub use record::{Dataset, Episode};
pub use tasks::TaskSpec;
pub use vec_env::{VecEnv, VecStep};

/// The command-line and file names of the five tasks, in the paper's order (I–V).
pub const TASK_NAMES: [&str; 5] = ["hatch", "stow", "cap", "panel", "drawer"];
