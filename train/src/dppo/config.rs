//! The hyper-parameters of DPPO fine-tuning ([`FinetuneConfig`], saved inside the state)
//! and their checks ([`FinetuneConfig::validate`]). Not the network's configuration (see
//! `sdp`) or the command line's run settings (see `tools`).

use serde::{Deserialize, Serialize};

pub use crate::rl::RewardMode;
use crate::{Error, Result};

/// Fine-tuning hyper-parameters (docs/METHOD.md §3; iteration sizes scaled to a CPU).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinetuneConfig {
    /// PPO iterations.
    pub iterations: u32,
    /// Chunk steps per environment per iteration.
    pub steps_per_iter: usize,
    /// Update epochs per iteration.
    pub update_epochs: usize,
    /// Minibatch size (denoising-step samples).
    pub minibatch: usize,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Environment discount γ (per chunk step).
    pub gamma: f32,
    /// GAE λ.
    pub lambda: f32,
    /// Value-loss coefficient.
    pub vf_coef: f32,
    /// Early-stop threshold of the approximate KL: the update ends at the first actor
    /// minibatch whose mean approximate KL (measured before its step) exceeds it. The
    /// default 1.0 is never reached in practice (per-iteration KLs here are 10⁻⁶–10⁻²).
    pub target_kl: f32,
    /// Iterations that update only the critic.
    pub critic_warmup_iters: u32,
    /// Multiplier of the clip schedule ε_i (1 = the paper's 0.001 … 0.01).
    pub clip_scale: f32,
    /// Weight c_b of the behaviour-cloning loss (paper Eq. 23): ε-MSE of the trainable copy
    /// on demonstration windows given with [`Finetuner::set_bc_data`](super::Finetuner::set_bc_data); 0 disables it.
    #[serde(default)]
    pub bc_coef: f32,
    /// Demonstration windows per BC minibatch.
    #[serde(default)]
    pub bc_batch: usize,
    /// Weight c_e of the entropy term (paper Eq. 24, L_ENT = −ω). The Gaussian step's own
    /// variance is fixed by the std floor, so ω is taken as the empirical variance of the
    /// step means μ_θ over the minibatch samples at the same denoising index (per action
    /// entry, averaged): the bonus rewards spread of the denoised actions across states and
    /// has a gradient. 0 disables it.
    #[serde(default)]
    pub ent_coef: f32,
    /// Which actor weights the PPO update moves (see [`TrainScope`]).
    #[serde(default)]
    pub scope: TrainScope,
    /// The reward PPO maximises (see [`RewardMode`]).
    #[serde(default)]
    pub reward: RewardMode,
    /// Floor of the sampling std of every fine-tuned denoising step while training, in
    /// rollouts and log-probs alike (DPPO: 0.1, [`MIN_STD`](super::MIN_STD)); evaluation
    /// and the exported blob do not use it.
    pub min_std: f32,
    /// Seed.
    pub seed: u64,
}

/// Which weights of the trainable copy PPO moves.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum TrainScope {
    /// Every layer (the paper). Through the Heaviside spikes only the surrogate gradient
    /// exists; on the CPU-default SDP its PPO steps were measured to lower the clipped
    /// surrogate they optimise (`surrogate_gain` < 0 in metrics.jsonl).
    #[default]
    All,
    /// Only the decoder, the linear read-out of the spike rates: the spike pattern of the
    /// trainable copy stays fixed, the gradient is exact and the log-probability moves
    /// smoothly with the weights. The features are computed once per iteration.
    Decoder,
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        Self {
            iterations: 50,
            steps_per_iter: 25,
            update_epochs: 10,
            minibatch: 500,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            gamma: 0.999,
            lambda: 0.95,
            vf_coef: 0.5,
            target_kl: 1.0,
            critic_warmup_iters: 2,
            clip_scale: 1.0,
            bc_coef: 0.0,
            bc_batch: 64,
            ent_coef: 0.0,
            scope: TrainScope::All,
            reward: RewardMode::Env,
            min_std: super::MIN_STD,
            seed: 0,
        }
    }
}

impl FinetuneConfig {
    /// Refuses values the trainer cannot run with: non-positive or non-finite learning
    /// rates and clip multiplier, negative or non-finite BC and entropy weights, zero
    /// update epochs or minibatch.
    pub fn validate(&self) -> Result<()> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        if !positive(self.clip_scale) {
            return Err(Error::Config("clip_scale must be a positive number"));
        }
        if !positive(self.actor_lr) {
            return Err(Error::Config("actor_lr must be a positive number"));
        }
        if !positive(self.critic_lr) {
            return Err(Error::Config("critic_lr must be a positive number"));
        }
        if !non_negative(self.ent_coef) {
            return Err(Error::Config("ent_coef must be a non-negative number"));
        }
        if !non_negative(self.bc_coef) {
            return Err(Error::Config("bc_coef must be a non-negative number"));
        }
        if !(self.min_std.is_finite() && self.min_std > 0.0 && self.min_std <= 1.0) {
            return Err(Error::Config("min_std must be in (0, 1]"));
        }
        if !positive(self.target_kl) {
            return Err(Error::Config("target_kl must be a positive number"));
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(Error::Config("gamma must be in (0, 1]"));
        }
        if !(0.0..=1.0).contains(&self.lambda) {
            return Err(Error::Config("lambda (GAE) must be in [0, 1]"));
        }
        if self.update_epochs == 0 || self.minibatch == 0 {
            return Err(Error::Config(
                "update_epochs and minibatch must be at least 1",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_valid_and_each_bad_value_is_refused_by_name() {
        FinetuneConfig::default().validate().expect("default");
        let bad = [
            (
                "clip_scale",
                FinetuneConfig {
                    clip_scale: 0.0,
                    ..Default::default()
                },
            ),
            (
                "actor_lr",
                FinetuneConfig {
                    actor_lr: f32::NAN,
                    ..Default::default()
                },
            ),
            (
                "critic_lr",
                FinetuneConfig {
                    critic_lr: -1.0,
                    ..Default::default()
                },
            ),
            (
                "ent_coef",
                FinetuneConfig {
                    ent_coef: -0.1,
                    ..Default::default()
                },
            ),
            (
                "bc_coef",
                FinetuneConfig {
                    bc_coef: f32::INFINITY,
                    ..Default::default()
                },
            ),
            (
                "min_std",
                FinetuneConfig {
                    min_std: 0.0,
                    ..Default::default()
                },
            ),
            (
                "min_std",
                FinetuneConfig {
                    min_std: f32::NAN,
                    ..Default::default()
                },
            ),
            (
                "target_kl",
                FinetuneConfig {
                    target_kl: f32::NAN,
                    ..Default::default()
                },
            ),
            (
                "target_kl",
                FinetuneConfig {
                    target_kl: 0.0,
                    ..Default::default()
                },
            ),
            (
                "gamma",
                FinetuneConfig {
                    gamma: 0.0,
                    ..Default::default()
                },
            ),
            (
                "lambda",
                FinetuneConfig {
                    lambda: f32::NAN,
                    ..Default::default()
                },
            ),
            (
                "lambda",
                FinetuneConfig {
                    lambda: 1.5,
                    ..Default::default()
                },
            ),
            (
                "minibatch",
                FinetuneConfig {
                    minibatch: 0,
                    ..Default::default()
                },
            ),
            (
                "update_epochs",
                FinetuneConfig {
                    update_epochs: 0,
                    ..Default::default()
                },
            ),
        ];
        for (name, c) in bad {
            let e = c.validate().expect_err(name).to_string();
            assert!(e.contains(name), "{name}: {e}");
        }
    }
}
