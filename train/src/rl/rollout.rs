//! One iteration's rollouts of an on-policy trainer over parallel environments and what
//! is computed from them before the update: [`collect`] resets every environment, asks a
//! [`RolloutPolicy`] for one action chunk per environment per chunk step, runs the chunks
//! in parallel and records observations, rewards and episode ends in a [`Rollout`]; then
//! [`Rollout::advantages`] scales the rewards and runs [`gae`] per environment with the
//! critic's values, and [`explained_variance`] scores the critic after the update. Not for
//! how a policy samples or is updated.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::critic::Critic;
use super::env::{ChunkOutcome, EpisodeTracker, RewardMode, RlEnv, StepEnd, run_chunk};
use super::scaler::RewardScaler;
use crate::Result;
use crate::layers::ParamSet;

/// GAE over one environment's chunk steps. `values[k]` = V(s_k); `end[k]` tells how step k
/// ended; `final_values[k]` = V(final observation) for truncated steps (ignored
/// otherwise); `next_value` = V(s_{n}) after the last recorded step if it is still
/// running. Advantages never run across an episode boundary. Returns (advantages,
/// returns = advantages + values).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    end: &[StepEnd],
    final_values: &[f32],
    next_value: f32,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut last = 0.0f32;
    for k in (0..n).rev() {
        let (next_v, carry) = match end[k] {
            StepEnd::Running => (if k + 1 < n { values[k + 1] } else { next_value }, 1.0),
            StepEnd::Terminated => (0.0, 0.0),
            StepEnd::Truncated => (final_values[k], 0.0),
        };
        let delta = rewards[k] + gamma * next_v - values[k];
        last = delta + gamma * lambda * carry * last;
        adv[k] = last;
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// What [`collect`] needs of a policy.
pub trait RolloutPolicy {
    /// What the update needs of each recorded chunk step besides its observation (the
    /// sampled action or chain and its log-probability).
    type Record;
    /// The normalised observations of the current raw ones, once per chunk step before
    /// acting (a running normaliser updates its statistics here).
    fn observe(&mut self, obs: &[Vec<f32>]) -> Vec<Vec<f32>>;
    /// One raw action chunk per environment for the normalised observations, and the
    /// records of the draws.
    fn act(
        &mut self,
        norm: &[Vec<f32>],
        rng: &mut ChaCha8Rng,
    ) -> (Vec<Vec<f32>>, Vec<Self::Record>);
    /// Normalises one raw observation (final observations of ended episodes, the last
    /// observation of each environment).
    fn normalize(&self, obs: &[f32]) -> Vec<f32>;
}

/// The rollouts of one iteration: `steps` chunk steps of `n` environments, recorded
/// step-major (the sample of chunk step k of environment j is at k·n + j).
#[derive(Debug, Clone)]
pub struct Rollout<R> {
    /// Normalised observation of every sample.
    pub obs: Vec<Vec<f32>>,
    /// The policy's record of every sample.
    pub records: Vec<R>,
    rewards: Vec<Vec<f32>>,
    ends: Vec<Vec<StepEnd>>,
    finals: Vec<Vec<Option<Vec<f32>>>>,
    last_obs: Vec<Vec<f32>>,
    obs_dim: usize,
}

/// One iteration's rollouts: every environment is reset with a seed drawn from `rng`, then
/// `steps` chunk steps run (an environment whose episode ends is reset again, with the
/// next seed of `rng`); chunk rewards are summed under `reward`, `ad` values per control
/// step, and the episodes are counted in `ep`. `obs_dim` is the length of a normalised
/// observation.
#[allow(clippy::too_many_arguments)]
pub fn collect<E: RlEnv, P: RolloutPolicy>(
    policy: &mut P,
    envs: &mut [E],
    steps: usize,
    ad: usize,
    obs_dim: usize,
    reward: RewardMode,
    rng: &mut ChaCha8Rng,
    ep: &mut EpisodeTracker,
) -> Result<Rollout<P::Record>> {
    let n = envs.len();
    let mut obs: Vec<Vec<f32>> = envs
        .iter_mut()
        .map(|e| e.reset(rng.random::<u64>()))
        .collect();
    ep.restart();
    let mut out = Rollout {
        obs: Vec::with_capacity(steps * n),
        records: Vec::with_capacity(steps * n),
        rewards: vec![Vec::with_capacity(steps); n],
        ends: vec![Vec::with_capacity(steps); n],
        finals: vec![Vec::with_capacity(steps); n],
        last_obs: Vec::new(),
        obs_dim,
    };
    for _ in 0..steps {
        let norm = policy.observe(&obs);
        let (actions, records) = policy.act(&norm, rng);
        let results: Vec<Result<ChunkOutcome>> = envs
            .par_iter_mut()
            .zip(actions.par_iter())
            .map(|(env, acts)| run_chunk(env, acts, ad, reward))
            .collect();
        for (j, ((res, o), rec)) in results.into_iter().zip(norm).zip(records).enumerate() {
            let (r, end, last, success) = res?;
            out.obs.push(o);
            out.records.push(rec);
            out.rewards[j].push(r);
            out.ends[j].push(end);
            ep.add_step(j, r, success);
            if end == StepEnd::Running {
                out.finals[j].push(None);
                obs[j] = last;
            } else {
                out.finals[j].push(Some(policy.normalize(&last)));
                ep.end_episode(j);
                obs[j] = envs[j].reset(rng.random::<u64>());
            }
        }
    }
    out.last_obs = obs.iter().map(|o| policy.normalize(o)).collect();
    Ok(out)
}

impl<R> Rollout<R> {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.obs.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.obs.is_empty()
    }

    /// (advantages, returns) of every sample: per environment, the rewards scaled by
    /// `scaler` in step order, the critic's values of the states, of the final
    /// observations of truncated steps and of the last observation, then [`gae`].
    pub fn advantages(
        &self,
        critic: &Critic,
        ps: &ParamSet,
        scaler: &mut RewardScaler,
        gamma: f32,
        lambda: f32,
    ) -> (Vec<f32>, Vec<f32>) {
        let n = self.rewards.len();
        let steps = self.rewards.first().map_or(0, Vec::len);
        let mut adv_all = vec![0.0f32; self.len()];
        let mut ret_all = vec![0.0f32; self.len()];
        for j in 0..n {
            let idx: Vec<usize> = (0..steps).map(|k| k * n + j).collect();
            let states: Vec<Vec<f32>> = idx.iter().map(|&i| self.obs[i].clone()).collect();
            let values = critic.values(ps, &states);
            let fin: Vec<Vec<f32>> = self.finals[j]
                .iter()
                .map(|f| f.clone().unwrap_or_else(|| vec![0.0; self.obs_dim]))
                .collect();
            let fvals = critic.values(ps, &fin);
            let next_v = critic.values(ps, std::slice::from_ref(&self.last_obs[j]))[0];
            let scaled: Vec<f32> = self.rewards[j]
                .iter()
                .zip(&self.ends[j])
                .map(|(&r, e)| scaler.scale_one(j, r, *e != StepEnd::Running))
                .collect();
            let (adv, ret) = gae(
                &scaled,
                &values,
                &self.ends[j],
                &fvals,
                next_v,
                gamma,
                lambda,
            );
            for (k, &i) in idx.iter().enumerate() {
                adv_all[i] = adv[k];
                ret_all[i] = ret[k];
            }
        }
        (adv_all, ret_all)
    }
}

/// 1 − Var(returns − values)/Var(returns) (0 when the returns do not vary).
pub fn explained_variance(returns: &[f32], values: &[f32]) -> f64 {
    let n = returns.len().max(1) as f64;
    let mean = returns.iter().map(|&r| f64::from(r)).sum::<f64>() / n;
    let var_r = returns
        .iter()
        .map(|&r| (f64::from(r) - mean).powi(2))
        .sum::<f64>()
        / n;
    let var_e = returns
        .iter()
        .zip(values)
        .map(|(&r, &v)| f64::from(r - v).powi(2))
        .sum::<f64>()
        / n;
    if var_r > 0.0 {
        1.0 - var_e / var_r
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_bootstraps_truncation_and_stops_at_terminals() {
        // Hand-computed with γ = 0.5, λ = 0.5 on 4 steps: running, truncated (final V = 2),
        // running, terminated.
        let r = [1.0, 0.0, 1.0, 1.0];
        let v = [0.5, 1.0, 0.0, 0.5];
        let end = [
            StepEnd::Running,
            StepEnd::Truncated,
            StepEnd::Running,
            StepEnd::Terminated,
        ];
        let fv = [0.0, 2.0, 0.0, 0.0];
        let (adv, ret) = gae(&r, &v, &end, &fv, 9.0, 0.5, 0.5);
        // δ3 = 1 − 0.5 = 0.5; A3 = 0.5.
        // δ2 = 1 + 0.5·0.5 − 0 = 1.25; A2 = 1.25 + 0.25·0.5 = 1.375.
        // δ1 = 0 + 0.5·2 − 1 = 0 (bootstrapped); A1 = 0 (no carry across the cut).
        // δ0 = 1 + 0.5·1 − 0.5 = 1; A0 = 1 + 0.25·0 = 1.
        let want = [1.0, 0.0, 1.375, 0.5];
        for (a, w) in adv.iter().zip(want) {
            assert!((a - w).abs() < 1e-6, "{adv:?}");
        }
        assert!((ret[2] - 1.375).abs() < 1e-6);
        // A running last step bootstraps with next_value.
        let (adv, _) = gae(&[0.0], &[0.0], &[StepEnd::Running], &[0.0], 4.0, 0.5, 0.5);
        assert!((adv[0] - 2.0).abs() < 1e-6);
    }

    #[test]
    fn explained_variance_is_one_for_a_perfect_critic_and_zero_for_a_constant_one() {
        let r = [1.0f32, 2.0, 4.0];
        assert!((explained_variance(&r, &r) - 1.0).abs() < 1e-12);
        let mean = 7.0 / 3.0;
        assert!(explained_variance(&r, &[mean; 3]).abs() < 1e-6);
        assert!(explained_variance(&[2.0; 3], &[0.0; 3]).abs() < 1e-12);
    }
}
