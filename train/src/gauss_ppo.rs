//! PPO with a Gaussian policy: the PPO baseline (from scratch) and GPPO (initialised from a
//! GBC checkpoint) of the paper's Table II. The policy is the GBC network (mean and
//! log-std of an action chunk, the same chunks the diffusion policies execute); the usual
//! implementation details are in: running observation normalisation (from scratch; GPPO
//! keeps its BC normalisation), running reward scaling, orthogonal initialisation (gain √2,
//! 0.01 on the output layer), per-minibatch advantage normalisation, GAE with time-limit
//! truncation bootstrapped by V(final observation), clipped ratio 0.2, value loss 0.5,
//! global gradient-norm clipping, early stop on approximate KL. Determinism: every
//! iteration draws from a ChaCha8 stream seeded by (seed, iteration), so a saved state
//! resumes exactly. Not for diffusion policies (see `dppo`). The rollouts, GAE, critic, reward
//! scaler and observation normalisers are the shared ones of [`crate::rl`].

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chunked;
use crate::diffusion::standard_normal;
use crate::export::from_unit;
use crate::gbc::{Gbc, GbcCheckpoint};
use crate::layers::{Mat, ParamSet};
use crate::optim::AdamW;
use crate::rl::{
    Critic, EpisodeTracker, RewardMode, RewardScaler, RlEnv, RolloutStats, collect,
    explained_variance, iteration_seed,
};
use crate::{Error, Result};
use policy::{GaussPolicy, Step, logp_of};

pub use crate::rl::{ObsNorm, RunningNorm};

/// PPO hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoConfig {
    /// Chunk steps per environment per iteration.
    pub steps_per_iter: usize,
    /// Update epochs per iteration.
    pub update_epochs: usize,
    /// Minibatch size (chunk steps).
    pub minibatch: usize,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Discount per chunk step.
    pub gamma: f32,
    /// GAE λ.
    pub lambda: f32,
    /// Ratio clip.
    pub clip: f32,
    /// Value-loss coefficient.
    pub vf_coef: f32,
    /// Entropy bonus coefficient (Gaussian entropy = Σ log σ + const).
    pub ent_coef: f32,
    /// Global gradient-norm limit.
    pub max_grad_norm: f32,
    /// Early stop of an update: no further actor step once a minibatch's approximate KL
    /// (measured before its step) exceeds 1.5 × this, and no further epoch once the
    /// epoch's mean does. The per-minibatch check matters for GPPO: started from the GBC,
    /// the per-epoch check alone let the last epoch of an update reach an approximate KL
    /// of 1.7–250 (hatch, lr 3e-4).
    pub target_kl: f32,
    /// Iterations that update only the critic (GPPO: keep the BC policy until V is sane).
    pub critic_warmup_iters: u32,
    /// Seed.
    pub seed: u64,
}

/// The smallest policy std (normalised action units) GPPO samples and scores with.
pub const GPPO_MIN_STD: f32 = 0.1;

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            steps_per_iter: 100,
            update_epochs: 10,
            minibatch: 256,
            actor_lr: 3e-4,
            critic_lr: 1e-3,
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: 0.5,
            target_kl: 0.05,
            critic_warmup_iters: 0,
            seed: 0,
        }
    }
}

/// Statistics of one PPO iteration: the shared ones, then the mean policy std.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PpoStats {
    /// The statistics every on-policy iteration has.
    #[serde(flatten)]
    pub rl: RolloutStats,
    /// Mean policy std.
    pub mean_std: f64,
}

/// The PPO state: policy, critic, optimisers, normalisers.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GaussPpo {
    /// Task name.
    pub task: String,
    /// Actions per chunk.
    pub horizon: usize,
    /// Action dimension.
    pub action_dim: usize,
    /// Policy network.
    pub net: Gbc,
    /// Policy weights.
    pub params: ParamSet,
    /// Critic.
    pub critic: Critic,
    /// Critic weights.
    pub critic_params: ParamSet,
    actor_opt: AdamW,
    critic_opt: AdamW,
    scaler: RewardScaler,
    /// Observation normalisation.
    pub obs_norm: ObsNorm,
    /// Action range (normalised [−1, 1] ↦ raw).
    pub act_range: (Vec<f32>, Vec<f32>),
    /// Configuration.
    pub config: PpoConfig,
    /// Iterations done.
    pub iteration: u32,
}

/// Orthogonal initialisation of every weight (gain √2, the last layer `last_gain`), zero
/// biases.
fn orthogonal_init(net: &Gbc, ps: &mut ParamSet, last_gain: f32, rng: &mut ChaCha8Rng) {
    let n = net.layers.len();
    for (k, l) in net.layers.iter().enumerate() {
        let (r, c) = ps.tensors[l.w].shape();
        let big = r.max(c);
        let g = Mat::from_fn(big, big, |_, _| standard_normal(rng));
        let q = g.qr().q();
        let gain = if k + 1 == n {
            last_gain
        } else {
            std::f32::consts::SQRT_2
        };
        ps.tensors[l.w] = Mat::from_fn(r, c, |i, j| gain * q[(i, j)]);
        ps.tensors[l.b].fill(0.0);
    }
}

impl GaussPpo {
    /// PPO from scratch on `task` (obs/action dims from the simulator's spec).
    pub fn from_scratch(
        task: &str,
        obs_dim: usize,
        action_dim: usize,
        horizon: usize,
        hidden: &[usize],
        n_envs: usize,
        config: PpoConfig,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x9e0);
        let mut params = ParamSet::new();
        let net = Gbc::new(
            &mut params,
            obs_dim,
            horizon * action_dim,
            hidden,
            (-5.0, 1.0),
            &mut rng,
        );
        orthogonal_init(&net, &mut params, 0.01, &mut rng);
        // Initial std e^{-0.5} ≈ 0.6 of the [−1, 1] action range.
        let last = &net.layers[net.layers.len() - 1];
        let c = horizon * action_dim;
        for i in c..2 * c {
            params.tensors[last.b][i] = -0.5;
        }
        Self::assemble(
            task,
            horizon,
            action_dim,
            net,
            params,
            ObsNorm::Running(RunningNorm::new(obs_dim)),
            (vec![-1.0; action_dim], vec![1.0; action_dim]),
            n_envs,
            config,
            &mut rng,
        )
    }

    /// GPPO: PPO starting from a GBC checkpoint (its network, weights and normalisation).
    pub fn from_gbc(ck: &GbcCheckpoint, n_envs: usize, config: PpoConfig) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x9e1);
        let n = &ck.normalization;
        // From the GBC's fitted stds (its clamp allows down to 0.007) PPO at lr 3e-4 moved
        // the policy by an approximate KL of 370–15,000 per update on stow even with the
        // per-minibatch stop (one step per update). PPO samples and scores with the std
        // floored at GPPO_MIN_STD, the floor DPPO uses for its denoising steps; with it and
        // lr 3e-5 it stayed at 0.04–0.06 on hatch and 0.04–0.52 on stow. The floor alone,
        // at lr 3e-4, still gave 13–190 on cap.
        let mut net = ck.net.clone();
        net.log_std_range.0 = net.log_std_range.0.max(GPPO_MIN_STD.ln());
        Self::assemble(
            &ck.task,
            ck.config.horizon,
            ck.action_dim,
            net,
            ck.params.clone(),
            ObsNorm::MinMax(n.obs_min.clone(), n.obs_max.clone()),
            (n.action_min.clone(), n.action_max.clone()),
            n_envs,
            config,
            &mut rng,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        task: &str,
        horizon: usize,
        action_dim: usize,
        net: Gbc,
        params: ParamSet,
        obs_norm: ObsNorm,
        act_range: (Vec<f32>, Vec<f32>),
        n_envs: usize,
        config: PpoConfig,
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let mut critic_params = ParamSet::new();
        let critic = Critic::new(&mut critic_params, net.obs_dim, &[256, 256, 256], rng);
        Self {
            task: task.to_string(),
            horizon,
            action_dim,
            actor_opt: AdamW::new(&params, 0.0),
            critic_opt: AdamW::new(&critic_params, 0.0),
            scaler: RewardScaler::new(n_envs),
            net,
            params,
            critic,
            critic_params,
            obs_norm,
            act_range,
            config,
            iteration: 0,
        }
    }

    /// The number of environments the state was built for.
    pub fn n_envs(&self) -> usize {
        self.scaler.n_envs()
    }

    /// Normalised observation → raw action chunk of the mean policy.
    pub fn act_mean(&self, obs: &[f32]) -> Vec<f32> {
        let s = self.obs_norm.apply(obs);
        let m = Mat::from_column_slice(s.len(), 1, &s);
        let (mean, _, _) = self.net.forward(&self.params, &m);
        self.to_raw(mean.as_slice())
    }

    /// A raw action chunk drawn from the policy's Gaussian with the noise of `seed` (as the
    /// rollouts act; the draw is clamped to the action range like the rollouts' actions).
    pub fn act_sampled(&self, obs: &[f32], seed: u64) -> Vec<f32> {
        let s = self.obs_norm.apply(obs);
        let m = Mat::from_column_slice(s.len(), 1, &s);
        let (mean, log_std, _) = self.net.forward(&self.params, &m);
        self.to_raw(&crate::gbc::gaussian_draw(&mean, &log_std, seed))
    }

    fn to_raw(&self, a: &[f32]) -> Vec<f32> {
        let ad = self.action_dim;
        a.iter()
            .enumerate()
            .map(|(i, &v)| {
                from_unit(
                    v.clamp(-1.0, 1.0),
                    self.act_range.0[i % ad],
                    self.act_range.1[i % ad],
                )
            })
            .collect()
    }

    /// One iteration: reset every env from (seed, iteration), roll out `steps_per_iter`
    /// chunks (envs whose episode ends are reset), then update.
    pub fn iterate<E: RlEnv>(
        &mut self,
        envs: &mut [E],
        ep: &mut EpisodeTracker,
    ) -> Result<PpoStats> {
        let cfg = self.config.clone();
        let n = envs.len();
        if n != self.n_envs() {
            return Err(Error::Config("environment count differs from the state's"));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(iteration_seed(cfg.seed, self.iteration));
        let mark = ep.mark();
        let (ad, od) = (self.action_dim, self.net.obs_dim);
        let rollout = collect(
            &mut GaussPolicy { ppo: self },
            envs,
            cfg.steps_per_iter,
            ad,
            od,
            RewardMode::Env,
            &mut rng,
            ep,
        )?;
        let (adv, ret) = rollout.advantages(
            &self.critic,
            &self.critic_params,
            &mut self.scaler,
            cfg.gamma,
            cfg.lambda,
        );
        let (kl, clip, ev, std) = self.update(&rollout.obs, &rollout.records, &adv, &ret, &mut rng);
        self.iteration += 1;
        Ok(PpoStats {
            rl: RolloutStats::new(self.iteration, ep, mark, kl, clip, ev),
            mean_std: std,
        })
    }

    /// PPO epochs over the samples; returns (approx KL, clip fraction, explained variance,
    /// mean policy std).
    fn update(
        &mut self,
        obs: &[Vec<f32>],
        steps: &[Step],
        adv: &[f32],
        ret: &[f32],
        rng: &mut ChaCha8Rng,
    ) -> (f64, f64, f64, f64) {
        let cfg = self.config.clone();
        let od = self.net.obs_dim;
        let c = self.net.chunk_len;
        let mut order: Vec<usize> = (0..steps.len()).collect();
        let train_actor = self.iteration >= cfg.critic_warmup_iters;
        let (mut kl_last, mut clip_last, mut std_last) = (0.0f64, 0.0f64, 0.0f64);
        let mut stop = false;
        for _ in 0..cfg.update_epochs {
            order.shuffle(rng);
            let (mut kl, mut clipped, mut count, mut stds) = (0.0f64, 0.0f64, 0usize, 0.0f64);
            for mb in order.chunks(cfg.minibatch.max(1)) {
                let b = mb.len();
                let s = Mat::from_fn(od, b, |i, k| obs[mb[k]][i]);
                let targets: Vec<f32> = mb.iter().map(|&i| ret[i]).collect();
                let mut cg =
                    self.critic
                        .value_grads(&self.critic_params, &s, &targets, cfg.vf_coef);
                clip_norm(&mut cg, cfg.max_grad_norm);
                self.critic_opt
                    .step(&mut self.critic_params, &cg, cfg.critic_lr);
                if !train_actor || stop {
                    continue;
                }
                let kl_before = kl;
                // Forward and backward in fixed gradient chunks on both cores.
                let rs = chunked::ranges(b, chunked::chunks_for(b));
                let fwd = chunked::par_ranges(&rs, |_, r| {
                    self.net
                        .forward(&self.params, &s.columns(r.start, r.len()).into_owned())
                });
                let (mut mean, mut log_std) = (Mat::zeros(c, b), Mat::zeros(c, b));
                for (r, (m, l, _)) in rs.iter().zip(&fwd) {
                    mean.columns_mut(r.start, r.len()).copy_from(m);
                    log_std.columns_mut(r.start, r.len()).copy_from(l);
                }
                let a: Vec<f32> = mb.iter().map(|&i| adv[i]).collect();
                let am = a.iter().sum::<f32>() / b as f32;
                let asd = (a.iter().map(|x| (x - am).powi(2)).sum::<f32>() / b as f32)
                    .sqrt()
                    .max(1e-8);
                let (mut dm, mut dl) = (Mat::zeros(c, b), Mat::zeros(c, b));
                for (k, &i) in mb.iter().enumerate() {
                    let mu: Vec<f32> = (0..c).map(|r| mean[(r, k)]).collect();
                    let ls: Vec<f32> = (0..c).map(|r| log_std[(r, k)]).collect();
                    let new = logp_of(&steps[i].action, &mu, &ls);
                    let ratio = (new - steps[i].logp).exp();
                    kl += f64::from((ratio - 1.0) - (new - steps[i].logp));
                    let an = (a[k] - am) / asd;
                    let out = (ratio - 1.0).abs() > cfg.clip;
                    clipped += f64::from(u8::from(out));
                    count += 1;
                    stds += ls.iter().map(|l| f64::from(l.exp())).sum::<f64>() / c as f64;
                    // Entropy bonus: −c_e·Σ log σ per sample.
                    for r in 0..c {
                        dl[(r, k)] -= cfg.ent_coef / b as f32;
                    }
                    if out && (ratio - 1.0).signum() == an.signum() {
                        continue;
                    }
                    let g = -an * ratio / b as f32; // dL/dlogp
                    for r in 0..c {
                        let inv = (-ls[r]).exp();
                        let z = (steps[i].action[r] - mu[r]) * inv;
                        dm[(r, k)] += g * z * inv;
                        dl[(r, k)] += g * (z * z - 1.0);
                    }
                }
                if (kl - kl_before) / b as f64 > 1.5 * f64::from(cfg.target_kl) {
                    stop = true;
                    continue;
                }
                let (_, mut g) = chunked::lane_grads(
                    &rs,
                    || self.params.zeros_like(),
                    |k, r, g| {
                        let (dmr, dlr) = (
                            dm.columns(r.start, r.len()).into_owned(),
                            dl.columns(r.start, r.len()).into_owned(),
                        );
                        self.net.backward(&self.params, g, &fwd[k].2, &dmr, &dlr);
                    },
                );
                clip_norm(&mut g, cfg.max_grad_norm);
                self.actor_opt.step(&mut self.params, &g, cfg.actor_lr);
            }
            kl_last = kl / count.max(1) as f64;
            clip_last = clipped / count.max(1) as f64;
            std_last = stds / count.max(1) as f64;
            if train_actor && (stop || kl_last > f64::from(cfg.target_kl)) {
                break;
            }
        }
        let v = self.critic.values(&self.critic_params, obs);
        (kl_last, clip_last, explained_variance(ret, &v), std_last)
    }

    /// Writes the whole state atomically with a CRC.
    pub fn save(&self, path: &std::path::Path) -> Result<()> {
        crate::files::save(path, PPO_MAGIC, self)
    }

    /// Reads a state written by [`GaussPpo::save`].
    pub fn load(path: &std::path::Path) -> Result<Self> {
        crate::files::load(path, PPO_MAGIC, "PPO state")
    }

    /// Multiply-accumulates of one policy forward pass.
    pub fn macs(&self) -> u64 {
        self.net.macs(&self.params)
    }
}

const PPO_MAGIC: &[u8; 8] = b"LSDPPPO1";

/// Scales `grads` so their global L2 norm is at most `max` (no-op for max ≤ 0).
fn clip_norm(grads: &mut [Mat], max: f32) {
    if max <= 0.0 {
        return;
    }
    let norm = grads.iter().map(|g| g.norm_squared()).sum::<f32>().sqrt();
    if norm > max {
        let k = max / norm;
        grads.iter_mut().for_each(|g| *g *= k);
    }
}

/// Evaluates a PPO state like every other method (MACs of one forward pass counted per
/// chunk), acting with the mean or with seeded draws.
pub fn evaluate(
    ppo: &GaussPpo,
    cfg: &crate::eval::EvalConfig,
    mode: crate::gbc::ActMode,
) -> Result<crate::eval::EvalResult> {
    if ppo.task != cfg.task {
        return Err(Error::Spec(format!(
            "PPO state is for task `{}`, not `{}`",
            ppo.task, cfg.task
        )));
    }
    crate::gbc::evaluate_mlp(&ppo.net, &ppo.params, cfg, |obs, seed| match mode {
        crate::gbc::ActMode::Mean => ppo.act_mean(obs),
        crate::gbc::ActMode::Sample => ppo.act_sampled(obs, seed),
    })
}

mod policy;
#[cfg(test)]
mod tests;
