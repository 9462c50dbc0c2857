//! What an on-policy trainer needs of an environment: one control step ([`RlEnv`]), an
//! action chunk executed open-loop ([`run_chunk`]) with the reward it is scored by
//! ([`RewardMode`]) and how it ended ([`StepEnd`]), and the episode statistics of the
//! rollouts ([`EpisodeTracker`]). Not for the physics (that is `sim`, adapted here).

use serde::{Deserialize, Serialize};

use crate::Result;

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

/// How one environment chunk step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEnd {
    /// The episode continues.
    Running,
    /// A true terminal state (success with end-on-success): no bootstrap.
    Terminated,
    /// Cut by the time limit: bootstrap with V of the final observation.
    Truncated,
}

/// (chunk reward, how it ended, last observation, success seen).
pub type ChunkOutcome = (f32, StepEnd, Vec<f32>, bool);

/// Executes one action chunk (`acts`, `ad` values per step) open-loop until it ends or the
/// episode does; the chunk reward is summed under `reward`.
pub fn run_chunk<E: RlEnv>(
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

/// The totals of an [`EpisodeTracker`] at one moment (see [`EpisodeTracker::since`]).
#[derive(Debug, Clone, Copy)]
pub struct EpisodeMark {
    ended: usize,
    successes: usize,
    return_sum: f64,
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

    /// The totals now, to compare with later.
    pub fn mark(&self) -> EpisodeMark {
        EpisodeMark {
            ended: self.ended,
            successes: self.successes,
            return_sum: self.return_sum,
        }
    }

    /// (episodes ended, their success rate, their mean return) since `m` (rates 0 when no
    /// episode ended).
    pub fn since(&self, m: EpisodeMark) -> (usize, f64, f64) {
        let ended = self.ended - m.ended;
        let per = |x: f64| if ended > 0 { x / ended as f64 } else { 0.0 };
        (
            ended,
            per((self.successes - m.successes) as f64),
            per(self.return_sum - m.return_sum),
        )
    }
}
