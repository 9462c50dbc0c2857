//! Throughput measurement behind `lsdppo bench sim`.
//!
//! What it is for: control steps per second per task with seeded random actions, for one
//! environment on the calling thread and for a [`VecEnv`] on several threads. What it is
//! not for: tests — it runs for seconds and its numbers depend on the machine.

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::Env;
use crate::error::Result;
use crate::params::Params;
use crate::record::Episode;
use crate::vec_env::VecEnv;

/// Throughput of one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskThroughput {
    /// Task name.
    pub task: String,
    /// Control steps per second, one environment, one thread.
    pub steps_per_s: f64,
    /// Threads of the `VecEnv` run.
    pub vec_threads: usize,
    /// Control steps per second summed over the `VecEnv`.
    pub vec_steps_per_s: f64,
}

/// Records an episode of `steps` seeded uniform random actions from reset seed `seed`
/// (for plots and smoke tests; it rarely succeeds).
pub fn random_episode(task: &str, params: &Params, seed: u64, steps: usize) -> Result<Episode> {
    let mut env = Env::new(task, params.clone())?;
    let obs = env.reset(seed);
    let mut ep = Episode::start(&env, &obs);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5EED);
    for _ in 0..steps {
        let a = random_action(&mut rng);
        let s = env.step(&a)?;
        ep.push(&a, &s);
    }
    Ok(ep)
}

fn random_action(rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..7).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

/// Measures `task` for `steps` control steps single-threaded, and `steps` steps per
/// environment with a `VecEnv` of `threads` environments on `threads` threads. Episodes
/// restart every `episode` steps, so resets are part of the cost as in training.
pub fn measure(
    task: &str,
    params: &Params,
    steps: usize,
    threads: usize,
    episode: usize,
) -> Result<TaskThroughput> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut env = Env::new(task, params.clone())?.with_max_episode_steps(episode);
    env.reset(0);
    let t0 = Instant::now();
    let mut seed = 0;
    for _ in 0..steps {
        let s = env.step(&random_action(&mut rng))?;
        if s.truncated || s.terminated {
            seed += 1;
            env.reset(seed);
        }
    }
    let single = steps as f64 / t0.elapsed().as_secs_f64();

    let mut venv = VecEnv::new(task, params.clone(), threads, threads)?
        .map_envs(|e| e.with_max_episode_steps(episode));
    venv.reset(0);
    let t0 = Instant::now();
    for _ in 0..steps {
        let actions: Vec<Vec<f32>> = (0..threads).map(|_| random_action(&mut rng)).collect();
        venv.step(&actions)?;
    }
    let vec = (steps * threads) as f64 / t0.elapsed().as_secs_f64();
    Ok(TaskThroughput {
        task: task.to_owned(),
        steps_per_s: single,
        vec_threads: threads,
        vec_steps_per_s: vec,
    })
}
