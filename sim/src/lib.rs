//! `sim`: the zero-gravity intra-vehicular cabin the policies are trained and measured in.
//!
//! What it is for: a rapier3d world with zero gravity, a 7-DOF Panda-like arm and a
//! two-finger gripper mounted on a cabin wall, the five manipulation tasks (hatch, stow,
//! cap, panel, drawer) with their observations, shaped rewards and success predicates, a
//! parallel [`VecEnv`], and the episode/dataset types that demonstrations are stored in.
//!
//! What it is not for: choosing actions (that is `expert` and `train`) or running a
//! network. It may depend on rapier3d, nalgebra and serde, and never on `expert`, `train`
//! or `tools`.
//!
//! # The cabin
//! Cabin frame: x out of the wall the arm is mounted on, y to the left, z "up" (there is no
//! gravity; "up" only names a direction). The arm base sits at the origin with its first
//! joint axis along +x; at home the gripper is at (0.505, 0, 0.307) m pointing at the wall
//! (−x) with its fingers opening along ±y ([`robot`]). Physics: dt = 5 ms, 10 physics
//! steps per 50 ms control step (20 Hz), 2 solver iterations (12 while the robot touches a
//! graspable object), stiffer contacts than rapier's defaults and contact recycling off;
//! every number is in [`Params`] with its unit and the measurement behind it.
//!
//! # Actions and control
//! 7 numbers in [−1, 1] (clipped; NaN/inf or a wrong length is a [`SimError`]): delta
//! position × 0.05 m and world-frame delta axis-angle × 0.5 rad relative to the current
//! end-effector pose, then the gripper (−1 open … +1 close). A resolved-rate law
//! ([`controller`]) turns the target into joint velocity motors every physics step; a
//! 5 cm step is within 5 mm after 0.13 s and within about 0.1 mm after 0.5 s.
//!
//! # Tasks
//! | name | obs_dim | default steps | success |
//! |---|---|---|---|
//! | `hatch` | 23 | 300 | hinge angle > 0.3 rad (the hinge is latched until the handle turns past 0.6 rad) |
//! | `stow` | 30 | 400 | cube inside the container, released, < 1 cm/s, for 5 steps |
//! | `cap` | 34 | 400 | lid within 5 mm of the mouth axis, tilt ≤ 5°, on the rim, released, for 5 steps |
//! | `panel` | 33 | 400 | green, then red pressed past 6 mm, then the plug pulled out ≥ 3 cm |
//! | `drawer` | 30 | 600 | cube inside the drawer and the drawer closed (< 1 cm), for 5 steps |
//!
//! Every observation starts with the robot part (eef position 3, eef quaternion x, y, z, w
//! with w ≥ 0, finger openings 2) followed by the task's object features and stage flags,
//! documented in each task module. Rewards are shaped stage progress below 0.95 and
//! exactly 1 while the success predicate holds.
//!
//! # Grasping
//! Grasps come from finger contact: force-capped 15 N fingers and friction 1. On friction
//! alone a squeezed 0.2 kg block follows a 3 cm hand motion to within 1 mm (tested). For
//! long carries and clean releases a grasp-stabilising fixed joint ([`grasp`]) engages
//! after both pads have squeezed an object for 3 control steps with the gripper closing,
//! and drops the moment the gripper opens or the pinch is lost. Graspable: the free cube
//! and lid, the panel's plug, the drawer's handle. Parts much lighter than the fingers
//! make soft contacts in rapier (a 2 g plug slipped out of the grip), so every part that is
//! handled weighs tens of grams or more.
//!
//! # Determinism
//! A reset is a function of its seed (ChaCha8), stepping is bitwise reproducible in one
//! build (tested with `to_bits` and a golden hash per task), and [`VecEnv`] seeds each
//! episode of each environment from one batch seed, independent of the thread count.

pub mod bench;
pub mod controller;
pub mod env;
pub mod error;
pub mod fsio;
pub mod grasp;
pub mod params;
pub mod record;
pub mod robot;
pub mod seed;
pub mod tasks;
pub mod vec_env;
pub mod world;

pub use env::{Env, Obs, Step, StepInfo};
pub use error::{Result, SimError};
pub use params::Params;
pub use record::{Dataset, Episode};
pub use tasks::{TaskSpec, task_index};
pub use vec_env::{VecEnv, VecStep};

/// The command-line and file names of the five tasks, in the paper's order (I–V).
pub const TASK_NAMES: [&str; 5] = ["hatch", "stow", "cap", "panel", "drawer"];
