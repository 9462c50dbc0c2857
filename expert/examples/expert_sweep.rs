//! Measures the task experts: success rate, episode length, QP solve times and modes over
//! seeded attempts, through the same generation path the demonstrations use.
//!
//! `cargo run -p expert --release --example expert_sweep -- <task|all> [attempts] [noise]`
//! sweeps; `... -- trace <task> <attempt> [noise]` prints one attempt's phases;
//! `... -- gen <task>` times the generation of 200 demonstrations.

use expert::generate::{GenConfig, attempt_seed};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn trace(task: &str, index: usize, noise: f32) {
    let mut env = sim::Env::new(task, sim::Params::default()).expect("env");
    let seed = attempt_seed(0, index);
    let mut obs = env.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0e11_0e11_0e11_0e11);
    let mut ex = expert::make_expert(task).expect("expert");
    ex.reset(&env, &obs, &mut rng);
    println!("mode {}", ex.mode());
    let mut last = "";
    for t in 0..env.spec().max_episode_steps {
        let a = match ex.act(&env, &obs) {
            Ok(a) => a,
            Err(e) => {
                println!("t {t} error {e}");
                return;
            }
        };
        let mut exec = a;
        if noise > 0.0 {
            use rand::Rng;
            for v in exec.iter_mut().take(6) {
                let g: f32 = rng.random_range(-1.7..1.7);
                *v = (*v + noise * g).clamp(-1.0, 1.0);
            }
        }
        let s = env.step(&exec).expect("step");
        if ex.phase() != last || t % 20 == 0 || std::env::var("ALL").is_ok() {
            last = ex.phase();
            println!(
                "t {t} phase {} stage {} r {:.3} a {:?} obs {:?}",
                ex.phase(),
                s.info.stage,
                s.reward,
                a.map(|v| (v * 100.0).round() / 100.0),
                &s.obs[..s.obs.len().min(40)]
                    .iter()
                    .map(|v| (v * 1000.0).round() / 1000.0)
                    .collect::<Vec<_>>()
            );
        }
        obs = s.obs;
        if s.success {
            println!("success at {t}");
            return;
        }
    }
    println!("timeout in phase {}", ex.phase());
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize| args.get(i).map(String::as_str);
    if arg(0) == Some("trace") {
        let task = arg(1).unwrap_or("stow");
        let index = arg(2).and_then(|s| s.parse().ok()).unwrap_or(0);
        let noise = arg(3).and_then(|s| s.parse().ok()).unwrap_or(0.0);
        trace(task, index, noise);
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
