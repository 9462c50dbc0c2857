//! `lsdppo probe`: the gradient probe of a fine-tuning state (train::dppo::probe) — does a
//! step along the gradient PPO follows do what the gradient promises, per parameter group
//! (decoder, spiking body, all), on the rollouts it came from and on fresh ones? A thin
//! command: load the state, build the task's environments, run the probe, print a table
//! and (with --json) the report as the last line. The state file is only read.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use train::dppo::{Finetuner, ProbeConfig, ProbeReport};

/// Arguments of `lsdppo probe`.
#[derive(Debug, Args)]
pub struct ProbeArgs {
    /// A fine-tuning state (`finetune.state` of a `lsdppo finetune` run folder, or the
    /// folder itself); its critic gives the advantages, so a state past the critic's
    /// warm-up is the meaningful one.
    #[arg(long)]
    pub state: PathBuf,
    /// The task the state was fine-tuned on.
    #[arg(long)]
    pub task: String,
    /// Environments per rollout [default: the state's].
    #[arg(long)]
    pub envs: Option<usize>,
    /// Seed of the two rollouts (keep it apart from the run's training seeds).
    #[arg(long, default_value_t = ProbeConfig::default().seed)]
    pub seed: u64,
    /// Step sizes relative to each group's weight norm, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = ProbeConfig::default().rel_steps)]
    pub steps: Vec<f64>,
    /// Independent rollouts whose gradients are compared (A and B are the first two);
    /// 3 or more give the signal estimate a standard error.
    #[arg(long, default_value_t = 2)]
    pub rollouts: usize,
    /// Discount of the advantages [default: the state's].
    #[arg(long)]
    pub gamma: Option<f32>,
    /// GAE λ of the advantages [default: the state's].
    #[arg(long)]
    pub gae_lambda: Option<f32>,
    /// A second GAE λ: each rollout's gradient is also computed with it, and the report
    /// says whether the two estimators' expected gradients agree (s_λ·s_λ₂ from cross
    /// products of different rollouts).
    #[arg(long)]
    pub cross_lambda: Option<f32>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `lsdppo probe`.
pub fn probe(args: &ProbeArgs) -> Result<()> {
    let path = if args.state.is_dir() {
        args.state.join("finetune.state")
    } else {
        args.state.clone()
    };
    let ft = Finetuner::load(&path).with_context(|| format!("reading {}", path.display()))?;
    let n = args.envs.unwrap_or_else(|| ft.n_envs());
    if n == 0 {
        bail!("--envs must be at least 1");
    }
    let mut envs = (0..n)
        .map(|_| sim::Env::new(&args.task, sim::Params::default()))
        .collect::<Result<Vec<_>, _>>()
        .with_context(|| format!("task {}", args.task))?;
    let od = envs[0].spec().obs_dim;
    if od != ft.obs_range.0.len() {
        bail!(
            "{} was fine-tuned on observations of {} values; task {} has {}",
            path.display(),
            ft.obs_range.0.len(),
            args.task,
            od
        );
    }
    let cfg = ProbeConfig {
        seed: args.seed,
        rel_steps: args.steps.clone(),
        rollouts: args.rollouts,
        gamma: args.gamma,
        lambda: args.gae_lambda,
        cross_lambda: args.cross_lambda,
        ..Default::default()
    };
    let cpu = crate::cpu::CpuInfo::detect();
    eprintln!("{}", cpu.line());
    let t0 = std::time::Instant::now();
    let report = ft.gradient_probe(&mut envs, &cfg, |what| {
        eprintln!("[{:6.1} s] {what}", t0.elapsed().as_secs_f64());
    })?;
    print!("{}", table(&report));
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

/// The report as a text table per group.
fn table(r: &ProbeReport) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "iteration {}: {} envs × {} chunk steps per rollout, {} pairs, γ {} λ {}; success per rollout (A, B, …) {}",
        r.iteration,
        r.envs,
        r.steps,
        r.pairs,
        r.gamma,
        r.lambda,
        r.success
            .iter()
            .map(|x| format!("{x:.3}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    for g in &r.groups {
        let _ = writeln!(
            s,
            "\n{} ({} weights, ‖θ‖ {:.3}): ‖g_A‖ {:.3e}, ‖g_B‖ {:.3e}, cos(g_A, g_B) {:.3}",
            g.name, g.params, g.weight_norm, g.grad_norm_a, g.grad_norm_b, g.cosine_ab
        );
        let sp = &g.spread;
        let _ = writeln!(
            s,
            "  over {} rollouts: ‖s‖² {:.3e}{}, noise ‖n‖² {:.3e}, cos {:.3} ± {:.3}; pairs for signal = noise: {}",
            sp.rollouts,
            sp.signal_sq,
            sp.signal_sq_se
                .map_or(String::new(), |e| format!(" ± {e:.1e}")),
            sp.noise_sq,
            sp.cosine_mean,
            sp.cosine_sd,
            sp.pairs_for_unit_snr
                .map_or("— (no positive signal)".to_string(), |n| format!(
                    "{n:.3e}"
                ))
        );
        if let Some(c) = &g.cross {
            let _ = writeln!(
                s,
                "  against λ {}: its ‖s‖² {:.3e}{}, s_λ·s_λ₂ {:.3e}{}, cosine of the expected gradients {}",
                c.lambda,
                c.spread.signal_sq,
                c.spread
                    .signal_sq_se
                    .map_or(String::new(), |e| format!(" ± {e:.1e}")),
                c.dot,
                c.dot_se.map_or(String::new(), |e| format!(" ± {e:.1e}")),
                c.cosine
                    .map_or("— (a signal not positive)".to_string(), |x| format!(
                        "{x:.3}"
                    ))
            );
        }
        let _ = writeln!(
            s,
            "  {:>8} {:>10} {:>10} {:>10} {:>8} {:>10} {:>10} {:>10} {:>10} {:>8}",
            "ρ",
            "gain A",
            "back A",
            "pred. A",
            "FD/pred",
            "gain B",
            "back B",
            "pred. B",
            "KL A",
            "changed"
        );
        for p in &g.points {
            let _ = writeln!(
                s,
                "  {:>8.0e} {:>10.2e} {:>10.2e} {:>10.2e} {:>8.3} {:>10.2e} {:>10.2e} {:>10.2e} {:>10.2e} {:>8.3}",
                p.rel_step,
                p.gain_a,
                p.gain_a_back,
                p.predicted_a,
                p.fd_ratio_a,
                p.gain_b,
                p.gain_b_back,
                p.predicted_b,
                p.kl_a,
                p.changed_a
            );
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_state_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("lsdppo-probe-{}", std::process::id()));
        let args = ProbeArgs {
            state: dir.join("nothing-here.state"),
            task: "hatch".into(),
            envs: None,
            seed: 0,
            steps: vec![1e-4],
            rollouts: 2,
            gamma: None,
            gae_lambda: None,
            cross_lambda: None,
            json: false,
        };
        let e = format!("{:#}", probe(&args).expect_err("no state"));
        assert!(e.contains("nothing-here.state"), "{e}");
    }
}
