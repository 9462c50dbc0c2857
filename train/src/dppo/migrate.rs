//! Reading fine-tuning states of the previous file format (LSDPFTU2): the same fields as
//! today's [`Finetuner`] except that its config had no `min_std`. Postcard is not
//! self-describing, so the old bytes are decoded into the old layout here and converted;
//! the floor is set to DPPO's 0.1 ([`MIN_STD`]), the only one those runs could use.
//!
//! What it is for: `Finetuner::load` of an old state, so an interrupted run of that format
//! resumes instead of starting over. What it is not for: writing old states (the state
//! file is always written in the current format).

use serde::{Deserialize, Serialize};

use super::config::{FinetuneConfig, RewardMode, TrainScope};
use super::step::MIN_STD;
use super::trainer::Finetuner;
use crate::layers::ParamSet;
use crate::optim::AdamW;
use crate::rl::{Critic, RewardScaler};
use crate::sdp::Sdp;

/// A config of one layout built from one of the other: the fields both have, by name, then
/// `extra` (the fields only the target has).
macro_rules! shared_fields {
    ($c:ident, $target:ident { $($extra:tt)* }) => {
        $target {
            iterations: $c.iterations,
            steps_per_iter: $c.steps_per_iter,
            update_epochs: $c.update_epochs,
            minibatch: $c.minibatch,
            actor_lr: $c.actor_lr,
            critic_lr: $c.critic_lr,
            gamma: $c.gamma,
            lambda: $c.lambda,
            vf_coef: $c.vf_coef,
            target_kl: $c.target_kl,
            critic_warmup_iters: $c.critic_warmup_iters,
            clip_scale: $c.clip_scale,
            bc_coef: $c.bc_coef,
            bc_batch: $c.bc_batch,
            ent_coef: $c.ent_coef,
            scope: $c.scope,
            reward: $c.reward,
            seed: $c.seed,
            $($extra)*
        }
    };
}

/// The config as LSDPFTU2 wrote it: today's fields in today's order, without `min_std`.
#[derive(Serialize, Deserialize)]
pub(super) struct ConfigV2 {
    iterations: u32,
    steps_per_iter: usize,
    update_epochs: usize,
    minibatch: usize,
    actor_lr: f32,
    critic_lr: f32,
    gamma: f32,
    lambda: f32,
    vf_coef: f32,
    target_kl: f32,
    critic_warmup_iters: u32,
    clip_scale: f32,
    bc_coef: f32,
    bc_batch: usize,
    ent_coef: f32,
    scope: TrainScope,
    reward: RewardMode,
    seed: u64,
}

/// The state as LSDPFTU2 wrote it (the BC data was never saved).
#[derive(Serialize, Deserialize)]
pub(super) struct FinetunerV2 {
    net: Sdp,
    base: ParamSet,
    actor: ParamSet,
    critic: Critic,
    critic_params: ParamSet,
    actor_opt: AdamW,
    critic_opt: AdamW,
    scaler: RewardScaler,
    obs_range: (Vec<f32>, Vec<f32>),
    act_range: (Vec<f32>, Vec<f32>),
    config: ConfigV2,
    iteration: u32,
    use_sdli: bool,
}

impl From<FinetunerV2> for Finetuner {
    fn from(v: FinetunerV2) -> Self {
        let c = v.config;
        Finetuner {
            net: v.net,
            base: v.base,
            actor: v.actor,
            critic: v.critic,
            critic_params: v.critic_params,
            actor_opt: v.actor_opt,
            critic_opt: v.critic_opt,
            scaler: v.scaler,
            obs_range: v.obs_range,
            act_range: v.act_range,
            config: shared_fields!(c, FinetuneConfig { min_std: MIN_STD }),
            iteration: v.iteration,
            use_sdli: v.use_sdli,
            bc_data: None,
        }
    }
}

/// The old layout of a state, for the test that writes an LSDPFTU2 file.
#[cfg(test)]
pub(super) fn to_v2(ft: &Finetuner) -> FinetunerV2 {
    let c = ft.config.clone();
    FinetunerV2 {
        net: ft.net.clone(),
        base: ft.base.clone(),
        actor: ft.actor.clone(),
        critic: ft.critic.clone(),
        critic_params: ft.critic_params.clone(),
        actor_opt: ft.actor_opt.clone(),
        critic_opt: ft.critic_opt.clone(),
        scaler: ft.scaler.clone(),
        obs_range: ft.obs_range.clone(),
        act_range: ft.act_range.clone(),
        config: shared_fields!(c, ConfigV2 {}),
        iteration: ft.iteration,
        use_sdli: ft.use_sdli,
    }
}
