//! `VecEnv`: N environments of one task stepped in parallel with rayon.
//!
//! What it is for: batched stepping for PPO, with per-environment seeds and auto-reset —
//! when an episode ends (terminated or truncated) the environment is reset at once with
//! its next seed, the step reports the reset observation in `obs`, and the finished
//! episode's last observation is kept in `final_obs`. What it is not for: anything a
//! single [`Env`] does differently; each environment is an ordinary `Env`.
//!
//! Seeds: episode k of environment i uses `episode_seed(base, i, k)`, a SplitMix64 mix
//! ([`crate::seed::derive`]), so the whole batch is reproducible from `base` whatever the
//! thread count.

use rayon::prelude::*;

use crate::env::{Env, Obs, Step};
use crate::error::{Result, SimError};
use crate::params::Params;
use crate::seed;
use crate::tasks::TaskSpec;

/// Seed of episode `k` of environment `i` in a batch seeded with `base`.
pub fn episode_seed(base: u64, i: usize, k: u64) -> u64 {
    // The environment index goes into the high bits, the episode count through the mix.
    seed::derive(base ^ ((i as u64) << 40), k)
}

/// The result of stepping every environment once.
#[derive(Debug, Clone)]
pub struct VecStep {
    /// One step per environment; for an environment whose episode just ended, `obs` is
    /// the first observation of its next episode.
    pub steps: Vec<Step>,
    /// For environments whose episode ended on this step: the last observation of that
    /// episode.
    pub final_obs: Vec<Option<Obs>>,
}

/// N environments of one task.
#[derive(Debug)]
pub struct VecEnv {
    envs: Vec<Env>,
    episodes: Vec<u64>,
    base_seed: u64,
    pool: rayon::ThreadPool,
}

impl VecEnv {
    /// Creates `n` environments of `task`, stepped on `threads` worker threads.
    pub fn new(task: &str, params: Params, n: usize, threads: usize) -> Result<Self> {
        if n == 0 {
            return Err(SimError::InvalidParams(
                "a VecEnv needs at least one environment".into(),
            ));
        }
        let envs = (0..n)
            .map(|_| Env::new(task, params.clone()))
            .collect::<Result<Vec<_>>>()?;
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .map_err(|e| SimError::InvalidParams(format!("thread pool: {e}")))?;
        Ok(Self {
            envs,
            episodes: vec![0; n],
            base_seed: 0,
            pool,
        })
    }

    /// Applies `f` to every environment (for example `with_max_episode_steps`).
    pub fn map_envs(mut self, f: impl Fn(Env) -> Env) -> Self {
        self.envs = self.envs.into_iter().map(f).collect();
        self
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false: a `VecEnv` has at least one environment.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The task's specification.
    pub fn spec(&self) -> &TaskSpec {
        self.envs[0].spec()
    }

    /// The environments (read-only).
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// Resets every environment from the batch seed `base`; returns the observations.
    pub fn reset(&mut self, base: u64) -> Vec<Obs> {
        self.base_seed = base;
        self.episodes.iter_mut().for_each(|k| *k = 0);
        let seeds: Vec<u64> = (0..self.envs.len())
            .map(|i| episode_seed(base, i, 0))
            .collect();
        self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(seeds)
                .map(|(env, s)| env.reset(s))
                .collect()
        })
    }

    /// Steps every environment with its action; auto-resets finished episodes. A wrong
    /// batch size or an invalid action is an error and no environment is stepped.
    pub fn step(&mut self, actions: &[Vec<f32>]) -> Result<VecStep> {
        if actions.len() != self.envs.len() {
            return Err(SimError::BatchSize {
                what: "actions",
                expected: self.envs.len(),
                got: actions.len(),
            });
        }
        // Validate every action first so a bad one leaves the whole batch unstepped.
        for a in actions {
            Env::check_action(a)?;
        }
        let base = self.base_seed;
        let results: Vec<Result<(Step, Option<Obs>)>> = self.pool.install(|| {
            self.envs
                .par_iter_mut()
                .zip(self.episodes.par_iter_mut())
                .zip(actions.par_iter())
                .enumerate()
                .map(|(i, ((env, k), a))| {
                    let mut s = env.step(a)?;
                    if s.terminated || s.truncated {
                        *k += 1;
                        let next = env.reset(episode_seed(base, i, *k));
                        let last = std::mem::replace(&mut s.obs, next);
                        return Ok((s, Some(last)));
                    }
                    Ok((s, None))
                })
                .collect()
        });
        let mut steps = Vec::with_capacity(results.len());
        let mut final_obs = Vec::with_capacity(results.len());
        for r in results {
            let (s, f) = r?;
            steps.push(s);
            final_obs.push(f);
        }
        Ok(VecStep { steps, final_obs })
    }
}
