//! One evaluation episode: reset from (seed, episode index), action chunks from a policy
//! executed open-loop, returns, success and the policy's operation counts. Not for
//! choosing the policy (see [`super::backends`]) or summarising (see [`super`]).

use infer_core::OpCounts;
use sim::{Env, Params};

use super::EvalConfig;
use crate::{Error, Result};

/// What one episode produced.
pub(super) struct EpisodeOut {
    pub(super) episode: sim::Episode,
    pub(super) success: bool,
    pub(super) ret: f64,
    pub(super) len: usize,
    pub(super) counts: OpCounts,
    /// The highest task stage any step reached (`sim::StepInfo::stage`).
    pub(super) max_stage: u32,
}

/// A policy as evaluation drives it: (raw observation, chunk seed, op counter) → chunk.
pub(super) type ChunkPolicy<'a> = dyn FnMut(&[f32], u64, &mut OpCounts) -> Result<Vec<f32>> + 'a;

/// One evaluation episode: reset from (seed, episode index), chunks from `act` executed
/// open-loop until the time limit (or the first success with `end_on_success`).
pub(super) fn run_policy_episode(
    cfg: &EvalConfig,
    e: usize,
    act: &mut ChunkPolicy<'_>,
) -> Result<EpisodeOut> {
    let mut env = Env::new(&cfg.task, Params::default())?;
    if let Some(n) = cfg.max_episode_steps {
        env = env.with_max_episode_steps(n);
    }
    let ad = env.spec().action_dim;
    let ep_seed = sim::seed::derive(cfg.seed, e as u64 + 1);
    let mut obs = env.reset(ep_seed);
    let mut episode = sim::Episode::start(&env, &obs);
    let mut counts = OpCounts::default();
    let (mut ret, mut len, mut success) = (0.0f64, 0usize, false);
    let mut max_stage = 0u32;
    'episode: for c in 0.. {
        let seed = sim::seed::derive(ep_seed, c as u64 + 1);
        let actions = act(&obs, seed, &mut counts)?;
        if actions.is_empty() || actions.len() % ad != 0 {
            return Err(Error::Spec(format!(
                "policy returned {} action values, not a multiple of {ad}",
                actions.len()
            )));
        }
        for a in actions.chunks(ad) {
            let step = env.step(a)?;
            episode.push(a, &step);
            ret += f64::from(step.reward);
            len += 1;
            success |= step.success;
            max_stage = max_stage.max(step.info.stage);
            obs = step.obs;
            if step.truncated || (cfg.end_on_success && step.success) {
                break 'episode;
            }
        }
    }
    Ok(EpisodeOut {
        episode,
        success,
        ret,
        len,
        counts,
        max_stage,
    })
}
