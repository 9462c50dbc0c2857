//! Evaluation of a policy in the simulator: parallel episodes (rayon), each chunk of
//! `horizon` actions executed open-loop, success by the sim's own predicate, a Wilson 95 %
//! interval on the success rate, average return and length, and the energy per action
//! chunk counted by infer-core on the code that runs (for the trainer backend, infer-core's
//! f32 path counts the same observations alongside). Not for training.
//!
//! The parts: this file holds the configuration, the result and its summary over
//! episodes; `episode` runs one episode of any chunk policy; `backends` builds the
//! policies of an exported blob (infer-core fixed point or f32, or the trainer's own
//! chain) and evaluates them. The ANN reference energy comes from [`crate::energy`].

mod backends;
mod episode;

pub use backends::{evaluate, evaluate_blob};

use infer_core::{EnergyModel, OpCounts};
use rayon::prelude::*;
use serde::Serialize;

use crate::{Error, Result};
use episode::{EpisodeOut, run_policy_episode};

/// Which implementation produces the actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The trainer's own f32 forward pass on the EMA weights.
    Trainer,
    /// infer-core's f32 path on the exported blob.
    F32,
    /// infer-core's integer path on the exported blob.
    Fixed,
}

impl Backend {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Trainer => "trainer",
            Self::F32 => "f32",
            Self::Fixed => "fixed",
        }
    }
}

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Task name.
    pub task: String,
    /// Episodes.
    pub episodes: usize,
    /// Base seed (env resets and sampler noise derive from it).
    pub seed: u64,
    /// Backend.
    pub backend: Backend,
    /// Episode length override.
    pub max_episode_steps: Option<usize>,
    /// Stop an episode at its first success (faster; returns are then shorter sums).
    pub end_on_success: bool,
    /// Sample along the mean path of the reverse chain (no per-step noise); the f32 and
    /// fixed backends only.
    pub mean_path: bool,
}

/// Most episodes one evaluation runs: it keeps every episode's record until the summary
/// (≈ 40 KB each), so this bounds its memory to a few GB.
pub const MAX_EVAL_EPISODES: usize = 100_000;

impl EvalConfig {
    /// Refuses counts that cannot run, before anything is allocated: no episodes, more
    /// than [`MAX_EVAL_EPISODES`], or an episode length override of 0.
    pub fn check(&self) -> Result<()> {
        if self.episodes == 0 {
            return Err(Error::Config("episodes must be at least 1"));
        }
        if self.episodes > MAX_EVAL_EPISODES {
            return Err(Error::Config(
                "episodes must be at most 100,000 (an evaluation keeps every episode in memory)",
            ));
        }
        if self.max_episode_steps == Some(0) {
            return Err(Error::Config("max episode steps must be at least 1"));
        }
        Ok(())
    }
}

/// The result, shaped as `lsdppo eval --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    /// Task name.
    pub task: String,
    /// Backend name.
    pub backend: &'static str,
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that succeeded.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Mean sum of rewards.
    pub avg_return: f64,
    /// Mean episode length, control steps.
    pub mean_length: f64,
    /// Counted energy per action chunk, µJ, FP32 45 nm preset.
    pub energy_uj_per_chunk: f64,
    /// The ANN diffusion MLP of the same widths, same preset and kernel.
    pub ann_energy_uj_per_chunk: f64,
    /// Counted energy per chunk under every preset.
    pub energy_uj_per_chunk_by_preset: Vec<(&'static str, f64)>,
    /// Counted energy per episode (the sum over the chunks it executed, averaged over the
    /// episodes), µJ, FP32 45 nm preset.
    pub energy_uj_per_episode: f64,
    /// Counted energy per episode under every preset.
    pub energy_uj_per_episode_by_preset: Vec<(&'static str, f64)>,
    /// Failed episodes by the highest task stage they reached (index = stage, see the
    /// task docs): where the failures stall.
    pub failed_by_stage: Vec<usize>,
    /// The recorded successful episode of lowest index (poses for trajectory plots).
    #[serde(skip)]
    pub first_success: Option<sim::Episode>,
}

/// Wilson score interval for `k` successes in `n` trials at 95 %.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p, z) = (n as f64, k as f64 / n as f64, 1.959_964);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Runs `cfg.episodes` episodes in parallel with a policy built per episode by `make`:
/// the policy maps (raw observation, chunk seed, op counter) to one raw action chunk and
/// counts the operations it executes. `ann_energy` is the ANN reference per chunk, if any.
pub fn evaluate_policy<P, F>(
    cfg: &EvalConfig,
    make: F,
    ann_energy: Option<f64>,
) -> Result<EvalResult>
where
    F: Fn() -> P + Sync,
    P: FnMut(&[f32], u64, &mut OpCounts) -> Result<Vec<f32>>,
{
    cfg.check()?;
    let outs: Vec<Result<EpisodeOut>> = (0..cfg.episodes)
        .into_par_iter()
        .map(|e| run_policy_episode(cfg, e, &mut make()))
        .collect();
    summarize(cfg, outs, ann_energy)
}

fn summarize(
    cfg: &EvalConfig,
    outs: Vec<Result<EpisodeOut>>,
    ann_energy: Option<f64>,
) -> Result<EvalResult> {
    let mut outs_ok = Vec::with_capacity(outs.len());
    for o in outs {
        outs_ok.push(o?);
    }
    let n = outs_ok.len().max(1);
    let k = outs_ok.iter().filter(|o| o.success).count();
    let mut counts = OpCounts::default();
    for o in &outs_ok {
        counts.add(&o.counts);
    }
    let chunks = counts.chunks.max(1) as f64;
    let per_chunk = |m: &EnergyModel| m.of(&counts) / chunks;
    let per_episode = |m: &EnergyModel| m.of(&counts) / n as f64;
    Ok(EvalResult {
        task: cfg.task.clone(),
        backend: cfg.backend.name(),
        episodes: outs_ok.len(),
        success_rate: k as f64 / n as f64,
        success_ci95: wilson95(k, n),
        avg_return: outs_ok.iter().map(|o| o.ret).sum::<f64>() / n as f64,
        mean_length: outs_ok.iter().map(|o| o.len as f64).sum::<f64>() / n as f64,
        energy_uj_per_chunk: per_chunk(&EnergyModel::FP32_45NM),
        ann_energy_uj_per_chunk: ann_energy.unwrap_or(f64::NAN),
        energy_uj_per_chunk_by_preset: EnergyModel::PRESETS
            .iter()
            .map(|p| (p.name, per_chunk(p)))
            .collect(),
        energy_uj_per_episode: per_episode(&EnergyModel::FP32_45NM),
        energy_uj_per_episode_by_preset: EnergyModel::PRESETS
            .iter()
            .map(|p| (p.name, per_episode(p)))
            .collect(),
        failed_by_stage: failed_by_stage(&outs_ok),
        first_success: outs_ok.into_iter().find(|o| o.success).map(|o| o.episode),
    })
}

/// The histogram of [`EvalResult::failed_by_stage`].
fn failed_by_stage(outs: &[EpisodeOut]) -> Vec<usize> {
    let mut hist = Vec::new();
    for o in outs.iter().filter(|o| !o.success) {
        let s = o.max_stage as usize;
        if hist.len() <= s {
            hist.resize(s + 1, 0);
        }
        hist[s] += 1;
    }
    hist
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_reference_values() {
        // 8 of 10: the textbook Wilson interval is [0.490, 0.943].
        let [lo, hi] = wilson95(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(0, 20);
        assert!(lo.abs() < 1e-12 && (hi - 0.1611).abs() < 1e-3, "{hi}");
    }

    #[test]
    fn failures_are_counted_by_the_highest_stage_they_reached() {
        let mut env = sim::Env::new("hatch", sim::Params::default()).expect("env");
        let obs = env.reset(0);
        let out = |success, max_stage| EpisodeOut {
            episode: sim::Episode::start(&env, &obs),
            success,
            ret: 0.0,
            len: 0,
            counts: OpCounts::default(),
            max_stage,
        };
        let outs = [out(false, 2), out(true, 3), out(false, 0), out(false, 2)];
        assert_eq!(failed_by_stage(&outs), vec![1, 0, 2]);
        assert!(failed_by_stage(&[out(true, 1)]).is_empty());
    }

    /// Counts that cannot run are refused before anything is allocated (`--episodes
    /// 18446744073709551615` used to abort with "capacity overflow", 10⁸ tried to allocate
    /// 332 GB, and an episode length of 0 was accepted).
    #[test]
    fn impossible_counts_are_refused_up_front() {
        let cfg = |episodes, max_episode_steps| EvalConfig {
            task: "hatch".into(),
            episodes,
            seed: 0,
            backend: Backend::Fixed,
            max_episode_steps,
            end_on_success: false,
            mean_path: false,
        };
        let never = |_: &[f32], _: u64, _: &mut OpCounts| -> Result<Vec<f32>> {
            unreachable!("no episode may start")
        };
        for (episodes, steps, want) in [
            (0, None, "at least 1"),
            (usize::MAX, None, "at most 100,000"),
            (100_000_000, None, "at most 100,000"),
            (1, Some(0), "max episode steps"),
        ] {
            let e = evaluate_policy(&cfg(episodes, steps), || never, None).unwrap_err();
            assert!(e.to_string().contains(want), "{episodes} {steps:?}: {e}");
        }
        cfg(MAX_EVAL_EPISODES, Some(1))
            .check()
            .expect("the bound itself is allowed");
    }
}

#[cfg(test)]
mod e2e;
