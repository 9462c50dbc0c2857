//! `lsdppo bench sim` and `lsdppo plot-episode`: simulator throughput and a picture of an
//! episode's end-effector and object paths (drawn by `report::plot`). Not for simulation
//! logic — that is `sim` — nor for drawing.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::json;
use sim::{Dataset, Params, TASK_NAMES};

/// The trajectory figure of `lsdppo plot-episode` and `lsdppo report`.
use report::plot::episode_svg;

/// Arguments of `lsdppo bench sim`.
#[derive(Debug, Clone, Args)]
pub struct BenchSimArgs {
    /// Tasks to measure (default: all five).
    #[arg(long = "task")]
    pub tasks: Vec<String>,
    /// Control steps per measurement (per environment for the VecEnv run).
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Threads (and environments) of the VecEnv run.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Episode length during the measurement, control steps (resets are part of the cost).
    #[arg(long, default_value_t = 200)]
    pub episode: usize,
    /// End with one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `lsdppo bench sim`: control steps per second per task with random actions, one
/// environment on one thread and a `VecEnv` on `threads` threads.
pub fn bench_sim(args: &BenchSimArgs) -> Result<()> {
    let params = Params::default();
    let cpu = crate::cpu::CpuInfo::detect();
    println!("{}", cpu.line());
    let tasks: Vec<String> = if args.tasks.is_empty() {
        TASK_NAMES.iter().map(|t| (*t).to_owned()).collect()
    } else {
        args.tasks.clone()
    };
    println!(
        "sim bench: dt {} s, {} substeps per control step ({} Hz control), {} solver iterations, {} steps",
        params.dt,
        params.substeps,
        (1.0 / params.control_dt()).round(),
        params.solver_iterations,
        args.steps
    );
    println!(
        "{:<8} {:>14} {:>22}",
        "task",
        "steps/s (1 env)",
        format!("steps/s (VecEnv, {} thr)", args.threads)
    );
    let mut rows = Vec::new();
    for task in &tasks {
        let t = sim::bench::measure(task, &params, args.steps, args.threads, args.episode)
            .with_context(|| format!("benchmarking `{task}`"))?;
        println!(
            "{:<8} {:>14.0} {:>22.0}",
            t.task, t.steps_per_s, t.vec_steps_per_s
        );
        rows.push(json!({
            "task": t.task,
            "steps_per_s": t.steps_per_s,
            "vec_threads": t.vec_threads,
            "vec_steps_per_s": t.vec_steps_per_s,
        }));
    }
    if args.json {
        let dt = (f64::from(params.dt) * 1e9).round() / 1e9;
        let out =
            json!({ "dt": dt, "substeps": params.substeps, "tasks": rows, "cpu": cpu.json() });
        println!("{out}");
    }
    Ok(())
}

/// Arguments of `lsdppo plot-episode`.
#[derive(Debug, Clone, Args)]
pub struct PlotEpisodeArgs {
    /// Dataset file to take the episode from.
    #[arg(long, conflicts_with = "task")]
    pub dataset: Option<PathBuf>,
    /// Index of the episode in the dataset.
    #[arg(long, default_value_t = 0)]
    pub episode: usize,
    /// Instead of a dataset: record a random-action episode of this task.
    #[arg(long)]
    pub task: Option<String>,
    /// Reset seed of the random-action episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Control steps of the random-action episode.
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    /// Output SVG file.
    #[arg(long, default_value = "runs/episode.svg")]
    pub out: PathBuf,
    /// End with one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `lsdppo plot-episode`: writes an SVG with three orthogonal views of the
/// end-effector and object paths.
pub fn plot_episode(args: &PlotEpisodeArgs) -> Result<()> {
    let ep = match (&args.dataset, &args.task) {
        (Some(path), _) => {
            let d = Dataset::read(path, None)?;
            let n = d.episodes.len();
            d.episodes.into_iter().nth(args.episode).with_context(|| {
                format!("episode {} requested, the dataset has {n}", args.episode)
            })?
        }
        (None, Some(task)) => {
            sim::bench::random_episode(task, &Params::default(), args.seed, args.steps)?
        }
        (None, None) => bail!("give --dataset FILE or --task NAME"),
    };
    let svg = episode_svg(&ep);
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    train::export::write_atomic(&args.out, svg.as_bytes())?;
    println!(
        "{}: task {}, seed {}, {} steps, success {} → {}",
        if args.dataset.is_some() {
            "dataset episode"
        } else {
            "random-action episode"
        },
        ep.task,
        ep.seed,
        ep.len(),
        ep.succeeded(),
        args.out.display()
    );
    if args.json {
        let out = json!({
            "task": ep.task, "seed": ep.seed, "steps": ep.len(),
            "success": ep.succeeded(), "svg": args.out.display().to_string(),
        });
        println!("{out}");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_episode_writes_an_svg_with_both_paths() {
        let dir = std::env::temp_dir().join(format!("sim-cmds-{}", std::process::id()));
        let out = dir.join("ep.svg");
        let args = PlotEpisodeArgs {
            dataset: None,
            episode: 0,
            task: Some("stow".into()),
            seed: 3,
            steps: 30,
            out: out.clone(),
            json: true,
        };
        plot_episode(&args).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.starts_with("<svg"));
        assert_eq!(
            report::plot::series_lines(&svg),
            6,
            "two paths in three views"
        );
        // steelblue and darkorange, as plotters writes them.
        assert!(svg.contains("#4682B4") && svg.contains("#FF8C00"));
    }

    #[test]
    fn bench_sim_runs_and_rejects_unknown_tasks() {
        let args = BenchSimArgs {
            tasks: vec!["panel".into()],
            steps: 10,
            threads: 2,
            episode: 5,
            json: true,
        };
        bench_sim(&args).unwrap();
        let bad = BenchSimArgs {
            tasks: vec!["door".into()],
            ..args
        };
        let e = bench_sim(&bad).unwrap_err();
        assert!(format!("{e:#}").contains("valid task names"), "{e:#}");
    }
}
