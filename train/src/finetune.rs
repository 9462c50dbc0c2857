//! The former home of the DPPO trainer, kept so that `train::finetune::…` paths keep
//! working: the trainer is in [`crate::dppo`], the environment adapter and episode
//! statistics in [`crate::rl`]. Nothing is defined here.

pub use crate::dppo::{FinetuneConfig, Finetuner, IterStats, TrainScope, UpdateStats};
pub use crate::rl::{EpisodeTracker, RewardMode, RlEnv, RlStep};
