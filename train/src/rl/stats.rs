//! What every on-policy iteration reports first ([`RolloutStats`]): its number, the
//! episodes that ended in its rollouts and the three numbers of any PPO update. Each
//! trainer's own statistics embed it (flattened, so a metrics line starts with these keys
//! in this order) and add their own. Not for the episode bookkeeping (see `env`).

use serde::Serialize;

use super::env::{EpisodeMark, EpisodeTracker};

/// The statistics every on-policy iteration has.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RolloutStats {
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
}

impl RolloutStats {
    /// The statistics of `iteration`: the episodes `ep` counted since `mark`, and the
    /// update's approximate KL, clip fraction and explained variance.
    pub fn new(
        iteration: u32,
        ep: &EpisodeTracker,
        mark: EpisodeMark,
        approx_kl: f64,
        clip_frac: f64,
        explained_variance: f64,
    ) -> Self {
        let (episodes, success_rate, avg_return) = ep.since(mark);
        Self {
            iteration,
            episodes,
            success_rate,
            avg_return,
            approx_kl,
            clip_frac,
            explained_variance,
        }
    }
}
