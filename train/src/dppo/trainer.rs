//! The DPPO fine-tuning state ([`Finetuner`]: network wiring, frozen base, trainable copy,
//! critic, optimisers, reward scaler) and one PPO iteration over it ([`Finetuner::iterate`]:
//! rollouts through [`crate::rl::collect`], GAE, the update), with the per-iteration
//! statistics and the state file. Not for how the chain is sampled or the update computed
//! (see `chain` and `update`).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::chain::ChainPolicy;
use super::config::FinetuneConfig;
use crate::diffusion::Schedule;
use crate::layers::ParamSet;
use crate::optim::AdamW;
use crate::pretrain::Windows;
use crate::rl::{
    Critic, EpisodeTracker, RewardScaler, RlEnv, RolloutStats, collect, iteration_seed,
};
use crate::sdp::Sdp;
use crate::{Error, Result};

/// Per-iteration statistics: the shared ones (iteration, episodes, success rate, return,
/// approximate KL, clip fraction, explained variance; reachable as fields through
/// `Deref`), then DPPO's own.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct IterStats {
    /// The statistics every on-policy iteration has.
    #[serde(flatten)]
    pub rl: RolloutStats,
    /// SDLI ψ used.
    pub psi: f32,
    /// Mean empirical action variance ω of the last update epoch (see
    /// [`FinetuneConfig::ent_coef`]; 0 while only the critic trains).
    pub action_variance: f64,
    /// Mean clipped PPO surrogate of the last update epoch minus its value at the rollout
    /// policy (min(rA, clip(r)A) − A, advantages normalised and discounted): positive when
    /// the updates improved the objective they optimise.
    pub surrogate_gain: f64,
    /// Wall-clock seconds spent in rollouts.
    pub rollout_s: f64,
    /// Wall-clock seconds spent in the update.
    pub update_s: f64,
    /// Actor minibatch steps the update took (fewer than update epochs × minibatches when
    /// the KL target stopped it; 0 while only the critic trains).
    pub actor_steps: usize,
}

// Callers read the shared statistics as fields of `IterStats` (`st.success_rate`), as
// they did before those moved into `RolloutStats`.
impl std::ops::Deref for IterStats {
    type Target = RolloutStats;
    fn deref(&self) -> &RolloutStats {
        &self.rl
    }
}

/// The fine-tuning state: frozen base, trainable actor, critic, optimizers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Finetuner {
    /// Network wiring (shared by base and actor).
    pub net: Sdp,
    /// Frozen pretrained weights (first K − K' steps).
    pub base: ParamSet,
    /// Trainable copy (last K' steps).
    pub actor: ParamSet,
    /// Critic wiring.
    pub critic: Critic,
    /// Critic weights.
    pub critic_params: ParamSet,
    pub(super) actor_opt: AdamW,
    pub(super) critic_opt: AdamW,
    pub(super) scaler: RewardScaler,
    /// Observation min and max (normalisation of the pretraining data).
    pub obs_range: (Vec<f32>, Vec<f32>),
    /// Action min and max.
    pub act_range: (Vec<f32>, Vec<f32>),
    /// Configuration.
    pub config: FinetuneConfig,
    /// Iterations done.
    pub iteration: u32,
    /// Whether SDLI is applied (L-SDPPO) or not (SDPPO).
    pub use_sdli: bool,
    /// Normalised demonstration windows for the BC term (not saved with the state).
    #[serde(skip)]
    pub(super) bc_data: Option<crate::pretrain::Windows>,
}

impl Finetuner {
    /// Starts fine-tuning from pretrained `net`/`params` with `n_envs` environments.
    pub fn new(
        net: Sdp,
        params: &ParamSet,
        obs_range: (Vec<f32>, Vec<f32>),
        act_range: (Vec<f32>, Vec<f32>),
        config: FinetuneConfig,
        n_envs: usize,
        use_sdli: bool,
    ) -> Result<Self> {
        config.validate()?;
        if net.config.k_finetune == 0 || net.config.k_finetune > net.config.k_steps {
            return Err(Error::Config("k_finetune must be 1..=k_steps"));
        }
        if use_sdli && net.config.sdli.is_none() {
            return Err(Error::Config(
                "L-SDPPO needs an SDLI configuration in the network",
            ));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0xC417);
        let mut critic_params = ParamSet::new();
        let critic = Critic::new(
            &mut critic_params,
            net.config.obs_dim,
            &[256, 256, 256],
            &mut rng,
        );
        Ok(Self {
            actor_opt: AdamW::new(params, 0.0),
            critic_opt: AdamW::new(&critic_params, 0.0),
            scaler: RewardScaler::new(n_envs),
            net,
            base: params.clone(),
            actor: params.clone(),
            critic,
            critic_params,
            obs_range,
            act_range,
            config,
            iteration: 0,
            use_sdli,
            bc_data: None,
        })
    }

    /// The number of environments the state was built for (its reward scaler keeps one
    /// running return per environment).
    pub fn n_envs(&self) -> usize {
        self.scaler.n_envs()
    }

    /// Demonstration windows (normalised as in pretraining) for the BC term.
    pub fn set_bc_data(&mut self, windows: Windows) {
        self.bc_data = Some(windows);
    }

    /// One PPO iteration: every env is reset from a seed derived from (seed, iteration,
    /// env), `steps_per_iter` chunk steps are rolled out (an env whose episode ends early is
    /// reset again), then the update runs. Because the rollouts depend only on the state
    /// and the iteration number, a run resumed from a saved `Finetuner` continues exactly.
    pub fn iterate<E: RlEnv>(
        &mut self,
        envs: &mut [E],
        ep_stats: &mut EpisodeTracker,
    ) -> Result<IterStats> {
        let cfg = self.config.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(iteration_seed(cfg.seed, self.iteration));
        let sched = Schedule::new(self.net.config.k_steps, 1e-3);
        let p = self.current_psi();
        let mark = ep_stats.mark();
        let t_rollout = std::time::Instant::now();
        let (ad, od) = (self.net.config.action_dim, self.net.config.obs_dim);
        let rollout = collect(
            &mut ChainPolicy::new(self, &sched, p),
            envs,
            cfg.steps_per_iter,
            ad,
            od,
            cfg.reward,
            &mut rng,
            ep_stats,
        )?;
        let (adv, ret) = rollout.advantages(
            &self.critic,
            &self.critic_params,
            &mut self.scaler,
            cfg.gamma,
            cfg.lambda,
        );
        let rollout_s = t_rollout.elapsed().as_secs_f64();
        let t_update = std::time::Instant::now();
        let stats = self.update(&rollout, &adv, &ret, &sched, p, &mut rng);
        let update_s = t_update.elapsed().as_secs_f64();
        self.iteration += 1;
        Ok(IterStats {
            rl: RolloutStats::new(
                self.iteration,
                ep_stats,
                mark,
                stats.approx_kl,
                stats.clip_frac,
                stats.explained_variance,
            ),
            psi: p,
            action_variance: stats.action_variance,
            surrogate_gain: stats.surrogate_gain,
            rollout_s,
            update_s,
            actor_steps: stats.actor_steps,
        })
    }
}

/// Magic of fine-tuning state files (format 3: the config holds `min_std`).
const FT_MAGIC: &[u8; 8] = b"LSDPFTU3";
/// Magic of the previous format, read through [`super::migrate`] (its config has no
/// `min_std`; those runs all used DPPO's 0.1).
pub(super) const FT_MAGIC_2: &[u8; 8] = b"LSDPFTU2";

impl Finetuner {
    /// Writes the whole fine-tuning state (atomically, with a CRC).
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        crate::files::save(path, FT_MAGIC, self)
    }

    /// Reads a state written by [`Finetuner::save`], or one of the previous format
    /// (LSDPFTU2, before `min_std`), whose floor is then DPPO's 0.1, the value it ran with.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let mut head = [0u8; 8];
        if let Ok(mut f) = std::fs::File::open(path) {
            use std::io::Read;
            if f.read_exact(&mut head).is_ok() && &head == FT_MAGIC_2 {
                let old: super::migrate::FinetunerV2 =
                    crate::files::load(path, FT_MAGIC_2, "fine-tuning state (format 2)")?;
                return Ok(old.into());
            }
        }
        crate::files::load(path, FT_MAGIC, "fine-tuning state")
    }
}
