//! The interface every task expert implements.
//!
//! What it is for: one object per episode that turns observations into the same 7-D
//! action a policy produces — a phase machine choosing the target, the [`crate::mpc`] QP
//! producing the motion, and the gripper entry from the phase. An expert may read
//! documented privileged simulator state through the `&Env` it is given; the policy
//! trained on its demonstrations only ever sees the observation. What it is not for:
//! running episodes or writing files (see [`mod@crate::generate`]), nor naming the tasks:
//! construction by task name is [`crate::make_expert`], beside the experts themselves.

use rand_chacha::ChaCha8Rng;
use sim::Env;

use crate::Result;
use crate::mpc::SolveStats;

/// A scripted expert for one task.
pub trait Expert: Send + std::fmt::Debug {
    /// Starts an episode on a freshly reset `env` with first observation `obs`. `rng` is
    /// seeded per attempt: the expert draws its mode here (approach side, grasp point,
    /// timing), so demonstrations are diverse — multimodal where the task allows it.
    fn reset(&mut self, env: &Env, obs: &[f32], rng: &mut ChaCha8Rng);

    /// The clean expert action for the current state (gripper entry included). Errors are
    /// QP failures (typed, never silently used) or simulator errors.
    fn act(&mut self, env: &Env, obs: &[f32]) -> Result<[f32; 7]>;

    /// Name of the current phase (for logs and tests).
    fn phase(&self) -> &'static str;

    /// Whether the current phase is delicate (settling or releasing a free object on its
    /// seat): generation then executes the clean action, because DART noise on the hand at
    /// that moment kicks the released object away and teaches nothing the policy needs.
    fn delicate(&self) -> bool {
        false
    }

    /// Name of the mode drawn at reset (for diversity statistics).
    fn mode(&self) -> &'static str;

    /// The names of every mode the expert can draw at reset.
    fn mode_names(&self) -> &'static [&'static str];

    /// Draws only the named modes at the following resets (a dataset of fewer modes).
    /// Unrestricted, an expert draws each of its modes with equal probability.
    ///
    /// # Errors
    /// [`ExpertError::UnknownMode`](crate::ExpertError::UnknownMode) for a name the expert
    /// does not have, `Config` for an empty list.
    fn restrict_modes(&mut self, names: &[String]) -> Result<()>;

    /// Timing and status counts of the QP solves so far.
    fn qp_stats(&self) -> &SolveStats;
}
