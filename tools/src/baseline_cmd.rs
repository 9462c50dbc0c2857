//! `lsdppo baseline gbc|ppo|gppo`: trains the Gaussian baselines of Table II (behaviour
//! cloning, PPO from scratch, PPO from a GBC checkpoint) and evaluates them like every
//! other method (same episodes, seeds and `eval.json` shape, MACs priced by infer-core's
//! energy presets), so `lsdppo report` can set them beside the diffusion policies. The
//! run folder (state, metrics trimmed on resume, time budget) is `train::run::RunDir`, as
//! for `lsdppo finetune`; `ppo`/`gppo` settings may come from `--config FILE.toml`. Not
//! for the mathematics (see `train::gbc` and `train::gauss_ppo`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use serde::Deserialize;
use train::eval::{Backend, EvalConfig};
use train::export::write_atomic;
use train::gbc::{GbcCheckpoint, GbcConfig};
use train::run::{Budget, RunDir};

use crate::finetune_cmd::settings::{config_or_default, lay_flags, read_toml};

/// The state file of a PPO or GPPO run.
const PPO_STATE: &str = "ppo.state";

/// Which baseline to run.
#[derive(Debug, Subcommand)]
pub enum BaselineCommand {
    /// Gaussian behaviour cloning (MLP mean and log-std of the action chunk).
    Gbc(GbcArgs),
    /// PPO from scratch with a Gaussian policy of the same chunks.
    Ppo(PpoArgs),
    /// GPPO: PPO starting from a GBC checkpoint.
    Gppo(PpoArgs),
}

/// Arguments of `lsdppo baseline ppo|gppo`. Every flag but --config, --eval-only,
/// --resume and --json may instead be a key of the --config file (the flag's name with
/// `_` for `-`); a flag on the command line overrides the file.
#[derive(Debug, Default, Args)]
pub struct PpoArgs {
    /// TOML file of settings: every flag but --config, --eval-only, --resume and --json is a
    /// key named like it (`actor_lr = 3e-5`, `max_minutes = 20`); unknown keys are refused;
    /// flags given here override the file (configs/ppo.toml, configs/gppo.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Task (ppo; gppo takes it from the GBC checkpoint).
    #[arg(long)]
    pub task: Option<String>,
    /// GBC checkpoint to start from (gppo).
    #[arg(long)]
    pub gbc: Option<PathBuf>,
    /// Run directory (ppo.state, metrics.jsonl, eval.json, episode.demos; required, here
    /// or in --config).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// PPO iterations (one episode per environment each) [default: 100].
    #[arg(long)]
    pub iterations: Option<u32>,
    /// Parallel environments [default: 16].
    #[arg(long)]
    pub envs: Option<usize>,
    /// Actor learning rate [default: 3e-4].
    #[arg(long)]
    pub actor_lr: Option<f32>,
    /// Critic-only iterations first [default: 0].
    #[arg(long)]
    pub critic_warmup: Option<u32>,
    /// Stop after the iteration that passes this many minutes (state saved; --resume).
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Seed [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Evaluation episodes at the end (0: none) [default: 100].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Evaluation: act with the mean chunk or a seeded draw from the Gaussian
    /// [default: mean].
    #[arg(long, value_enum)]
    pub act: Option<ActArg>,
    /// Only evaluate the ppo.state already in --out (rewrites its eval.json).
    #[arg(long, conflicts_with = "resume")]
    pub eval_only: bool,
    /// Base seed of the evaluation episodes [default: 1].
    #[arg(long)]
    pub eval_seed: Option<u64>,
    /// Continue the state in --out.
    #[arg(long)]
    pub resume: bool,
    /// Print one JSON object (the evaluation) as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The settings of a PPO or GPPO run: the keys of its --config file, with the defaults.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpoSettings {
    /// Task.
    pub task: Option<String>,
    /// GBC checkpoint (gppo).
    pub gbc: Option<PathBuf>,
    /// Run directory (required).
    pub out: Option<PathBuf>,
    /// PPO iterations.
    pub iterations: u32,
    /// Parallel environments.
    pub envs: usize,
    /// Actor learning rate.
    pub actor_lr: f32,
    /// Critic-only iterations first.
    pub critic_warmup: u32,
    /// Wall-clock limit of one invocation, minutes.
    pub max_minutes: Option<f64>,
    /// Seed.
    pub seed: u64,
    /// Evaluation episodes.
    pub episodes: usize,
    /// How the policy acts in evaluation.
    pub act: ActArg,
    /// Base seed of the evaluation episodes.
    pub eval_seed: u64,
}

impl Default for PpoSettings {
    fn default() -> Self {
        Self {
            task: None,
            gbc: None,
            out: None,
            iterations: 100,
            envs: 16,
            actor_lr: 3e-4,
            critic_warmup: 0,
            max_minutes: None,
            seed: 0,
            episodes: 100,
            act: ActArg::Mean,
            eval_seed: 1,
        }
    }
}

impl PpoSettings {
    /// Reads a config file (every key optional, unknown keys refused).
    pub fn from_file(path: &Path) -> Result<Self> {
        read_toml(path)
    }

    /// The file of `--config` (or the defaults) with the flags given laid over it.
    pub fn of_args(args: &PpoArgs) -> Result<Self> {
        let mut s: Self = config_or_default(args.config.as_deref())?;
        lay_flags!(s, args;
            iterations, envs, actor_lr, critic_warmup, seed, episodes, act, eval_seed;
            task, gbc, out, max_minutes);
        Ok(s)
    }
}

/// How a Gaussian policy (GBC, PPO, GPPO) acts in evaluation (`--act`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActArg {
    /// The Gaussian's mean chunk.
    #[default]
    Mean,
    /// A seeded draw from the Gaussian per chunk.
    Sample,
}

impl ActArg {
    fn mode(self) -> train::gbc::ActMode {
        match self {
            Self::Mean => train::gbc::ActMode::Mean,
            Self::Sample => train::gbc::ActMode::Sample,
        }
    }
}

/// Arguments of `lsdppo baseline gbc`.
#[derive(Debug, Args)]
pub struct GbcArgs {
    /// Demonstrations (`lsdppo demos`).
    #[arg(long, required_unless_present = "eval_only")]
    pub demos: Option<PathBuf>,
    /// Run directory (gbc.ckpt, metrics.jsonl, loss.svg, eval.json, episode.demos).
    #[arg(long)]
    pub out: PathBuf,
    /// Training epochs.
    #[arg(long, default_value_t = 100)]
    pub epochs: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Seed of initialisation and batching.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluation episodes (0: train only).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Base seed of the evaluation episodes.
    #[arg(long, default_value_t = 1)]
    pub eval_seed: u64,
    /// Replace an existing gbc.ckpt in --out.
    #[arg(long)]
    pub force: bool,
    /// Evaluation: act with the mean chunk or a seeded draw from the Gaussian.
    #[arg(long, value_enum, default_value_t = ActArg::Mean)]
    pub act: ActArg,
    /// Only evaluate the gbc.ckpt already in --out (rewrites its eval.json).
    #[arg(long, conflicts_with_all = ["demos", "force"])]
    pub eval_only: bool,
    /// Print one JSON object (the evaluation) as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo baseline …`.
pub fn baseline(cmd: &BaselineCommand) -> Result<()> {
    match cmd {
        BaselineCommand::Gbc(args) => gbc(args),
        BaselineCommand::Ppo(args) => ppo(args, false),
        BaselineCommand::Gppo(args) => ppo(args, true),
    }
}

fn ppo(args: &PpoArgs, from_gbc: bool) -> Result<()> {
    let s = PpoSettings::of_args(args)?;
    let Some(out) = s.out.clone() else {
        bail!("--out is needed (as a flag or a config key)");
    };
    if s.envs == 0 || s.iterations == 0 {
        bail!("--envs and --iterations must be at least 1");
    }
    if !(s.actor_lr.is_finite() && s.actor_lr > 0.0) {
        bail!("--actor-lr must be a positive number");
    }
    let name = if from_gbc { "gppo" } else { "ppo" };
    if args.eval_only {
        if s.episodes == 0 {
            bail!("--eval-only needs --episodes ≥ 1");
        }
        let state = RunDir::at(&out).path(PPO_STATE);
        let ppo = train::gauss_ppo::GaussPpo::load(&state)
            .with_context(|| format!("--eval-only reads {}", state.display()))?;
        return evaluate_ppo(&ppo, &s, &out, name, args.json);
    }
    Budget::new(s.max_minutes)?;
    let dir = RunDir::create(&out)?;
    let state = dir.path(PPO_STATE);
    let mut ppo = if args.resume {
        let p = train::gauss_ppo::GaussPpo::load(&state)?;
        if p.n_envs() != s.envs {
            bail!("{} was run with --envs {}", state.display(), p.n_envs());
        }
        p
    } else {
        dir.check_fresh(PPO_STATE)?;
        new_ppo(&s, from_gbc)?
    };
    let mut envs: Vec<sim::Env> = (0..s.envs)
        .map(|_| sim::Env::new(&ppo.task, sim::Params::default()))
        .collect::<std::result::Result<_, _>>()?;
    let mut metrics = dir.metrics(args.resume.then_some(ppo.iteration))?;
    let pb = crate::train_cmds::bar(u64::from(s.iterations), &format!("{name} {}", ppo.task));
    pb.set_position(u64::from(ppo.iteration));
    let mut tracker = train::rl::EpisodeTracker::new(s.envs);
    let budget = Budget::new(s.max_minutes)?;
    while ppo.iteration < s.iterations && !budget.exhausted() {
        let st = ppo.iterate(&mut envs, &mut tracker)?;
        metrics.append(&st)?;
        ppo.save(&state)?;
        let r = &st.rl;
        pb.set_position(u64::from(r.iteration));
        pb.set_message(format!(
            "SR {:.2}, return {:.1}, KL {:.4}, std {:.3}",
            r.success_rate, r.avg_return, r.approx_kl, st.mean_std
        ));
    }
    pb.finish_and_clear();
    println!(
        "{}: {name} at iteration {} ({} MACs per chunk); state {}",
        ppo.task,
        ppo.iteration,
        ppo.macs(),
        state.display()
    );
    if s.episodes == 0 {
        return Ok(());
    }
    evaluate_ppo(&ppo, &s, &out, name, args.json)
}

/// A fresh PPO state: from scratch on --task, or GPPO from the --gbc checkpoint; one
/// episode per environment per iteration.
fn new_ppo(s: &PpoSettings, from_gbc: bool) -> Result<train::gauss_ppo::GaussPpo> {
    use train::gauss_ppo::{GaussPpo, PpoConfig};
    let mut cfg = PpoConfig {
        actor_lr: s.actor_lr,
        critic_warmup_iters: s.critic_warmup,
        seed: s.seed,
        ..Default::default()
    };
    if from_gbc {
        let path = s.gbc.as_ref().context("gppo needs --gbc <gbc.ckpt>")?;
        let ck = GbcCheckpoint::load(path)?;
        if let Some(t) = &s.task
            && *t != ck.task
        {
            bail!("--task {t} but {} is for `{}`", path.display(), ck.task);
        }
        let env = sim::Env::new(&ck.task, sim::Params::default())?;
        cfg.steps_per_iter = env.spec().max_episode_steps.div_ceil(ck.config.horizon);
        Ok(GaussPpo::from_gbc(&ck, s.envs, cfg))
    } else {
        let task = s.task.as_ref().context("ppo needs --task")?;
        let env = sim::Env::new(task, sim::Params::default())?;
        let spec = env.spec();
        let horizon = GbcConfig::default().horizon;
        cfg.steps_per_iter = spec.max_episode_steps.div_ceil(horizon);
        Ok(GaussPpo::from_scratch(
            task,
            spec.obs_dim,
            spec.action_dim,
            horizon,
            &GbcConfig::default().hidden,
            s.envs,
            cfg,
        ))
    }
}

fn evaluate_ppo(
    ppo: &train::gauss_ppo::GaussPpo,
    s: &PpoSettings,
    out: &Path,
    name: &str,
    json: bool,
) -> Result<()> {
    let cfg = EvalConfig {
        task: ppo.task.clone(),
        episodes: s.episodes,
        seed: s.eval_seed,
        backend: Backend::F32,
        max_episode_steps: None,
        end_on_success: false,
        mean_path: false,
    };
    let r = train::gauss_ppo::evaluate(ppo, &cfg, s.act.mode())?;
    finish_eval(&r, out, name, s.eval_seed, json)
}

/// Writes eval.json and episode.demos of a baseline run and prints the summary.
fn finish_eval(
    r: &train::eval::EvalResult,
    out: &std::path::Path,
    name: &str,
    seed: u64,
    json: bool,
) -> Result<()> {
    let line = crate::train_cmds::eval_json(r);
    write_atomic(&out.join("eval.json"), format!("{line}\n").as_bytes())?;
    crate::train_cmds::save_success(
        r,
        &out.join("episode.demos"),
        &format!("lsdppo baseline {name} --out {}", out.display()),
        seed,
    )?;
    println!("{}", crate::train_cmds::eval_line(r));
    if json {
        println!("{line}");
    }
    Ok(())
}

fn gbc(args: &GbcArgs) -> Result<()> {
    let ckpt = args.out.join("gbc.ckpt");
    if args.eval_only {
        if args.episodes == 0 {
            bail!("--eval-only needs --episodes ≥ 1");
        }
        let ck = GbcCheckpoint::load(&ckpt)
            .with_context(|| format!("--eval-only reads {}", ckpt.display()))?;
        let r = evaluate(&ck, args)?;
        return finish_eval(&r, &args.out, "gbc", args.eval_seed, args.json);
    }
    if ckpt.exists() && !args.force {
        bail!("{} exists; pass --force to retrain", ckpt.display());
    }
    let Some(demos) = &args.demos else {
        bail!("--demos is needed to train");
    };
    let data = sim::Dataset::read(demos, None)?;
    let dir = RunDir::create(&args.out)?;
    let cfg = GbcConfig {
        epochs: args.epochs,
        lr: args.lr,
        seed: args.seed,
        ..Default::default()
    };
    let pb = crate::train_cmds::bar(args.epochs as u64, &format!("gbc {}", data.spec.name));
    let ck = train::gbc::train(&data, &cfg, |e, loss| {
        pb.set_position(e as u64);
        pb.set_message(format!("NLL {loss:.4}"));
    })?;
    pb.finish_and_clear();
    ck.save(&ckpt)?;
    let mut metrics = dir.metrics(None)?;
    for (e, l) in ck.losses.iter().enumerate() {
        metrics.append(&serde_json::json!({"epoch": e + 1, "loss": l}))?;
    }
    let svg = report::plot::line_svg("GBC negative log-likelihood", "NLL", &ck.losses);
    write_atomic(&dir.path("loss.svg"), svg.as_bytes())?;
    println!(
        "{}: GBC trained for {} epochs on {} demonstrations, final NLL {:.4}, {} MACs per chunk; {}",
        ck.task,
        args.epochs,
        data.episodes.len(),
        ck.losses.last().copied().unwrap_or(f32::NAN),
        ck.net.macs(&ck.params),
        ckpt.display()
    );
    if args.episodes == 0 {
        return Ok(());
    }
    let r = evaluate(&ck, args)?;
    finish_eval(&r, &args.out, "gbc", args.eval_seed, args.json)
}

fn evaluate(ck: &GbcCheckpoint, args: &GbcArgs) -> Result<train::eval::EvalResult> {
    let cfg = EvalConfig {
        task: ck.task.clone(),
        episodes: args.episodes,
        seed: args.eval_seed,
        backend: Backend::F32,
        max_episode_steps: None,
        end_on_success: false,
        mean_path: false,
    };
    let mode = args.act.mode();
    eprintln!(
        "evaluating {} episodes of GBC ({mode:?}) on {}…",
        args.episodes, ck.task
    );
    Ok(train::gbc::evaluate(ck, &cfg, mode)?)
}

#[cfg(test)]
mod tests;
