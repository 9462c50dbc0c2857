//! The reinforcement-learning core shared by every on-policy trainer of the crate (DPPO
//! over the denoising chain in [`crate::dppo`], Gaussian PPO in [`crate::gauss_ppo`]): the
//! environment adapter ([`RlEnv`], [`run_chunk`], [`EpisodeTracker`]), the rollout buffer
//! with GAE and explained variance ([`collect`], [`Rollout`]), the critic ([`Critic`]),
//! the running reward scaler ([`RewardScaler`]), the observation normalisers
//! ([`RunningNorm`], [`ObsNorm`]) and the statistics every iteration reports
//! ([`RolloutStats`]).
//!
//! What it is not for: anything about a particular policy — how actions are sampled,
//! scored and updated lives with each trainer, which plugs into the rollout through
//! [`RolloutPolicy`].

pub mod critic;
pub mod env;
pub mod norm;
pub mod rollout;
pub mod scaler;
pub mod stats;

pub use critic::{Critic, CriticCache};
pub use env::{
    ChunkOutcome, EpisodeMark, EpisodeTracker, RewardMode, RlEnv, RlStep, StepEnd, run_chunk,
};
pub use norm::{ObsNorm, RunningNorm};
pub use rollout::{Rollout, RolloutPolicy, collect, explained_variance, gae};
pub use scaler::RewardScaler;
pub use stats::RolloutStats;

/// The seed of iteration `iteration` (0-based count of iterations done) of a run seeded
/// `seed`: every trainer draws one ChaCha8 stream per iteration from it, so a saved state
/// resumes exactly.
pub fn iteration_seed(seed: u64, iteration: u32) -> u64 {
    sim::seed::mix(seed, u64::from(iteration + 1))
}
