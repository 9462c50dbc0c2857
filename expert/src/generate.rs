//! Demonstration generation: try every episode with the expert until it succeeds, in
//! parallel, with DART-style noise injection, and collect the successful episodes and
//! statistics.
//!
//! What it is for: one attempt = a fresh env reset from a seed derived from the base seed,
//! the episode index and the try ([`episode_seed`]), an expert whose mode is drawn from the
//! same seed, and a loop in which the executed action is the expert's clean action plus
//! Gaussian noise of std `noise` on the six motion entries (clipped to [−1, 1]; the
//! gripper entry is executed clean) while the recorded action is the clean label (Laskey
//! et al., DART, 2017). While the expert reports a delicate phase ([`crate::Expert::delicate`]:
//! settling and releasing a free object on its seat) the std is `release_noise`, 0 by
//! default (the clean action). The
//! episode is kept to `tail` steps after the success predicate first holds. Failed
//! attempts are discarded and counted, by reason, and the episode is tried again with its
//! next seed. Because an episode's tries depend on the base seed and its index alone, the
//! result is the same for any thread count and any split into shards
//! ([`sim::record::ShardInfo`]). What it is not for: drawing progress bars or writing
//! files (the `lsdppo demos` command does that with what this returns).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use sim::record::{Episode, ShardInfo};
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
    /// Std of the noise while the expert reports a delicate phase (settling or releasing
    /// a free object; 0, the default, executes the clean action there).
    pub release_noise: f32,
    /// Fail once this many attempts ran (a bound on the work, never a change of which
    /// episodes are kept).
    pub max_attempts: usize,
    /// Attempts per episode: episode `j` is retried with fresh seeds of its own until one
    /// succeeds or this many failed.
    pub retries: usize,
    /// The slice of the run to generate (`None`: all `episodes`).
    pub shard: Option<ShardInfo>,
    /// Control steps recorded after the first success step.
    pub tail: usize,
    /// Simulator parameters.
    pub params: Params,
    /// Episode length override (`None`: the task's default).
    pub max_episode_steps: Option<usize>,
    /// The expert modes drawn at reset (empty: every mode, the default); see
    /// [`Expert::restrict_modes`](crate::policy::Expert::restrict_modes).
    pub modes: Vec<String>,
}

impl GenConfig {
    /// Defaults for `task`: 200 episodes, seed 0, noise 0.1, up to 1000 attempts and 10 per
    /// episode, tail 10, the whole run.
    pub fn new(task: &str) -> Self {
        Self {
            task: task.to_owned(),
            episodes: 200,
            seed: 0,
            noise: 0.1,
            release_noise: 0.0,
            max_attempts: 1000,
            retries: 10,
            shard: None,
            tail: 10,
            params: Params::default(),
            max_episode_steps: None,
            modes: Vec::new(),
        }
    }
}

/// The expert of `cfg`'s task, restricted to `cfg.modes` if any are named.
fn expert_of(cfg: &GenConfig) -> Result<Box<dyn crate::policy::Expert>> {
    let mut expert = make_expert(&cfg.task)?;
    if !cfg.modes.is_empty() {
        expert.restrict_modes(&cfg.modes)?;
    }
    Ok(expert)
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
    /// The expert's phase when the attempt ended (where a timeout got stuck).
    pub final_phase: &'static str,
    /// QP solve times, µs.
    pub solve_us: Vec<f64>,
}

/// The env seed of attempt `i` under base seed `base` (SplitMix64 of both).
pub fn attempt_seed(base: u64, i: usize) -> u64 {
    // SplitMix64's own stream: the (i + 1)-th output of a generator seeded with `base`
    // (the counter is added, not XORed as in `sim::seed::mix`).
    seed::scramble(base.wrapping_add((i as u64 + 1).wrapping_mul(seed::GOLDEN)))
}

/// The env seed of try `retry` of episode `episode` under base seed `base`: a function
/// of the three alone, so an episode is the same whichever shard or thread runs it. The
/// first try is [`attempt_seed`]`(base, episode)`; retry `r` uses the stream of base
/// seed [`seed::mix`]`(base, r)`.
pub fn episode_seed(base: u64, episode: usize, retry: usize) -> u64 {
    if retry == 0 {
        attempt_seed(base, episode)
    } else {
        attempt_seed(seed::mix(base, retry as u64), episode)
    }
}

/// A standard normal sample (Box–Muller) from `rng`.
fn gaussian(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// One control step of an attempt, as [`run_attempt_traced`] reports it.
#[derive(Debug)]
pub struct TraceStep<'a> {
    /// Control step index.
    pub t: usize,
    /// The expert's phase after choosing this step's action.
    pub phase: &'static str,
    /// The clean (recorded) action.
    pub clean: &'a [f32; 7],
    /// The executed action (clean plus DART noise).
    pub executed: &'a [f32; 7],
    /// What the env returned.
    pub step: &'a sim::Step,
}

/// Runs attempt `index` of `cfg`'s base-seed stream (env seed [`attempt_seed`]`(seed,
/// index)`; the first try of episode `index`).
pub fn run_attempt(cfg: &GenConfig, index: usize) -> Result<Attempt> {
    run_seeded(cfg, index, attempt_seed(cfg.seed, index), &mut |_| {})
}

/// Runs attempt `index` of `cfg`, calling `trace` after every control step (the same
/// attempt as [`run_attempt`]: tracing changes nothing).
pub fn run_attempt_traced(
    cfg: &GenConfig,
    index: usize,
    trace: &mut dyn FnMut(TraceStep<'_>),
) -> Result<Attempt> {
    run_seeded(cfg, index, attempt_seed(cfg.seed, index), trace)
}

/// Runs try `retry` of episode `episode` ([`episode_seed`]).
pub fn run_episode_try(cfg: &GenConfig, episode: usize, retry: usize) -> Result<Attempt> {
    run_seeded(
        cfg,
        episode,
        episode_seed(cfg.seed, episode, retry),
        &mut |_| {},
    )
}

fn run_seeded(
    cfg: &GenConfig,
    index: usize,
    seed: u64,
    trace: &mut dyn FnMut(TraceStep<'_>),
) -> Result<Attempt> {
    let mut env = Env::new(&cfg.task, cfg.params.clone())?;
    if let Some(n) = cfg.max_episode_steps {
        env = env.with_max_episode_steps(n);
    }
    let mut obs = env.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0e11_0e11_0e11_0e11);
    let mut expert = expert_of(cfg)?;
    expert.reset(&env, &obs, &mut rng);
    let mut episode = Episode::start(&env, &obs);
    let mut ret = 0.0;
    let mut since_success: Option<usize> = None;
    let mut outcome = Outcome::Timeout;
    for t in 0..env.spec().max_episode_steps {
        let clean = match expert.act(&env, &obs) {
            Ok(a) => a,
            Err(ExpertError::Qp(_)) => {
                outcome = Outcome::QpFailure;
                break;
            }
            Err(e) => return Err(e),
        };
        let mut exec = clean;
        // No draws at all where the std is 0, so a run without release noise draws
        // exactly what it drew before the option existed.
        let std = if expert.delicate() {
            cfg.release_noise
        } else {
            cfg.noise
        };
        if std > 0.0 {
            for v in exec.iter_mut().take(6) {
                *v = (*v + std * gaussian(&mut rng)).clamp(-1.0, 1.0);
            }
        }
        let step = env.step(&exec)?;
        trace(TraceStep {
            t,
            phase: expert.phase(),
            clean: &clean,
            executed: &exec,
            step: &step,
        });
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
        final_phase: expert.phase(),
        solve_us: expert.qp_stats().solve_us.clone(),
    })
}

/// Progress reported after every batch: (attempts so far, successes so far).
pub type Progress<'a> = &'a (dyn Fn(usize, usize) + Sync);

/// Everything a generation run produced.
#[derive(Debug, Clone)]
pub struct Generated {
    /// The successful episodes, by episode index (an episode whose every try failed is
    /// missing).
    pub episodes: Vec<Episode>,
    /// Episodes of the slice whose every try failed.
    pub exhausted: usize,
    /// Attempts run.
    pub attempts: usize,
    /// Successful attempts among them (one per kept episode).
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

/// Generates the episodes of `cfg` (all of them, or the slice of `cfg.shard`): every
/// episode is tried with its own seeds ([`episode_seed`]) until one try succeeds or
/// `cfg.retries` failed, tries running in parallel on rayon's pool in index-ordered
/// batches. What an episode records depends on the base seed and its index alone, so
/// shards of a run joined in order equal the whole run.
pub fn generate(cfg: &GenConfig, progress: Progress<'_>) -> Result<Generated> {
    if cfg.episodes == 0 || cfg.max_attempts == 0 || cfg.retries == 0 {
        return Err(ExpertError::Config(
            "episodes, max_attempts and retries must be at least 1",
        ));
    }
    if !(cfg.noise.is_finite() && (0.0..=1.0).contains(&cfg.noise)) {
        return Err(ExpertError::Config("noise must be in [0, 1]"));
    }
    if !(cfg.release_noise.is_finite() && (0.0..=1.0).contains(&cfg.release_noise)) {
        return Err(ExpertError::Config("release noise must be in [0, 1]"));
    }
    let range = match cfg.shard {
        Some(s) if s.episodes != cfg.episodes || s.count == 0 || s.index >= s.count => {
            return Err(ExpertError::Config(
                "the shard must be I/N with I < N of the configured episode count",
            ));
        }
        Some(s) => s.range(),
        None => 0..cfg.episodes,
    };
    expert_of(cfg)?;
    let start = Instant::now();
    let batch = 4 * rayon::current_num_threads().max(1);
    let mut slots: Vec<Option<Attempt>> = vec![None; range.len()];
    let mut pending: Vec<usize> = range.clone().collect();
    let (mut attempts, mut successes, mut timeouts, mut qp_failures) = (0, 0, 0, 0);
    let mut solve_us = Vec::new();
    for retry in 0..cfg.retries {
        let mut failed = Vec::new();
        for chunk in pending.chunks(batch) {
            if attempts + chunk.len() > cfg.max_attempts {
                return Err(ExpertError::Config(
                    "max_attempts reached before every episode succeeded or ran out of retries",
                ));
            }
            let results: Vec<Result<Attempt>> = chunk
                .par_iter()
                .map(|&j| run_episode_try(cfg, j, retry))
                .collect();
            for (&j, r) in chunk.iter().zip(results) {
                let a = r?;
                attempts += 1;
                solve_us.extend_from_slice(&a.solve_us);
                match a.outcome {
                    Outcome::Success => {
                        successes += 1;
                        slots[j - range.start] = Some(a);
                    }
                    Outcome::Timeout => {
                        timeouts += 1;
                        failed.push(j);
                    }
                    Outcome::QpFailure => {
                        qp_failures += 1;
                        failed.push(j);
                    }
                }
            }
            progress(attempts, successes);
        }
        pending = failed;
        if pending.is_empty() {
            break;
        }
    }
    let kept: Vec<Attempt> = slots.into_iter().flatten().collect();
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
        exhausted: pending.len(),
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
