//! `lsdppo demos` and `lsdppo export-npz`: generate expert demonstrations into a dataset
//! file with a progress bar and a JSON summary, and convert a dataset to DPPO's npz
//! layout. Not for the expert logic (see the `expert` crate).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use expert::{GenConfig, generate};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use sim::Dataset;

/// Arguments of `lsdppo demos`.
#[derive(Debug, Args)]
pub struct DemosArgs {
    /// Task name: hatch, stow, cap, panel or drawer.
    #[arg(long)]
    pub task: String,
    /// Successful demonstrations to record.
    #[arg(long, default_value_t = 200)]
    pub episodes: usize,
    /// Base seed of the attempts (env resets and expert modes derive from it).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output dataset file (default `data/<task>.demos`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Std of the DART noise added to executed motion actions (labels stay clean).
    #[arg(long, default_value_t = 0.1)]
    pub noise: f32,
    /// Std of the noise while the expert settles or releases a free object (default 0:
    /// the clean action there, since `--noise`-sized pushes kick the object away).
    #[arg(long, default_value_t = 0.0)]
    pub release_noise: f32,
    /// Fail once this many attempts ran (a bound on the work; it never changes which
    /// episodes are recorded).
    #[arg(long, default_value_t = 2000)]
    pub max_attempts: usize,
    /// Tries per episode: a failed try is repeated with the episode's next seed.
    #[arg(long, default_value_t = 10)]
    pub retries: usize,
    /// Generate only slice I of N (0-based) of the `--episodes` run: episodes
    /// [E·I/N, E·(I+1)/N). `lsdppo merge-demos` joins the N shards into the file the
    /// unsharded run writes.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Record only these expert modes, comma-separated (default: every mode, each drawn
    /// with equal probability; the names are in the `modes` of `--json`, e.g. `front/near`).
    #[arg(long, value_delimiter = ',', value_name = "MODE,...")]
    pub modes: Vec<String>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo demos`.
pub fn demos(args: &DemosArgs) -> Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("data/{}.demos", args.task)));
    if out.exists() && !args.force {
        bail!("{} exists; pass --force to replace it", out.display());
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let shard = args
        .shard
        .as_deref()
        .map(|s| sim::record::ShardInfo::parse(s, args.episodes))
        .transpose()?;
    let wanted = shard.map_or(args.episodes, |s| s.range().len());
    let mut cfg = GenConfig::new(&args.task);
    cfg.episodes = args.episodes;
    cfg.seed = args.seed;
    cfg.noise = args.noise;
    cfg.release_noise = args.release_noise;
    cfg.max_attempts = args.max_attempts;
    cfg.retries = args.retries;
    cfg.shard = shard;
    cfg.modes = args.modes.clone();
    let bar = ProgressBar::new(wanted as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} demos {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(args.task.clone());
    let progress = |attempts: usize, successes: usize| {
        bar.set_position(successes.min(wanted) as u64);
        bar.set_message(format!("{attempts} attempts"));
    };
    let run = || generate(&cfg, &progress);
    let result = match args.threads {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()?
            .install(run),
        None => run(),
    };
    bar.finish_and_clear();
    let g = result?;
    if g.episodes.len() < wanted {
        bail!(
            "only {} of {wanted} demonstrations succeeded in {} attempts ({} episodes failed all {} tries; {} timeouts, {} QP failures); nothing written",
            g.episodes.len(),
            g.attempts,
            g.exhausted,
            args.retries,
            g.timeouts,
            g.qp_failures
        );
    }
    let spec = sim::Env::new(&args.task, cfg.params.clone())?
        .spec()
        .clone();
    let mut data = Dataset::new(spec, g.episodes.clone())?;
    data.generator = Some(sim::record::Generator {
        source: format!("lsdppo demos (expert crate {})", env!("CARGO_PKG_VERSION")),
        seed: args.seed,
        noise: args.noise,
        attempts: g.attempts,
        successes: g.successes,
        retries: Some(args.retries),
        shard,
    });
    data.seal()?;
    data.write(&out)?;
    let rate = g.successes as f64 / g.attempts.max(1) as f64;
    println!(
        "{}: {} demonstrations from {} attempts (success rate {:.1} %, {} timeouts, {} QP failures), mean length {:.1}, mean return {:.2}",
        args.task,
        g.episodes.len(),
        g.attempts,
        100.0 * rate,
        g.timeouts,
        g.qp_failures,
        g.mean_length,
        g.mean_return
    );
    println!(
        "QP solve median {:.0} µs, p99 {:.0} µs; modes {:?}; {:.1} s; written to {}",
        g.qp_solve_us_median,
        g.qp_solve_us_p99,
        g.modes,
        g.seconds,
        out.display()
    );
    if args.json {
        println!(
            "{}",
            json!({
                "task": args.task, "attempts": g.attempts, "successes": g.successes, "success_rate": rate,
                "mean_length": g.mean_length, "mean_return": g.mean_return,
                "qp_solve_us_median": g.qp_solve_us_median, "qp_solve_us_p99": g.qp_solve_us_p99,
                "seconds": g.seconds, "out": out.display().to_string(),
                "timeouts": g.timeouts, "qp_failures": g.qp_failures, "noise": args.noise,
                "retries": args.retries,
                "shard": shard.map(|s| json!({"index": s.index, "count": s.count, "episodes": s.episodes,
                                             "first_episode": s.range().start, "len": s.range().len()})),
                "modes": g.modes.iter().map(|(m, c)| json!({"mode": m, "episodes": c})).collect::<Vec<_>>(),
            })
        );
    }
    Ok(())
}

/// Arguments of `lsdppo export-npz`.
#[derive(Debug, Args)]
pub struct ExportNpzArgs {
    /// A dataset written by `lsdppo demos`.
    #[arg(long)]
    pub demos: PathBuf,
    /// Output directory for train.npz and normalization.npz.
    #[arg(long)]
    pub out: PathBuf,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo export-npz`.
pub fn export_npz(args: &ExportNpzArgs) -> Result<()> {
    let data = Dataset::read(&args.demos, None)?;
    let (train, norm) = expert::npz::export_dppo(&data, Path::new(&args.out))?;
    let steps: usize = data.episodes.iter().map(|e| e.actions.len()).sum();
    println!(
        "{} episodes, {steps} steps of task {} → {} and {}",
        data.episodes.len(),
        data.spec.name,
        train.display(),
        norm.display()
    );
    if args.json {
        println!(
            "{}",
            json!({"episodes": data.episodes.len(), "steps": steps, "train": train.display().to_string(),
                   "normalization": norm.display().to_string()})
        );
    }
    Ok(())
}

/// Arguments of `lsdppo merge-demos`.
#[derive(Debug, Args)]
pub struct MergeDemosArgs {
    /// The shard files (`lsdppo demos --shard I/N` outputs), in any order.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Output dataset file.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo merge-demos`.
pub fn merge_demos(args: &MergeDemosArgs) -> Result<()> {
    if args.out.exists() && !args.force {
        bail!("{} exists; pass --force to replace it", args.out.display());
    }
    if args.shards.iter().any(|p| p == &args.out) {
        bail!("--out {} is also one of the shards", args.out.display());
    }
    let parts = args
        .shards
        .iter()
        .map(|p| Dataset::read(p, None))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let merged = Dataset::merge_shards(parts)?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    merged.write(&args.out)?;
    let steps: usize = merged.episodes.iter().map(|e| e.actions.len()).sum();
    let g = merged.generator.as_ref();
    println!(
        "{} shards of task {} → {} episodes, {steps} steps, written to {}",
        args.shards.len(),
        merged.spec.name,
        merged.episodes.len(),
        args.out.display()
    );
    if args.json {
        println!(
            "{}",
            json!({"task": merged.spec.name, "shards": args.shards.len(), "episodes": merged.episodes.len(),
                   "steps": steps, "attempts": g.map(|g| g.attempts), "successes": g.map(|g| g.successes),
                   "out": args.out.display().to_string()})
        );
    }
    Ok(())
}
