//! `lsdppo bench finetune`: the throughput of DPPO fine-tuning iterations (rollout + PPO
//! update) on hatch at the paper's update settings (minibatch 10,000 denoising-step samples,
//! 10 epochs), 32 environments, at both training scopes (`all`, `decoder`). A benchmark, not
//! a timed test: it prints what it measured and asserts nothing about speed.
//!
//! The network is the CPU-default SDP pretrained in-process for a few epochs on a few
//! expert demonstrations generated in-process (no checkpoint file needed). A briefly
//! trained net rather than a freshly initialised one because the cost of the update does
//! not depend on the weights except through the spike rates, and those of a trained net are
//! the ones fine-tuning sees. Not for learning curves (use `lsdppo finetune`).

use std::time::Instant;

use anyhow::{Result, bail};
use clap::Args;
use expert::{GenConfig, generate};
use serde_json::json;
use train::dppo::{Finetuner, TrainScope};
use train::pretrain::{Checkpoint, PretrainConfig, Windows, train as run_train};
use train::rl::{EpisodeTracker, RlEnv, RlStep};
use train::sdp::SdpConfig;

use crate::finetune_cmd::FinetuneSettings;

/// Arguments of `lsdppo bench finetune`.
#[derive(Debug, Args)]
pub struct BenchFinetuneArgs {
    /// Minimum measuring time per configuration, seconds (at least `--iterations` run).
    #[arg(long, default_value_t = 0.0)]
    pub seconds: f64,
    /// Minimum PPO iterations measured per configuration.
    #[arg(long, default_value_t = 2)]
    pub iterations: u32,
    /// Parallel environments.
    #[arg(long, default_value_t = 32)]
    pub envs: usize,
    /// Minibatch size (denoising-step samples).
    #[arg(long, default_value_t = 10_000)]
    pub minibatch: usize,
    /// Update epochs per iteration.
    #[arg(long, default_value_t = 10)]
    pub update_epochs: usize,
    /// Expert demonstrations of the in-process pretraining.
    #[arg(long, default_value_t = 4)]
    pub demos: usize,
    /// Epochs of the in-process pretraining.
    #[arg(long, default_value_t = 20)]
    pub pretrain_epochs: usize,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// A simulator environment that counts the control steps it executes.
struct Counted {
    env: sim::Env,
    steps: u64,
}

impl RlEnv for Counted {
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.env.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> train::Result<RlStep> {
        self.steps += 1;
        RlEnv::step(&mut self.env, action)
    }
}

const TASK: &str = "hatch";

/// The CPU-default SDP pretrained briefly on `demos` expert demonstrations of hatch.
fn pretrained(demos: usize, epochs: usize) -> Result<Checkpoint> {
    let mut g = GenConfig::new(TASK);
    (g.episodes, g.seed) = (demos.max(1), 0);
    let gen_out = generate(&g, &|_, _| {})?;
    let spec = sim::Env::new(TASK, g.params.clone())?.spec().clone();
    let data = sim::Dataset::new(spec, gen_out.episodes)?;
    let net = SdpConfig::cpu_default(data.spec.obs_dim, data.spec.action_dim);
    let cfg = PretrainConfig {
        epochs: epochs.max(1),
        lr: 1e-3,
        lr_min: 1e-4,
        warmup_epochs: 1,
        ema_start_epoch: epochs,
        ..Default::default()
    };
    let mut ck = Checkpoint::new(TASK, net, cfg, &data)?;
    let windows = Windows::of(&data, ck.net.config.horizon)?;
    run_train(&mut ck, &windows, epochs.max(1), None, &mut |_| {})?;
    Ok(ck)
}

/// `lsdppo bench finetune`.
pub fn bench_finetune(args: &BenchFinetuneArgs) -> Result<()> {
    if !(args.seconds.is_finite() && args.seconds >= 0.0) {
        bail!("--seconds must be a non-negative number");
    }
    if args.iterations == 0 || args.envs == 0 {
        bail!("--iterations and --envs must be at least 1");
    }
    let cpu = crate::cpu::CpuInfo::detect();
    println!("{}", cpu.line());
    let t = Instant::now();
    let ck = pretrained(args.demos, args.pretrain_epochs)?;
    println!(
        "pretrained the CPU-default SDP (H {}, M {}, T {}, K {}, K' {}) on {} hatch demonstrations for {} epochs in {:.1} s (loss {:.4})",
        ck.net.config.hidden,
        ck.net.config.blocks,
        ck.net.config.snn_t,
        ck.net.config.k_steps,
        ck.net.config.k_finetune,
        args.demos,
        args.pretrain_epochs,
        t.elapsed().as_secs_f64(),
        ck.losses.last().copied().unwrap_or(f32::NAN)
    );
    let mut rows = Vec::new();
    for (name, scope) in [("all", TrainScope::All), ("decoder", TrainScope::Decoder)] {
        let mut envs: Vec<Counted> = (0..args.envs)
            .map(|_| {
                Ok(Counted {
                    env: sim::Env::new(TASK, sim::Params::default())?,
                    steps: 0,
                })
            })
            .collect::<Result<_>>()?;
        let episode_steps = envs[0].env.spec().max_episode_steps;
        let s = FinetuneSettings {
            envs: args.envs,
            minibatch: args.minibatch,
            update_epochs: args.update_epochs,
            critic_warmup: 0,
            ..Default::default()
        };
        let mut cfg = s.finetune_config(episode_steps.div_ceil(ck.net.config.horizon));
        cfg.scope = scope;
        let n = &ck.normalization;
        let mut ft = Finetuner::new(
            ck.net.clone(),
            &ck.ema,
            (n.obs_min.clone(), n.obs_max.clone()),
            (n.action_min.clone(), n.action_max.clone()),
            cfg.clone(),
            args.envs,
            false,
        )?;
        let mut tracker = EpisodeTracker::new(args.envs);
        let (mut rollout_s, mut update_s, mut iters) = (0.0f64, 0.0f64, 0u32);
        let started = Instant::now();
        while iters < args.iterations || started.elapsed().as_secs_f64() < args.seconds {
            let st = ft.iterate(&mut envs, &mut tracker)?;
            rollout_s += st.rollout_s;
            update_s += st.update_s;
            iters += 1;
        }
        let wall = started.elapsed().as_secs_f64();
        let env_steps: u64 = envs.iter().map(|e| e.steps).sum();
        // (sample, denoising index) pairs per epoch, times the epochs configured.
        let samples = (cfg.steps_per_iter * args.envs * ft.net.config.k_finetune) as f64
            * cfg.update_epochs as f64
            * f64::from(iters);
        let row = json!({
            "name": format!("hatch-{}envs-{name}", args.envs),
            "envs": args.envs,
            "scope": name,
            "env_steps_per_s": env_steps as f64 / wall,
            "rollout_env_steps_per_s": env_steps as f64 / rollout_s.max(1e-9),
            "update_samples_per_s": samples / update_s.max(1e-9),
            "iteration_s": wall / f64::from(iters),
        });
        println!(
            "scope {name:<7}: {iters} iterations, {env_steps} env steps, {:.1} s/iteration (rollout {:.1} s, update {:.1} s): {:.0} env steps/s end to end, rollout {:.0} env steps/s, update {:.0} samples/s",
            wall / f64::from(iters),
            rollout_s / f64::from(iters),
            update_s / f64::from(iters),
            row["env_steps_per_s"].as_f64().unwrap_or(0.0),
            row["rollout_env_steps_per_s"].as_f64().unwrap_or(0.0),
            row["update_samples_per_s"].as_f64().unwrap_or(0.0),
        );
        rows.push(row);
    }
    if args.json {
        println!("{}", json!({ "configs": rows, "cpu": cpu.json() }));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_finetune_runs_both_scopes_and_refuses_bad_arguments() {
        let args = BenchFinetuneArgs {
            seconds: 0.0,
            iterations: 1,
            envs: 2,
            minibatch: 64,
            update_epochs: 1,
            demos: 1,
            pretrain_epochs: 1,
            json: true,
        };
        bench_finetune(&args).expect("bench");
        assert!(
            bench_finetune(&BenchFinetuneArgs {
                iterations: 0,
                ..args
            })
            .is_err()
        );
    }
}
