//! Measures the task experts: success rate, episode length, QP solve times and modes over
//! seeded attempts, through the same generation path the demonstrations use.
//!
//! `cargo run -p expert --release --example expert_sweep -- <task|all> [attempts] [noise]`
//! sweeps; `... -- trace <task> <attempt> [noise] [base_seed]` prints one attempt's phases;
//! `... -- gen <task>` times the generation of 200 demonstrations;
//! `... -- seeds <task|all> [attempts] [noise] [first_seed] [last_seed]` runs `attempts`
//! attempts under each base seed (default 100 attempts, noise 0.1, seeds 0–9) and prints
//! the per-seed success table with the phases the failures ended in. `RELEASE_NOISE=S` in
//! the environment sets the std of the noise in the delicate phases (default 0).

use expert::generate::{GenConfig, Outcome, attempt_seed, run_attempt, run_attempt_traced};
use rayon::prelude::*;

fn trace(task: &str, index: usize, noise: f32, base: u64) {
    let mut cfg = GenConfig::new(task);
    cfg.seed = base;
    cfg.noise = noise;
    cfg.release_noise = release_noise();
    let mut last = "";
    let all = std::env::var("ALL").is_ok();
    let round = |v: &[f32], s: f32| v.iter().map(|x| (x * s).round() / s).collect::<Vec<_>>();
    let a = run_attempt_traced(&cfg, index, &mut |s| {
        if s.phase != last || s.t % 20 == 0 || all {
            last = s.phase;
            println!(
                "t {} phase {} stage {} r {:.3} a {:?} obs {:?}",
                s.t,
                s.phase,
                s.step.info.stage,
                s.step.reward,
                round(s.clean, 100.0),
                round(&s.step.obs[..s.step.obs.len().min(40)], 1000.0)
            );
        }
    })
    .expect("attempt");
    println!(
        "seed {} mode {}: {:?} after {} steps, final phase {}",
        attempt_seed(base, index),
        a.mode,
        a.outcome,
        a.episode.len(),
        a.final_phase
    );
}

/// The std of the noise in the expert's delicate phases: `RELEASE_NOISE` in the
/// environment, 0 (the generator's default) without it.
fn release_noise() -> f32 {
    std::env::var("RELEASE_NOISE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0)
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Success per base seed, with the phases failed attempts ended in; returns the lowest
/// success rate over the seeds.
fn seeds(task: &str, attempts: usize, noise: f32, seeds: std::ops::RangeInclusive<u64>) -> f64 {
    let mut worst = 1.0f64;
    let mut total = (0usize, 0usize);
    for base in seeds {
        let mut cfg = GenConfig::new(task);
        cfg.seed = base;
        cfg.noise = noise;
        cfg.release_noise = release_noise();
        let results: Vec<_> = (0..attempts)
            .into_par_iter()
            .map(|i| run_attempt(&cfg, i).expect("attempt"))
            .collect();
        let ok = results
            .iter()
            .filter(|a| a.outcome == Outcome::Success)
            .count();
        let mut failed: Vec<(String, usize)> = Vec::new();
        for a in results.iter().filter(|a| a.outcome != Outcome::Success) {
            let what = match a.outcome {
                Outcome::QpFailure => format!("qp-failure/{}", a.final_phase),
                _ => format!("timeout/{}", a.final_phase),
            };
            match failed.iter_mut().find(|(w, _)| *w == what) {
                Some((_, c)) => *c += 1,
                None => failed.push((what, 1)),
            }
        }
        failed.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let failed_at: Vec<String> = results
            .iter()
            .filter(|a| a.outcome != Outcome::Success)
            .map(|a| a.index.to_string())
            .collect();
        let rate = ok as f64 / attempts as f64;
        worst = worst.min(rate);
        total.0 += ok;
        total.1 += attempts;
        println!(
            "| {task} | {base} | {ok}/{attempts} | {rate:.2} | {} | {} |",
            failed
                .iter()
                .map(|(w, c)| format!("{w} {c}"))
                .collect::<Vec<_>>()
                .join(", "),
            failed_at.join(" ")
        );
    }
    println!(
        "{task}: lowest {worst:.2}, pooled {}/{} ({:.3})",
        total.0,
        total.1,
        total.0 as f64 / total.1 as f64
    );
    worst
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    if arg(0) == Some("seeds") {
        let which = arg(1).unwrap_or("all");
        let attempts = arg(2).and_then(|s| s.parse().ok()).unwrap_or(100);
        let noise = arg(3).and_then(|s| s.parse().ok()).unwrap_or(0.1);
        let first = arg(4).and_then(|s| s.parse().ok()).unwrap_or(0);
        let last = arg(5).and_then(|s| s.parse().ok()).unwrap_or(9);
        let tasks: Vec<&str> = if which == "all" {
            sim::TASK_NAMES.to_vec()
        } else {
            vec![which]
        };
        println!(
            "| task | base seed | successes | rate | failures (outcome/phase count) | failed attempts |"
        );
        println!("|---|---|---|---|---|---|");
        let mut worst = Vec::new();
        for task in tasks {
            worst.push((task, seeds(task, attempts, noise, first..=last)));
        }
        for (task, w) in worst {
            println!("{task}: lowest per-seed success {w:.2}");
        }
        return;
    }
    if arg(0) == Some("trace") {
        let task = arg(1).unwrap_or("stow");
        let index = arg(2).and_then(|s| s.parse().ok()).unwrap_or(0);
        let noise = arg(3).and_then(|s| s.parse().ok()).unwrap_or(0.0);
        let base = arg(4).and_then(|s| s.parse().ok()).unwrap_or(0);
        trace(task, index, noise, base);
        return;
    }
    if arg(0) == Some("gen") {
        // 200 successful demonstrations with the defaults (noise 0.1, ≤ 1000 attempts).
        let task = arg(1).unwrap_or("hatch");
        let cfg = GenConfig::new(task);
        let g = expert::generate(&cfg, &|_, _| {}).expect("generate");
        println!(
            "{task}: {} demonstrations from {} attempts in {:.1} s on {} threads",
            g.episodes.len(),
            g.attempts,
            g.seconds,
            rayon_threads()
        );
        return;
    }
    let which = arg(0).unwrap_or("all");
    let attempts: usize = arg(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    let noise: f32 = arg(2).and_then(|s| s.parse().ok()).unwrap_or(0.1);
    let tasks: Vec<&str> = if which == "all" {
        sim::TASK_NAMES.to_vec()
    } else {
        vec![which]
    };
    for task in tasks {
        let mut cfg = GenConfig::new(task);
        cfg.episodes = attempts;
        cfg.max_attempts = attempts;
        cfg.noise = noise;
        cfg.release_noise = release_noise();
        let g = expert::generate(&cfg, &|_, _| {}).expect("generate");
        println!(
            "{task}: noise {noise} success {}/{} ({:.1} %), timeouts {}, qp failures {}, mean length {:.1}, qp median {:.1} us p99 {:.1} us, {:.1} s, modes {:?}",
            g.successes,
            g.attempts,
            100.0 * g.successes as f64 / g.attempts as f64,
            g.timeouts,
            g.qp_failures,
            g.mean_length,
            g.qp_solve_us_median,
            g.qp_solve_us_p99,
            g.seconds,
            g.modes
        );
    }
}
