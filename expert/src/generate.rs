//! Demonstration generation: run expert attempts in parallel until enough succeed, with
//! DART-style noise injection, and collect the successful episodes and statistics.
//!
//! What it is for: one attempt = a fresh env reset from a seed derived from the base seed
//! and the attempt index, an expert whose mode is drawn from the same seed, and a loop in
//! which the executed action is the expert's clean action plus Gaussian noise of std
//! `noise` on the six motion entries (clipped to [−1, 1]; the gripper entry is executed
//! clean) while the recorded action is the clean label (Laskey et al., DART, 2017). No
//! noise is injected while the expert reports a delicate phase ([`crate::Expert::delicate`]:
//! settling and releasing a free object on its seat). The
//! episode is kept to `tail` steps after the success predicate first holds. Failed
//! attempts are discarded and counted, by reason. Results are deterministic for a base
//! seed whatever the thread count: attempts run in index-ordered batches and the first
//! `episodes` successes by index are kept. What it is not for: drawing progress bars or
//! writing files (the `lsdppo demos` command does that with what this returns).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sim::record::Episode;
use sim::seed;
use sim::{Env, Params};

use crate::tasks::make_expert;
use crate::{ExpertError, Result};

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenConfig {
    /// Task name.
    pub task: String,
    /// Successful episodes wanted.
    pub episodes: usize,
    /// Base seed.
    pub seed: u64,
    /// Std of the DART noise on the motion entries of executed actions (0 = none).
    pub noise: f32,
    /// Stop after this many attempts even if fewer succeeded.
    pub max_attempts: usize,
    /// Control steps recorded after the first success step.
    pub tail: usize,
    /// Simulator parameters.
    pub params: Params,
    /// Episode length override (`None`: the task's default).
    pub max_episode_steps: Option<usize>,
}

impl GenConfig {
    /// Defaults for `task`: 200 episodes, seed 0, noise 0.1, up to 1000 attempts, tail 10.
    pub fn new(task: &str) -> Self {
        Self {
            task: task.to_owned(),
            episodes: 200,
            seed: 0,
            noise: 0.1,
            max_attempts: 1000,
            tail: 10,
            params: Params::default(),
            max_episode_steps: None,
        }
    }
}

/// How one attempt ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The success predicate held.
    Success,
    /// The episode ran out of steps.
    Timeout,
    /// The expert's QP failed (typed error; the attempt is discarded).
    QpFailure,
}

/// One finished attempt.
#[derive(Debug, Clone)]
pub struct Attempt {
    /// Attempt index.
    pub index: usize,
    /// How it ended.
    pub outcome: Outcome,
    /// The recorded episode (clean labels).
    pub episode: Episode,
    /// Sum of rewards.
    pub episode_return: f32,
    /// The expert's mode.
    pub mode: &'static str,
    /// QP solve times, µs.
    pub solve_us: Vec<f64>,
}

/// The env seed of attempt `i` under base seed `base` (SplitMix64 of both).
pub fn attempt_seed(base: u64, i: usize) -> u64 {
    // SplitMix64's own stream: the (i + 1)-th output of a generator seeded with `base`
    // (the counter is added, not XORed as in `sim::seed::mix`).
    seed::scramble(base.wrapping_add((i as u64 + 1).wrapping_mul(seed::GOLDEN)))
}

/// A standard normal sample (Box–Muller) from `rng`.
fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Runs attempt `index` of `cfg`.
pub fn run_attempt(cfg: &GenConfig, index: usize) -> Result<Attempt> {
    let mut env = Env::new(&cfg.task, cfg.params.clone())?;
    if let Some(n) = cfg.max_episode_steps {
        env = env.with_max_episode_steps(n);
    }
    let seed = attempt_seed(cfg.seed, index);
    let mut obs = env.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0e11_0e11_0e11_0e11);
    let mut expert = make_expert(&cfg.task)?;
    expert.reset(&env, &obs, &mut rng);
    let mut episode = Episode::start(&env, &obs);
    let mut ret = 0.0;
    let mut since_success: Option<usize> = None;
    let mut outcome = Outcome::Timeout;
    for _ in 0..env.spec().max_episode_steps {
        let clean = match expert.act(&env, &obs) {
            Ok(a) => a,
            Err(ExpertError::Qp(_)) => {
                outcome = Outcome::QpFailure;
                break;
            }
            Err(e) => return Err(e),
        };
        let mut exec = clean;
        if cfg.noise > 0.0 && !expert.delicate() {
            for v in exec.iter_mut().take(6) {
                *v = (*v + cfg.noise * gaussian(&mut rng)).clamp(-1.0, 1.0);
            }
        }
        let step = env.step(&exec)?;
        episode.push(&clean, &step);
        ret += step.reward;
        obs = step.obs;
        if step.success && since_success.is_none() {
            since_success = Some(0);
        }
        if let Some(n) = since_success.as_mut() {
            *n += 1;
            if *n > cfg.tail {
                break;
            }
        }
        if step.truncated {
            break;
        }
    }
    if since_success.is_some() && outcome != Outcome::QpFailure {
        outcome = Outcome::Success;
    }
    Ok(Attempt {
        index,
        outcome,
        episode,
        episode_return: ret,
        mode: expert.mode(),
        solve_us: expert.qp_stats().solve_us.clone(),
    })
}

/// Progress reported after every batch: (attempts so far, successes so far).
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Everything a generation run produced.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The first `episodes` successful episodes, by attempt index.
    pub episodes: Vec<Episode>,
    /// Attempts run.
    pub attempts: usize,
    /// Successful attempts among them (may exceed `episodes` in the last batch).
    pub successes: usize,
    /// Attempts that timed out.
    pub timeouts: usize,
    /// Attempts discarded for a QP failure.
    pub qp_failures: usize,
    /// Mean length of the kept episodes, control steps.
    pub mean_length: f64,
    /// Mean return of the kept episodes.
    pub mean_return: f64,
    /// Median QP solve time over all attempts, µs.
    pub qp_solve_us_median: f64,
    /// 99th percentile QP solve time, µs.
    pub qp_solve_us_p99: f64,
    /// Kept episodes per expert mode.
    pub modes: Vec<(&'static str, usize)>,
    /// Wall time, s.
    pub seconds: f64,
}

/// Runs attempts in parallel (rayon's pool) until `cfg.episodes` succeed or
/// `cfg.max_attempts` ran.
pub fn generate(cfg: &GenConfig, progress: Progress<'_>) -> Result<Generated> {
    if cfg.episodes == 0 || cfg.max_attempts == 0 {
        return Err(ExpertError::Config(
            "episodes and max_attempts must be at least 1",
        ));
    }
    if !(cfg.noise.is_finite() && (0.0..=1.0).contains(&cfg.noise)) {
        return Err(ExpertError::Config("noise must be in [0, 1]"));
    }
    make_expert(&cfg.task)?;
    let start = Instant::now();
    let batch = 4 * rayon::current_num_threads().max(1);
    let mut kept = Vec::new();
    let (mut attempts, mut successes, mut timeouts, mut qp_failures) = (0, 0, 0, 0);
    let mut solve_us = Vec::new();
    while kept.len() < cfg.episodes && attempts < cfg.max_attempts {
        let end = (attempts + batch).min(cfg.max_attempts);
        let results: Vec<Result<Attempt>> = (attempts..end)
            .into_par_iter()
            .map(|i| run_attempt(cfg, i))
            .collect();
        for r in results {
            let a = r?;
            attempts += 1;
            solve_us.extend_from_slice(&a.solve_us);
            match a.outcome {
                Outcome::Success => {
                    successes += 1;
                    if kept.len() < cfg.episodes {
                        kept.push(a);
                    }
                }
                Outcome::Timeout => timeouts += 1,
                Outcome::QpFailure => qp_failures += 1,
            }
        }
        progress(attempts, successes);
    }
    solve_us.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        solve_us
            .get(((solve_us.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    let n = kept.len().max(1) as f64;
    let mut modes: Vec<(&'static str, usize)> = Vec::new();
    for a in &kept {
        match modes.iter_mut().find(|(m, _)| *m == a.mode) {
            Some((_, c)) => *c += 1,
            None => modes.push((a.mode, 1)),
        }
    }
    Ok(Generated {
        mean_length: kept.iter().map(|a| a.episode.len() as f64).sum::<f64>() / n,
        mean_return: kept
            .iter()
            .map(|a| f64::from(a.episode_return))
            .sum::<f64>()
            / n,
        episodes: kept.into_iter().map(|a| a.episode).collect(),
        attempts,
        successes,
        timeouts,
        qp_failures,
        qp_solve_us_median: pct(0.5),
        qp_solve_us_p99: pct(0.99),
        modes,
        seconds: start.elapsed().as_secs_f64(),
    })
}
