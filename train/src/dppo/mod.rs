//! DPPO fine-tuning of a pretrained SDP (SDPPO), optionally with SDLI (L-SDPPO): rollouts
//! over parallel environments, the denoising chain as an inner MDP whose last K' steps are
//! Gaussian policy steps of a trainable copy (the first K − K' run the frozen pretrained
//! network), GAE over environment chunk steps, and clipped PPO updates per denoising step
//! with the value loss of a critic.
//!
//! Sampling during training uses std max(σ_t, σ_min) at every step, σ_min =
//! [`FinetuneConfig::min_std`] (DPPO's 0.1 by default here; `lsdppo finetune` uses 0.03; the floor keeps the
//! final step stochastic for exploration); evaluation uses the exported blob's own σ_t
//! (floor 1e-3, no noise after the last step). Advantages are normalised per minibatch
//! and weighted by 0.99^(K'−i−1) for denoising index i; the clip range is ε_i. An update
//! stops early when the approximate KL exceeds `target_kl`. ψ of SDLI warms up over
//! `warmup_iters` PPO iterations.
//!
//! Layout: `config` (hyper-parameters and their checks), `step` (the numbers of one
//! Gaussian denoising step), `chain` (sampling the chain in the rollouts), `update` (the
//! PPO update and its [`UpdateStats`]), `terms` (BC and entropy terms), `sdli` (SDLI
//! adaptation), `trainer` (the state, one iteration, the state file), `average` (the
//! running average of the actor weights kept beside a run), `probe` (does a step along
//! the gradient do what the gradient promises, on these rollouts and on fresh ones). Not for the
//! environments, the rollout buffer, the critic or the reward scaler, which are shared
//! with Gaussian PPO in [`crate::rl`].

pub mod average;
mod chain;
pub mod config;
mod migrate;
pub mod probe;
mod sdli;
pub mod step;
mod terms;
mod trainer;
mod update;

pub use average::ActorAverage;
pub use chain::ChainRecord;
pub use config::{FinetuneConfig, RewardMode, TrainScope};
pub use probe::{CrossSpread, GradientSpread, ProbeConfig, ProbeGroup, ProbePoint, ProbeReport};
pub use step::{
    LOGPROB_CLAMP, MIN_STD, clip_eps, denoising_discount, gaussian_logprob,
    gaussian_logprob_grad_mu, psi, step_deps, step_mean, train_std,
};
pub use trainer::{Finetuner, IterStats};
pub use update::UpdateStats;

// The shared pieces kept reachable under their former `dppo::` paths.
pub use crate::rl::{Critic, CriticCache, RewardScaler, StepEnd, gae};

#[cfg(test)]
mod tests;
