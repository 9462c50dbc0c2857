//! DPPO fine-tuning of a pretrained SDP (SDPPO), optionally with SDLI (L-SDPPO): rollouts
//! over parallel environments, the denoising chain as an inner MDP whose last K' steps are
//! Gaussian policy steps of a trainable copy (the first K − K' run the frozen pretrained
//! network), GAE over environment chunk steps, and clipped PPO updates per denoising step
//! with the value loss of a critic.
//!
//! Sampling during training uses std max(σ_t, 0.1) at every step (the floor keeps the
//! final step stochastic for exploration); evaluation uses the exported blob's own σ_t
//! (floor 1e-3, no noise after the last step). Advantages are normalised per minibatch
//! and weighted by 0.99^(K'−i−1) for denoising index i; the clip range is ε_i. An update
//! stops early when the approximate KL exceeds `target_kl`. ψ of SDLI warms up over
//! `warmup_iters` PPO iterations. Not for the environments (anything implementing
//! [`RlEnv`]).

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::diffusion::{Schedule, standard_normal};
use crate::dppo::{
    Critic, RewardScaler, StepEnd, clip_eps, denoising_discount, gae, gaussian_logprob,
    gaussian_logprob_grad_mu, psi, train_std,
};
use crate::export::{from_unit, to_unit};
use crate::layers::{Mat, ParamSet};
use crate::optim::AdamW;
use crate::sdp::Sdp;
use crate::{Error, Result};

/// One step of an environment as fine-tuning sees it.
#[derive(Debug, Clone)]
pub struct RlStep {
    /// Raw observation after the step.
    pub obs: Vec<f32>,
    /// Reward.
    pub reward: f32,
    /// Success predicate.
    pub success: bool,
    /// True terminal.
    pub terminated: bool,
    /// Time limit reached.
    pub truncated: bool,
}

/// An environment fine-tuning can drive.
pub trait RlEnv: Send {
    /// Starts an episode.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// One control step.
    fn step(&mut self, action: &[f32]) -> Result<RlStep>;
}

impl RlEnv for sim::Env {
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        sim::Env::reset(self, seed)
    }
    fn step(&mut self, action: &[f32]) -> Result<RlStep> {
        let s = sim::Env::step(self, action)?;
        Ok(RlStep {
            obs: s.obs,
            reward: s.reward,
            success: s.success,
            terminated: s.terminated,
            truncated: s.truncated,
        })
    }
}

/// Fine-tuning hyper-parameters (NOTES.md; iteration sizes scaled to a CPU).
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
    /// Early-stop threshold of the approximate KL.
    pub target_kl: f32,
    /// Iterations that update only the critic.
    pub critic_warmup_iters: u32,
    /// Multiplier of the clip schedule ε_i (1 = the paper's 0.001 … 0.01).
    pub clip_scale: f32,
    /// Weight c_b of the behaviour-cloning loss (paper Eq. 23): ε-MSE of the trainable copy
    /// on demonstration windows given with [`Finetuner::set_bc_data`]; 0 disables it.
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
    /// Seed.
    pub seed: u64,
}

/// The reward of the fine-tuning rollouts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum RewardMode {
    /// The environment's staged reward (< 1 per step, exactly 1 on success steps).
    #[default]
    Env,
    /// 1 on every step the task's success predicate holds, 0 otherwise (the sparse reward
    /// DPPO fine-tunes with); the return then counts the steps spent in success.
    Success,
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
            seed: 0,
        }
    }
}

/// Per-iteration statistics.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct IterStats {
    /// Iteration index (1-based).
    pub iteration: u32,
    /// Episodes that ended in the rollouts.
    pub episodes: usize,
    /// Fraction of ended episodes that succeeded.
    pub success_rate: f64,
    /// Mean return of ended episodes (raw rewards).
    pub avg_return: f64,
    /// Mean approximate KL of the last update epoch.
    pub approx_kl: f64,
    /// Fraction of clipped ratios.
    pub clip_frac: f64,
    /// Explained variance of the critic on the returns.
    pub explained_variance: f64,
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
    actor_opt: AdamW,
    critic_opt: AdamW,
    scaler: RewardScaler,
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
    bc_data: Option<crate::pretrain::Windows>,
}

/// (chunk reward, how it ended, last observation, success seen).
pub(crate) type ChunkOutcome = (f32, StepEnd, Vec<f32>, bool);

/// Executes one action chunk (`acts`, `ad` values per step) open-loop until it ends or the
/// episode does; the chunk reward is summed under `reward`.
pub(crate) fn run_chunk<E: RlEnv>(
    env: &mut E,
    acts: &[f32],
    ad: usize,
    reward: RewardMode,
) -> Result<ChunkOutcome> {
    let (mut r, mut end, mut last, mut success) = (0.0, StepEnd::Running, Vec::new(), false);
    for a in acts.chunks(ad.max(1)) {
        let st = env.step(a)?;
        r += match reward {
            RewardMode::Env => st.reward,
            RewardMode::Success => f32::from(u8::from(st.success)),
        };
        success |= st.success;
        last = st.obs;
        if st.terminated {
            end = StepEnd::Terminated;
            break;
        }
        if st.truncated {
            end = StepEnd::Truncated;
            break;
        }
    }
    Ok((r, end, last, success))
}

/// One recorded chunk step of one environment.
struct Sample {
    obs: Vec<f32>,
    chain: Vec<Vec<f32>>,
    logp: Vec<f32>,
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
    pub fn set_bc_data(&mut self, windows: crate::pretrain::Windows) {
        self.bc_data = Some(windows);
    }

    /// SDLI adaptation before PPO (a choice of ours, not in the paper): `epochs` epochs of
    /// the pretraining ε-MSE on the BC demonstration windows with the gate at full strength
    /// ψ_max, every layer trained (a fresh AdamW at constant `lr`, batches of `batch`, seed
    /// from the configuration), then the frozen base takes the adapted weights too, so the
    /// whole chain starts from a network that has seen gated input. Measured reason: the
    /// pretrained SDP (constant input current, as the paper pretrains) lost all success at
    /// ψ = 0.2 (cap 0.62 → 0.00 on validation), and PPO can only move the decoder reliably.
    /// Calls `on_epoch(epoch, mean loss)`; returns the mean loss per epoch.
    pub fn adapt_sdli(
        &mut self,
        epochs: usize,
        lr: f32,
        batch: usize,
        on_epoch: &mut dyn FnMut(usize, f32),
    ) -> Result<Vec<f32>> {
        let Some(c) = self.net.config.sdli.filter(|_| self.use_sdli) else {
            return Err(Error::Config("SDLI adaptation needs an L-SDPPO state"));
        };
        let Some(w) = self.bc_data.as_ref().filter(|w| !w.is_empty()) else {
            return Err(Error::Config(
                "SDLI adaptation needs demonstration windows (set_bc_data)",
            ));
        };
        if batch == 0 || !(lr.is_finite() && lr > 0.0) {
            return Err(Error::Config("SDLI adaptation needs batch ≥ 1 and lr > 0"));
        }
        let sched = Schedule::new(self.net.config.k_steps, 1e-3);
        let mut opt = AdamW::new(&self.actor, 0.0);
        let mut losses = Vec::with_capacity(epochs);
        for e in 0..epochs {
            let mut rng = ChaCha8Rng::seed_from_u64(
                self.config.seed ^ 0x5D11 ^ (e as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let mut order: Vec<usize> = (0..w.len()).collect();
            order.shuffle(&mut rng);
            let (mut sum, mut n) = (0.0f64, 0usize);
            for idx in order.chunks(batch) {
                let (loss, grads) = crate::pretrain::denoise_batch_grads(
                    &self.net,
                    &self.actor,
                    w,
                    idx,
                    &sched,
                    c.psi_max,
                    2,
                    &mut rng,
                );
                if !loss.is_finite() {
                    return Err(Error::Config("SDLI adaptation loss became non-finite"));
                }
                opt.step(&mut self.actor, &grads, lr);
                sum += f64::from(loss);
                n += 1;
            }
            let mean = (sum / n.max(1) as f64) as f32;
            losses.push(mean);
            on_epoch(e + 1, mean);
        }
        self.base = self.actor.clone();
        Ok(losses)
    }

    /// Adds c_b times the gradient of the ε-MSE on a random demonstration minibatch.
    fn bc_grads(&self, sched: &Schedule, p: f32, rng: &mut ChaCha8Rng, grads: &mut [Mat]) {
        let (Some(w), c) = (&self.bc_data, self.config.bc_coef) else {
            return;
        };
        if c <= 0.0 || w.is_empty() {
            return;
        }
        let b = self.config.bc_batch.max(1);
        let idx: Vec<usize> = (0..b).map(|_| rng.random_range(0..w.len())).collect();
        let x0 = Mat::from_fn(w.actions.nrows(), b, |i, j| w.actions[(i, idx[j])]);
        let s = Mat::from_fn(w.obs.nrows(), b, |i, j| w.obs[(i, idx[j])]);
        let t: Vec<usize> = (0..b)
            .map(|_| rng.random_range(0..self.net.config.k_steps))
            .collect();
        let eps = Mat::from_fn(x0.nrows(), b, |_, _| standard_normal(rng));
        let xt = sched.q_sample(&x0, &t, &eps);
        let (pred, cache) = self.net.forward(&self.actor, &xt, &t, &s, p);
        let (_, d) = crate::layers::mse(&pred, &eps);
        self.net.backward(&self.actor, grads, &cache, &(d * c));
    }

    fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        obs.iter()
            .zip(self.obs_range.0.iter().zip(&self.obs_range.1))
            .map(|(&x, (&lo, &hi))| to_unit(x, lo, hi))
            .collect()
    }

    fn current_psi(&self) -> f32 {
        match (self.use_sdli, self.net.config.sdli) {
            (true, Some(c)) => psi(self.iteration, c.psi_max, c.warmup_iters),
            _ => 0.0,
        }
    }

    /// Samples the chain for normalised states (obs × B): returns per column the recorded
    /// fine-tuned chain (K'+1 states) and the log-probs of its K' steps.
    fn sample_chain(
        &self,
        sched: &Schedule,
        s: &Mat,
        rng: &mut ChaCha8Rng,
        p: f32,
    ) -> (Vec<Vec<Vec<f32>>>, Vec<Vec<f32>>) {
        let (k, kf) = (self.net.config.k_steps, self.net.config.k_finetune);
        let (a, b) = (self.net.config.chunk_len(), s.ncols());
        let mut x = Mat::from_fn(a, b, |_, _| standard_normal(rng));
        let mut chains = vec![Vec::with_capacity(kf + 1); b];
        let mut logps = vec![Vec::with_capacity(kf); b];
        for t in (0..k).rev() {
            let fine = t < kf;
            if t + 1 == kf {
                for (j, c) in chains.iter_mut().enumerate() {
                    c.push(x.column(j).iter().copied().collect());
                }
            }
            let params = if fine { &self.actor } else { &self.base };
            let (eps, _) = self.net.forward(params, &x, &vec![t; b], s, p);
            let [c0, c1, m0, m1, sd] = sched.rows[t];
            let std = train_std(sd);
            for j in 0..b {
                let mu: Vec<f32> = (0..a)
                    .map(|i| {
                        m0 * (c0 * x[(i, j)] - c1 * eps[(i, j)]).clamp(-1.0, 1.0) + m1 * x[(i, j)]
                    })
                    .collect();
                let next: Vec<f32> = mu
                    .iter()
                    .map(|m| m + std * standard_normal(rng).clamp(-3.0, 3.0))
                    .collect();
                if fine {
                    logps[j].push(gaussian_logprob(&next, &mu, std));
                    chains[j].push(next.clone());
                }
                for i in 0..a {
                    x[(i, j)] = next[i];
                }
            }
        }
        (chains, logps)
    }

    fn to_actions(&self, x0: &[f32]) -> Vec<f32> {
        let ad = self.net.config.action_dim;
        x0.iter()
            .enumerate()
            .map(|(i, v)| from_unit(*v, self.act_range.0[i % ad], self.act_range.1[i % ad]))
            .collect()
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
        let mut rng = ChaCha8Rng::seed_from_u64(
            cfg.seed ^ u64::from(self.iteration + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        let mut obs: Vec<Vec<f32>> = envs
            .iter_mut()
            .map(|e| e.reset(rng.random::<u64>()))
            .collect();
        ep_stats.restart();
        let sched = Schedule::new(self.net.config.k_steps, 1e-3);
        let p = self.current_psi();
        let n = envs.len();
        let mut samples: Vec<Sample> = Vec::new();
        let mut rewards: Vec<Vec<f32>> = vec![Vec::new(); n];
        let mut ends: Vec<Vec<StepEnd>> = vec![Vec::new(); n];
        let mut finals: Vec<Vec<Option<Vec<f32>>>> = vec![Vec::new(); n];
        let (ended_before, succ_before, ret_before) =
            (ep_stats.ended, ep_stats.successes, ep_stats.return_sum);
        let t_rollout = std::time::Instant::now();
        for _ in 0..cfg.steps_per_iter {
            let norm: Vec<Vec<f32>> = obs.iter().map(|o| self.normalize(o)).collect();
            let s = Mat::from_fn(self.net.config.obs_dim, n, |i, j| norm[j][i]);
            let (chains, logps) = self.sample_chain(&sched, &s, &mut rng, p);
            let actions: Vec<Vec<f32>> = chains
                .iter()
                .map(|c| self.to_actions(c.last().map_or(&[][..], |v| v)))
                .collect();
            let ad = self.net.config.action_dim;
            let results: Vec<Result<ChunkOutcome>> = envs
                .par_iter_mut()
                .zip(actions.par_iter())
                .map(|(env, acts)| run_chunk(env, acts, ad, cfg.reward))
                .collect();
            for (j, res) in results.into_iter().enumerate() {
                let (r, end, last, success) = res?;
                samples.push(Sample {
                    obs: norm[j].clone(),
                    chain: chains[j].clone(),
                    logp: logps[j].clone(),
                });
                rewards[j].push(r);
                ends[j].push(end);
                ep_stats.add_step(j, r, success);
                if end == StepEnd::Running {
                    finals[j].push(None);
                    obs[j] = last;
                } else {
                    finals[j].push(Some(self.normalize(&last)));
                    ep_stats.end_episode(j);
                    let seed = rng.random::<u64>();
                    obs[j] = envs[j].reset(seed);
                }
            }
        }
        // Values, scaled rewards, GAE per environment.
        let value_of = |states: &[Vec<f32>]| -> Vec<f32> {
            if states.is_empty() {
                return Vec::new();
            }
            let m = Mat::from_fn(self.net.config.obs_dim, states.len(), |i, j| states[j][i]);
            self.critic
                .forward(&self.critic_params, &m)
                .0
                .iter()
                .copied()
                .collect()
        };
        let mut adv_all = vec![0.0f32; samples.len()];
        let mut ret_all = vec![0.0f32; samples.len()];
        let steps = cfg.steps_per_iter;
        for j in 0..n {
            let idx: Vec<usize> = (0..steps).map(|k| k * n + j).collect();
            let states: Vec<Vec<f32>> = idx.iter().map(|&i| samples[i].obs.clone()).collect();
            let values = value_of(&states);
            let fin: Vec<Vec<f32>> = finals[j]
                .iter()
                .map(|f| {
                    f.clone()
                        .unwrap_or_else(|| vec![0.0; self.net.config.obs_dim])
                })
                .collect();
            let fvals = value_of(&fin);
            let next_v = value_of(&[self.normalize(&obs[j])])[0];
            let dones: Vec<bool> = ends[j].iter().map(|e| *e != StepEnd::Running).collect();
            let mut scaled = Vec::with_capacity(steps);
            for (k, r) in rewards[j].iter().enumerate() {
                scaled.push(self.scaler.scale_one(j, *r, dones[k]));
            }
            let (adv, ret) = gae(
                &scaled, &values, &ends[j], &fvals, next_v, cfg.gamma, cfg.lambda,
            );
            for (k, &i) in idx.iter().enumerate() {
                adv_all[i] = adv[k];
                ret_all[i] = ret[k];
            }
        }
        let rollout_s = t_rollout.elapsed().as_secs_f64();
        let t_update = std::time::Instant::now();
        let stats = self.update(&samples, &adv_all, &ret_all, &sched, p, &mut rng);
        let update_s = t_update.elapsed().as_secs_f64();
        self.iteration += 1;
        let ended = ep_stats.ended - ended_before;
        Ok(IterStats {
            iteration: self.iteration,
            episodes: ended,
            success_rate: if ended > 0 {
                (ep_stats.successes - succ_before) as f64 / ended as f64
            } else {
                0.0
            },
            avg_return: if ended > 0 {
                (ep_stats.return_sum - ret_before) / ended as f64
            } else {
                0.0
            },
            approx_kl: stats.0,
            clip_frac: stats.1,
            explained_variance: stats.2,
            psi: p,
            action_variance: stats.3,
            surrogate_gain: stats.4,
            rollout_s,
            update_s,
        })
    }

    /// PPO epochs over (sample, denoising index) pairs; returns (approx KL, clip fraction,
    /// explained variance, mean empirical action variance ω, surrogate gain).
    fn update(
        &mut self,
        samples: &[Sample],
        adv: &[f32],
        ret: &[f32],
        sched: &Schedule,
        p: f32,
        rng: &mut ChaCha8Rng,
    ) -> (f64, f64, f64, f64, f64) {
        let cfg = self.config.clone();
        let kf = self.net.config.k_finetune;
        let od = self.net.config.obs_dim;
        let mut pairs: Vec<(usize, usize)> = (0..samples.len())
            .flat_map(|j| (0..kf).map(move |i| (j, i)))
            .collect();
        let train_actor = self.iteration >= cfg.critic_warmup_iters;
        let a = self.net.config.chunk_len();
        // Decoder scope: the spike-rate features of every (sample, step) pair, once.
        let feats = (train_actor && cfg.scope == TrainScope::Decoder).then(|| {
            let mut f = Mat::zeros(self.net.config.hidden, pairs.len());
            for (k, mb) in pairs.chunks(cfg.minibatch.max(1)).enumerate() {
                let b = mb.len();
                let s = Mat::from_fn(od, b, |i, c| samples[mb[c].0].obs[i]);
                let t: Vec<usize> = mb.iter().map(|&(_, i)| kf - 1 - i).collect();
                let x = Mat::from_fn(a, b, |r, c| samples[mb[c].0].chain[mb[c].1][r]);
                let (_, cache) = self.net.forward(&self.actor, &x, &t, &s, p);
                let start = k * cfg.minibatch.max(1);
                f.columns_mut(start, b).copy_from(cache.features());
            }
            f
        });
        let feat_col = |(j, i): (usize, usize)| j * kf + i;
        let n_mb = pairs.len().div_ceil(cfg.minibatch.max(1)).max(1);
        let mut states: Vec<usize> = (0..samples.len()).collect();
        let critic_mb = samples.len().div_ceil(n_mb).max(1);
        let (mut kl_last, mut clip_last, mut omega_last) = (0.0f64, 0.0f64, 0.0f64);
        let mut gain_last = 0.0f64;
        for _ in 0..cfg.update_epochs {
            // Critic: as many steps as actor minibatches, over the distinct states.
            states.shuffle(rng);
            for mb in states.chunks(critic_mb) {
                let b = mb.len();
                let s = Mat::from_fn(od, b, |i, c| samples[mb[c]].obs[i]);
                let (v, vcache) = self.critic.forward(&self.critic_params, &s);
                let dv = Mat::from_fn(1, b, |_, c| {
                    cfg.vf_coef * (v[(0, c)] - ret[mb[c]]) / b as f32
                });
                let mut cg = self.critic_params.zeros_like();
                self.critic
                    .backward(&self.critic_params, &mut cg, &vcache, &dv);
                self.critic_opt
                    .step(&mut self.critic_params, &cg, cfg.critic_lr);
            }
            if !train_actor {
                continue;
            }
            pairs.shuffle(rng);
            let (mut kl_sum, mut clip_sum, mut count) = (0.0f64, 0.0f64, 0usize);
            let mut gain_sum = 0.0f64;
            let (mut omega_sum, mut omega_n) = (0.0f64, 0usize);
            for mb in pairs.chunks(cfg.minibatch.max(1)) {
                let b = mb.len();
                // Actor: one forward over the minibatch with per-column steps (or the
                // decoder alone over the cached features).
                let t: Vec<usize> = mb.iter().map(|&(_, i)| kf - 1 - i).collect();
                let x = Mat::from_fn(a, b, |r, c| samples[mb[c].0].chain[mb[c].1][r]);
                let (eps, cache, fmb) = match &feats {
                    Some(f) => {
                        let fmb = Mat::from_fn(f.nrows(), b, |r, c| f[(r, feat_col(mb[c]))]);
                        (
                            self.net.decoder().forward(&self.actor, &fmb),
                            None,
                            Some(fmb),
                        )
                    }
                    None => {
                        let s = Mat::from_fn(od, b, |i, c| samples[mb[c].0].obs[i]);
                        let (eps, cache) = self.net.forward(&self.actor, &x, &t, &s, p);
                        (eps, Some(cache), None)
                    }
                };
                let advs: Vec<f32> = mb.iter().map(|&(j, _)| adv[j]).collect();
                let mean = advs.iter().sum::<f32>() / b as f32;
                let std = (advs.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / b as f32)
                    .sqrt()
                    .max(1e-8);
                // Step means μ_θ of every column (pre-clip values kept for the gradient).
                let (mut pres, mut mus) = (Vec::with_capacity(b), Vec::with_capacity(b));
                for c in 0..b {
                    let [c0, c1, m0, m1, _] = sched.rows[t[c]];
                    let pre: Vec<f32> = (0..a).map(|r| c0 * x[(r, c)] - c1 * eps[(r, c)]).collect();
                    let mu: Vec<f32> = (0..a)
                        .map(|r| m0 * pre[r].clamp(-1.0, 1.0) + m1 * x[(r, c)])
                        .collect();
                    pres.push(pre);
                    mus.push(mu);
                }
                // dL/dμ per column: the clipped PPO term, then the entropy term.
                let mut dmu = vec![vec![0.0f32; a]; b];
                for (c, &(j, i)) in mb.iter().enumerate() {
                    let stdv = train_std(sched.rows[t[c]][4]);
                    let mu = &mus[c];
                    let target = &samples[j].chain[i + 1];
                    let new = gaussian_logprob(target, mu, stdv);
                    let ratio = (new - samples[j].logp[i]).exp();
                    kl_sum += f64::from((ratio - 1.0) - (new - samples[j].logp[i]));
                    let eps_i = clip_eps(i, kf) * cfg.clip_scale;
                    let adv_n = (advs[c] - mean) / std * denoising_discount(i, kf);
                    let clipped =
                        (ratio - 1.0).abs() > eps_i && (ratio - 1.0).signum() == adv_n.signum();
                    // The clipped surrogate relative to the rollout policy (0 at ratio 1).
                    gain_sum += f64::from(
                        (ratio * adv_n).min(ratio.clamp(1.0 - eps_i, 1.0 + eps_i) * adv_n) - adv_n,
                    );
                    clip_sum += f64::from(u8::from((ratio - 1.0).abs() > eps_i));
                    count += 1;
                    if clipped {
                        continue; // the clipped branch of the PPO min has zero gradient
                    }
                    // L = −adv·ratio/B; dL/dlogp = −adv·ratio/B.
                    let dl = -adv_n * ratio / b as f32;
                    let gmu = gaussian_logprob_grad_mu(target, mu, stdv);
                    for r in 0..a {
                        dmu[c][r] = dl * gmu[r];
                    }
                }
                let (omega, n_omega) = entropy_term(&mus, &t, cfg.ent_coef, &mut dmu);
                omega_sum += omega;
                omega_n += n_omega;
                // dμ/dε̂ = −m0·c1 where the x0 prediction was not clipped.
                let mut deps = Mat::zeros(a, b);
                for c in 0..b {
                    let [_, c1, m0, _, _] = sched.rows[t[c]];
                    for r in 0..a {
                        if pres[c][r].abs() < 1.0 {
                            deps[(r, c)] = dmu[c][r] * (-m0 * c1);
                        }
                    }
                }
                let mut ag = self.actor.zeros_like();
                match (&cache, &fmb) {
                    (Some(cache), _) => self.net.backward(&self.actor, &mut ag, cache, &deps),
                    (None, Some(f)) => {
                        let _ = self.net.decoder().backward(&self.actor, &mut ag, f, &deps);
                    }
                    (None, None) => {}
                }
                self.bc_grads(sched, p, rng, &mut ag);
                if cfg.scope == TrainScope::Decoder {
                    let keep = [self.net.decoder().w, self.net.decoder().b];
                    for (k, g) in ag.iter_mut().enumerate() {
                        if !keep.contains(&k) {
                            g.fill(0.0);
                        }
                    }
                }
                self.actor_opt.step(&mut self.actor, &ag, cfg.actor_lr);
            }
            kl_last = kl_sum / count.max(1) as f64;
            clip_last = clip_sum / count.max(1) as f64;
            omega_last = omega_sum / omega_n.max(1) as f64;
            gain_last = gain_sum / count.max(1) as f64;
            if train_actor && kl_last > f64::from(cfg.target_kl) {
                break;
            }
        }
        let s = Mat::from_fn(od, samples.len(), |i, c| samples[c].obs[i]);
        let v = self.critic.forward(&self.critic_params, &s).0;
        let mean_r = ret.iter().map(|&r| f64::from(r)).sum::<f64>() / ret.len().max(1) as f64;
        let var_r = ret
            .iter()
            .map(|&r| (f64::from(r) - mean_r).powi(2))
            .sum::<f64>()
            / ret.len().max(1) as f64;
        let var_e = ret
            .iter()
            .zip(v.iter())
            .map(|(&r, &vv)| (f64::from(r - vv)).powi(2))
            .sum::<f64>()
            / ret.len().max(1) as f64;
        (
            kl_last,
            clip_last,
            if var_r > 0.0 {
                1.0 - var_e / var_r
            } else {
                0.0
            },
            omega_last,
            gain_last,
        )
    }
}

/// The entropy term of paper Eq. 24 on one minibatch: ω_c = (1/A)·Σ_r (μ_rc − μ̄_r,g)² where
/// g groups the columns of the same denoising step `t` (their empirical action variance),
/// and L = −(c_e/B)·Σ_c ω_c. Adds dL/dμ to `dmu` (when `coef` > 0) and returns (Σ_c ω_c,
/// columns). The group mean's own derivative sums to zero over the group, so it drops out.
fn entropy_term(mus: &[Vec<f32>], t: &[usize], coef: f32, dmu: &mut [Vec<f32>]) -> (f64, usize) {
    let b = mus.len();
    let a = mus.first().map_or(0, Vec::len);
    if b == 0 || a == 0 {
        return (0.0, 0);
    }
    let mut groups: std::collections::BTreeMap<usize, (Vec<f32>, usize)> = Default::default();
    for (mu, &k) in mus.iter().zip(t) {
        let g = groups.entry(k).or_insert_with(|| (vec![0.0; a], 0));
        for (s, v) in g.0.iter_mut().zip(mu) {
            *s += v;
        }
        g.1 += 1;
    }
    for g in groups.values_mut() {
        let n = g.1 as f32;
        g.0.iter_mut().for_each(|s| *s /= n);
    }
    let mut total = 0.0f64;
    for (c, (mu, k)) in mus.iter().zip(t).enumerate() {
        let mean = &groups[k].0;
        let mut w = 0.0f32;
        for r in 0..a {
            let d = mu[r] - mean[r];
            w += d * d / a as f32;
            if coef > 0.0 {
                dmu[c][r] -= coef * 2.0 * d / (a as f32 * b as f32);
            }
        }
        total += f64::from(w);
    }
    (total, b)
}

/// Magic of fine-tuning state files.
const FT_MAGIC: &[u8; 8] = b"LSDPFTU2";

impl Finetuner {
    /// Writes the whole fine-tuning state (atomically, with a CRC).
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        crate::files::save(path, FT_MAGIC, self)
    }

    /// Reads a state written by [`Finetuner::save`].
    pub fn load(path: &std::path::Path) -> Result<Self> {
        crate::files::load(path, FT_MAGIC, "fine-tuning state")
    }
}

/// Running episode statistics over the rollouts.
#[derive(Debug, Clone, Default)]
pub struct EpisodeTracker {
    ret: Vec<f64>,
    succ: Vec<bool>,
    /// Episodes ended so far.
    pub ended: usize,
    /// Of which succeeded.
    pub successes: usize,
    /// Sum of their returns.
    pub return_sum: f64,
}

impl EpisodeTracker {
    /// A tracker for `n` environments.
    pub fn new(n: usize) -> Self {
        Self {
            ret: vec![0.0; n],
            succ: vec![false; n],
            ..Default::default()
        }
    }
    /// Forgets partial episodes (all envs were just reset).
    pub(crate) fn restart(&mut self) {
        self.ret.iter_mut().for_each(|r| *r = 0.0);
        self.succ.iter_mut().for_each(|s| *s = false);
    }

    pub(crate) fn add_step(&mut self, j: usize, r: f32, success: bool) {
        self.ret[j] += f64::from(r);
        self.succ[j] |= success;
    }
    pub(crate) fn end_episode(&mut self, j: usize) {
        self.ended += 1;
        self.successes += usize::from(self.succ[j]);
        self.return_sum += self.ret[j];
        self.ret[j] = 0.0;
        self.succ[j] = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sdp::SdpConfig;

    /// A reach bandit: the first two action entries should hit a fixed point; reward
    /// 1 − ‖a − c‖ per step, episodes of 8 steps cut by the time limit.
    struct Reach {
        t: usize,
    }

    impl RlEnv for Reach {
        fn reset(&mut self, _seed: u64) -> Vec<f32> {
            self.t = 0;
            vec![0.1, -0.1, 0.2, 0.0]
        }
        fn step(&mut self, a: &[f32]) -> Result<RlStep> {
            self.t += 1;
            let d = ((a[0] - 0.6).powi(2) + (a[1] + 0.4).powi(2)).sqrt();
            Ok(RlStep {
                obs: vec![0.1, -0.1, 0.2, 0.0],
                reward: 1.0 - d,
                success: d < 0.1,
                terminated: false,
                truncated: self.t >= 8,
            })
        }
    }

    /// A small SDP for the reach task (obs 4, action 2, K = K' = 4, chunk of 4 steps).
    fn reach_net(hidden: usize, cond_hidden: usize, seed: u64) -> (Sdp, ParamSet) {
        let mut c = SdpConfig::cpu_default(4, 2);
        (c.hidden, c.cond_hidden, c.k_steps, c.k_finetune, c.horizon) =
            (hidden, cond_hidden, 4, 4, 4);
        let mut ps = ParamSet::new();
        let net = Sdp::new(c, &mut ps, seed);
        (net, ps)
    }

    #[test]
    fn the_update_recomputes_the_rollout_log_probs_exactly() {
        // Before any step the PPO ratio must be 1: the update's forward (one batch mixing
        // denoising steps and states) must give the log-probs the rollout recorded.
        for sdli in [false, true] {
            let (mut net, ps) = reach_net(16, 8, 7);
            net.config.k_steps = 6;
            if sdli {
                net.config.sdli = Some(crate::sdp::SdliConfig::default());
            }
            let r = (vec![-1.0; 4], vec![1.0; 4]);
            let ft = Finetuner::new(
                net,
                &ps,
                r,
                (vec![-1.0; 2], vec![1.0; 2]),
                Default::default(),
                5,
                sdli,
            )
            .expect("finetuner");
            let sched = Schedule::new(6, 1e-3);
            let s = Mat::from_fn(4, 5, |i, j| ((i * 5 + j) as f32 * 0.37).sin());
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let p = if sdli { 0.2 } else { 0.0 };
            let (chains, logps) = ft.sample_chain(&sched, &s, &mut rng, p);
            let kf = ft.net.config.k_finetune;
            let pairs: Vec<(usize, usize)> = (0..5)
                .flat_map(|j| (0..kf).map(move |i| (j, i)))
                .rev()
                .collect();
            let b = pairs.len();
            let t: Vec<usize> = pairs.iter().map(|&(_, i)| kf - 1 - i).collect();
            let x = Mat::from_fn(8, b, |r, c| chains[pairs[c].0][pairs[c].1][r]);
            let sb = Mat::from_fn(4, b, |r, c| s[(r, pairs[c].0)]);
            let (eps, _) = ft.net.forward(&ft.actor, &x, &t, &sb, p);
            for (c, &(j, i)) in pairs.iter().enumerate() {
                let [c0, c1, m0, m1, sd] = sched.rows[t[c]];
                let mu: Vec<f32> = (0..8)
                    .map(|r| {
                        m0 * (c0 * x[(r, c)] - c1 * eps[(r, c)]).clamp(-1.0, 1.0) + m1 * x[(r, c)]
                    })
                    .collect();
                let lp = gaussian_logprob(&chains[j][i + 1], &mu, train_std(sd));
                assert!(
                    (lp - logps[j][i]).abs() < 1e-4,
                    "sdli {sdli}, env {j}, step {i}: {lp} vs {}",
                    logps[j][i]
                );
            }
        }
    }

    #[test]
    fn entropy_term_gradient_matches_finite_differences() {
        // L(μ) = −(c/B)·Σ_c ω_c with groups by denoising step; check dL/dμ numerically.
        let t = vec![0, 1, 0, 1, 0];
        let mus: Vec<Vec<f32>> = (0..5)
            .map(|c| (0..3).map(|r| ((c * 3 + r) as f32 * 0.7).sin()).collect())
            .collect();
        let coef = 0.3;
        let loss = |m: &[Vec<f32>]| {
            let mut d = vec![vec![0.0; 3]; 5];
            let (w, n) = entropy_term(m, &t, coef, &mut d);
            -f64::from(coef) * w / n as f64
        };
        let mut grad = vec![vec![0.0f32; 3]; 5];
        let (w, n) = entropy_term(&mus, &t, coef, &mut grad);
        assert_eq!(n, 5);
        assert!(w > 0.0);
        for c in 0..5 {
            for r in 0..3 {
                let h = 1e-3f32;
                let (mut up, mut dn) = (mus.clone(), mus.clone());
                up[c][r] += h;
                dn[c][r] -= h;
                let fd = (loss(&up) - loss(&dn)) / (2.0 * f64::from(h));
                assert!(
                    (fd - f64::from(grad[c][r])).abs() < 1e-4,
                    "({c}, {r}): fd {fd} vs {}",
                    grad[c][r]
                );
            }
        }
        // Identical means within a group: no variance, no gradient.
        let same = vec![vec![0.5f32; 3]; 5];
        let mut g = vec![vec![0.0f32; 3]; 5];
        assert!(entropy_term(&same, &t, coef, &mut g).0.abs() < 1e-12);
        assert!(g.iter().flatten().all(|v| v.abs() < 1e-12));
    }

    #[test]
    fn decoder_scope_moves_only_the_decoder_and_still_learns() {
        let (net, ps) = reach_net(32, 16, 3);
        let cfg = FinetuneConfig {
            steps_per_iter: 4,
            update_epochs: 4,
            minibatch: 32,
            actor_lr: 1e-2,
            critic_lr: 3e-3,
            critic_warmup_iters: 1,
            clip_scale: 20.0,
            gamma: 0.9,
            scope: TrainScope::Decoder,
            ..Default::default()
        };
        let range = (vec![-1.0; 4], vec![1.0; 4]);
        let mut ft = Finetuner::new(
            net,
            &ps,
            range,
            (vec![-1.0; 2], vec![1.0; 2]),
            cfg,
            8,
            false,
        )
        .expect("finetuner");
        let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
        let mut tracker = EpisodeTracker::new(8);
        let mut returns = Vec::new();
        let mut gains = Vec::new();
        for _ in 0..40 {
            let st = ft.iterate(&mut envs, &mut tracker).expect("iterate");
            returns.push(st.avg_return);
            gains.push(st.surrogate_gain);
        }
        let dec = [ft.net.decoder().w, ft.net.decoder().b];
        for (k, (a, b)) in ft.actor.tensors.iter().zip(&ft.base.tensors).enumerate() {
            if dec.contains(&k) {
                assert!(a != b, "decoder tensor {k} did not move");
            } else {
                assert!(a == b, "tensor {k} moved outside the decoder");
            }
        }
        let first: f64 = returns[..5].iter().sum::<f64>() / 5.0;
        let last: f64 = returns[35..].iter().sum::<f64>() / 5.0;
        assert!(
            last > first + 0.5,
            "return {first:.2} -> {last:.2}: {returns:?}"
        );
        // With exact gradients the update improves the objective it optimises.
        let positive = gains[1..].iter().filter(|g| **g > 0.0).count();
        assert!(
            positive * 4 >= 3 * (gains.len() - 1),
            "surrogate gains {gains:?}"
        );
    }

    /// Demonstrations of the reach net: the chunk is a fixed function of the state.
    fn reach_windows(n: usize) -> crate::pretrain::Windows {
        let obs = Mat::from_fn(4, n, |i, j| ((i * 7 + j * 3) as f32 * 0.3).sin());
        let actions = Mat::from_fn(8, n, |i, j| 0.5 * obs[(i % 4, j)]);
        crate::pretrain::Windows { obs, actions }
    }

    /// The ε-MSE of the trainable copy on `w` at SDLI strength `psi` (fixed noise draws).
    fn eps_mse(ft: &Finetuner, w: &crate::pretrain::Windows, psi: f32) -> f32 {
        let n = w.len();
        let sched = Schedule::new(ft.net.config.k_steps, 1e-3);
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let t: Vec<usize> = (0..n).map(|j| j % ft.net.config.k_steps).collect();
        let eps = Mat::from_fn(w.actions.nrows(), n, |_, _| standard_normal(&mut rng));
        let xt = sched.q_sample(&w.actions, &t, &eps);
        let (pred, _) = ft.net.forward(&ft.actor, &xt, &t, &w.obs, psi);
        crate::layers::mse(&pred, &eps).0
    }

    #[test]
    fn sdli_adaptation_fits_gated_input_and_moves_both_copies() {
        let (mut net, ps) = reach_net(16, 8, 6);
        net.config.sdli = Some(crate::sdp::SdliConfig::default());
        let psi_max = crate::sdp::SdliConfig::default().psi_max;
        let windows = reach_windows(64);
        let r = (vec![-1.0; 4], vec![1.0; 4]);
        let a = (vec![-1.0; 2], vec![1.0; 2]);
        let cfg = FinetuneConfig::default();
        // Refused without an L-SDPPO state or without demonstrations.
        let mut plain = Finetuner::new(
            net.clone(),
            &ps,
            r.clone(),
            a.clone(),
            cfg.clone(),
            2,
            false,
        )
        .expect("finetuner");
        plain.set_bc_data(windows.clone());
        assert!(plain.adapt_sdli(1, 1e-3, 16, &mut |_, _| {}).is_err());
        let mut ft = Finetuner::new(net, &ps, r, a, cfg, 2, true).expect("finetuner");
        assert!(
            ft.adapt_sdli(1, 1e-3, 16, &mut |_, _| {}).is_err(),
            "no data"
        );
        ft.set_bc_data(windows.clone());
        let before = eps_mse(&ft, &windows, psi_max);
        let mut seen = Vec::new();
        let losses = ft
            .adapt_sdli(40, 3e-3, 16, &mut |e, l| seen.push((e, l)))
            .expect("adapt");
        let after = eps_mse(&ft, &windows, psi_max);
        assert_eq!(losses.len(), 40);
        assert_eq!(seen.last().map(|x| x.0), Some(40));
        assert!(after < 0.8 * before, "gated ε-MSE {before} -> {after}");
        for (b, x) in ft.base.tensors.iter().zip(&ft.actor.tensors) {
            assert_eq!(b, x, "the frozen copy takes the adapted weights");
        }
        assert!(
            ft.actor
                .tensors
                .iter()
                .zip(&ps.tensors)
                .any(|(x, p)| x != p),
            "the weights moved"
        );
    }

    #[test]
    fn bc_term_pulls_the_trainable_copy_toward_the_demonstrations() {
        let (net, ps) = reach_net(16, 8, 5);

        let windows = reach_windows(64);
        let bc_loss = |ft: &Finetuner| eps_mse(ft, &windows, 0.0);
        let cfg = FinetuneConfig {
            steps_per_iter: 2,
            update_epochs: 2,
            minibatch: 16,
            actor_lr: 3e-3,
            critic_warmup_iters: 0,
            bc_coef: 5.0,
            bc_batch: 64,
            ..Default::default()
        };
        let r = (vec![-1.0; 4], vec![1.0; 4]);
        let mut ft = Finetuner::new(net, &ps, r, (vec![-1.0; 2], vec![1.0; 2]), cfg, 4, false)
            .expect("finetuner");
        ft.set_bc_data(windows.clone());
        let before = bc_loss(&ft);
        let mut envs: Vec<Reach> = (0..4).map(|_| Reach { t: 0 }).collect();
        let mut tracker = EpisodeTracker::new(4);
        for _ in 0..15 {
            ft.iterate(&mut envs, &mut tracker).expect("iterate");
        }
        let after = bc_loss(&ft);
        assert!(after < 0.8 * before, "BC loss {before} -> {after}");
    }

    #[test]
    fn ppo_over_the_denoising_chain_raises_the_return_of_a_reach_task() {
        let (net, ps) = reach_net(32, 16, 3);
        let cfg = FinetuneConfig {
            iterations: 0,
            steps_per_iter: 4,
            update_epochs: 4,
            minibatch: 32,
            actor_lr: 3e-3,
            critic_lr: 3e-3,
            critic_warmup_iters: 1,
            clip_scale: 20.0,
            gamma: 0.9,
            ..Default::default()
        };
        let range = (vec![-1.0; 4], vec![1.0; 4]);
        let mut ft = Finetuner::new(
            net,
            &ps,
            range,
            (vec![-1.0; 2], vec![1.0; 2]),
            cfg,
            8,
            false,
        )
        .expect("finetuner");
        let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
        let mut tracker = EpisodeTracker::new(8);
        let mut returns = Vec::new();
        for _ in 0..40 {
            let st = ft.iterate(&mut envs, &mut tracker).expect("iterate");
            returns.push(st.avg_return);
        }
        // Resume: a saved state continues exactly as the uninterrupted run.
        let path = std::env::temp_dir().join(format!("lsdppo-ft-{}.state", std::process::id()));
        ft.save(&path).expect("save");
        let mut resumed = Finetuner::load(&path).expect("load");
        let _ = std::fs::remove_file(&path);
        let mut t2 = EpisodeTracker::new(8);
        let a = ft.iterate(&mut envs, &mut tracker).expect("iterate");
        let b = resumed.iterate(&mut envs, &mut t2).expect("iterate");
        assert_eq!(a.avg_return.to_bits(), b.avg_return.to_bits());
        let bits = |p: &ParamSet| {
            p.tensors
                .iter()
                .flat_map(|t| t.iter().map(|v| v.to_bits()))
                .collect::<Vec<u32>>()
        };
        assert_eq!(bits(&ft.actor), bits(&resumed.actor));
        assert_eq!(bits(&ft.critic_params), bits(&resumed.critic_params));
        let first: f64 = returns[..5].iter().sum::<f64>() / 5.0;
        let last: f64 = returns[35..].iter().sum::<f64>() / 5.0;
        eprintln!("return per episode {first:.2} -> {last:.2}");
        assert!(
            last > first + 0.5,
            "return per episode {first:.2} -> {last:.2}: {returns:?}"
        );
    }
}
