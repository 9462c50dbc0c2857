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
    /// TOML file of settings: keys named like the flags (`actor_lr = 3e-5`); unknown keys
    /// are refused; flags override it.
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
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// The file of `--config` (or the defaults) with the flags given laid over it.
    pub fn of_args(args: &PpoArgs) -> Result<Self> {
        let mut s = match &args.config {
            Some(p) => Self::from_file(p)?,
            None => Self::default(),
        };
        macro_rules! set {
            ($($f:ident),* ; $($o:ident),*) => {
                $(if let Some(v) = &args.$f { s.$f = v.clone(); })*
                $(if let Some(v) = &args.$o { s.$o = Some(v.clone()); })*
            };
        }
        set!(iterations, envs, actor_lr, critic_warmup, seed, episodes, act, eval_seed;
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
    let svg = crate::quickstart::line_svg("GBC negative log-likelihood", "NLL", &ck.losses);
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
    };
    let mode = args.act.mode();
    eprintln!(
        "evaluating {} episodes of GBC ({mode:?}) on {}…",
        args.episodes, ck.task
    );
    Ok(train::gbc::evaluate(ck, &cfg, mode)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `baseline gbc` arguments for a tiny run: mean actions, evaluation seed 1.
    fn gbc_args(demos: PathBuf, out: PathBuf, epochs: usize, episodes: usize) -> GbcArgs {
        GbcArgs {
            demos: Some(demos),
            out,
            epochs,
            lr: 1e-3,
            seed: 0,
            episodes,
            eval_seed: 1,
            force: false,
            act: ActArg::Mean,
            eval_only: false,
            json: false,
        }
    }

    #[test]
    fn gbc_trains_and_evaluates_end_to_end_on_a_tiny_dataset() {
        let dir = std::env::temp_dir().join(format!("lsdppo-gbc-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("mkdir");
        // Two random-action episodes of the hatch task stand in for demonstrations.
        let data = crate::test_support::random_hatch_dataset(40);
        let demos = dir.join("d.demos");
        data.write(&demos).expect("write");
        let mut args = gbc_args(demos, dir.join("gbc"), 3, 2);
        gbc(&args).expect("train and evaluate");
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(args.out.join("eval.json")).expect("eval.json"),
        )
        .expect("json");
        assert_eq!(v["episodes"], 2);
        assert!(v["ann_energy_uj_per_chunk"].is_null());
        let ck = GbcCheckpoint::load(&args.out.join("gbc.ckpt")).expect("checkpoint");
        // Counted energy = the MACs of one forward pass per chunk at 4.6 pJ.
        let e = v["energy_uj_per_chunk"].as_f64().expect("energy");
        let want = ck.net.macs(&ck.params) as f64 * 4.6e-6;
        assert!((e - want).abs() < 1e-9 * want.max(1.0), "{e} vs {want}");
        // The report reads it like any other method.
        let entry = crate::report_cmd::read_entry("hatch", "gbc", &args.out.join("eval.json"))
            .expect("report entry");
        assert!(entry.ec.is_some());
        assert!(
            gbc(&args).is_err(),
            "an existing checkpoint is not overwritten"
        );
        // Re-evaluating the checkpoint with sampled actions: same episodes and energy,
        // different chunks (the mean and a draw differ), the checkpoint untouched.
        let before = std::fs::read(args.out.join("gbc.ckpt")).expect("ckpt");
        (args.eval_only, args.act, args.demos) = (true, ActArg::Sample, None);
        gbc(&args).expect("eval only");
        let s: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(args.out.join("eval.json")).expect("eval.json"),
        )
        .expect("json");
        assert_eq!(s["episodes"], 2);
        assert_eq!(s["energy_uj_per_chunk"], v["energy_uj_per_chunk"]);
        assert_ne!(s["avg_return"], v["avg_return"], "sampled chunks differ");
        assert_eq!(
            before,
            std::fs::read(args.out.join("gbc.ckpt")).expect("ckpt")
        );
        let obs = vec![0.0; ck.net.obs_dim];
        assert_eq!(ck.act_sampled(&obs, 5), ck.act_sampled(&obs, 5), "seeded");
        assert_ne!(ck.act_sampled(&obs, 5), ck.act(&obs));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// `baseline ppo|gppo` arguments for a tiny run on hatch: 2 iterations of 2 envs, 2
    /// evaluation episodes.
    fn ppo_args(out: PathBuf, gbc: Option<PathBuf>) -> PpoArgs {
        PpoArgs {
            task: Some("hatch".into()),
            gbc,
            out: Some(out),
            iterations: Some(2),
            envs: Some(2),
            episodes: Some(2),
            ..Default::default()
        }
    }

    #[test]
    fn a_resumed_ppo_run_drops_metrics_lines_its_state_does_not_hold() {
        let dir = std::env::temp_dir().join(format!("lsdppo-ppo-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut a = ppo_args(dir.clone(), None);
        (a.iterations, a.episodes) = (Some(1), Some(0));
        ppo(&a, false).expect("first run");
        // A line of an iteration the state does not hold, as after a crash between the
        // metrics line and the state save.
        let m = dir.join("metrics.jsonl");
        let mut text = std::fs::read_to_string(&m).expect("metrics");
        text.push_str("{\"iteration\":7,\"success_rate\":0.0,\"avg_return\":0.0}\n");
        std::fs::write(&m, text).expect("write");
        (a.iterations, a.resume) = (Some(2), true);
        ppo(&a, false).expect("resume");
        let its: Vec<u64> = std::fs::read_to_string(&m)
            .expect("metrics")
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).expect("json");
                v["iteration"].as_u64().expect("iteration")
            })
            .collect();
        assert_eq!(its, [1, 2], "no stale lines after a resume");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn ppo_and_gppo_train_and_evaluate_end_to_end() {
        let dir = std::env::temp_dir().join(format!("lsdppo-ppo-cmd-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("mkdir");
        let data = crate::test_support::random_hatch_dataset(40);
        let demos = dir.join("d.demos");
        data.write(&demos).expect("write");
        let g = gbc_args(demos, dir.join("gbc"), 2, 0);
        gbc(&g).expect("gbc");
        let args = |out: &str, gbc: Option<PathBuf>| ppo_args(dir.join(out), gbc);
        let read = |p: &std::path::Path| -> serde_json::Value {
            serde_json::from_str(&std::fs::read_to_string(p).expect("eval.json")).expect("json")
        };
        let p = args("ppo", None);
        ppo(&p, false).expect("ppo");
        // A GBC that is sure of itself: its log-std head sits at the clamp (std 0.007).
        let mut sure = GbcCheckpoint::load(&dir.join("gbc/gbc.ckpt")).expect("gbc");
        let (c, out_b) = (
            sure.net.chunk_len,
            sure.net.layers.last().expect("layers").b,
        );
        for r in c..2 * c {
            sure.params.tensors[out_b][(r, 0)] = -50.0;
        }
        sure.save(&dir.join("sure.ckpt")).expect("save");
        let gp = args("gppo", Some(dir.join("sure.ckpt")));
        let gp_out = gp.out.clone().expect("out");
        ppo(&gp, true).expect("gppo");
        // GPPO samples and scores with its std floored at GPPO_MIN_STD.
        let st = train::gauss_ppo::GaussPpo::load(&gp_out.join("ppo.state")).expect("state");
        let s =
            train::layers::Mat::from_fn(data.spec.obs_dim, 8, |i, j| ((i + 3 * j) as f32).sin());
        let floor = train::gauss_ppo::GPPO_MIN_STD.ln();
        let (_, own, _) = sure.net.forward(&sure.params, &s);
        assert!(own.max() < floor, "the GBC's own stds lie below the floor");
        let (_, ls, _) = st.net.forward(&st.params, &s);
        assert!(ls.iter().all(|&l| l >= floor - 1e-6), "min {}", ls.min());
        for (a, name) in [(&p, "ppo"), (&gp, "gppo")] {
            let a_out = a.out.clone().expect("out");
            let metrics = std::fs::read_to_string(a_out.join("metrics.jsonl")).expect("metrics");
            assert_eq!(metrics.lines().count(), 2, "{name}: one line per iteration");
            let v = read(&a_out.join("eval.json"));
            assert_eq!(v["episodes"], 2);
            let entry = crate::report_cmd::read_entry("hatch", name, &a_out.join("eval.json"))
                .expect("report entry");
            assert!(entry.ec.is_some(), "{name}: MACs priced");
        }
        // A second fresh run into the same folder is refused.
        assert!(ppo(&p, false).is_err());
        // Sampled re-evaluation of the saved state: same energy, other chunks.
        let p_out = p.out.clone().expect("out");
        let mean = read(&p_out.join("eval.json"));
        let mut e = args("ppo", None);
        (e.eval_only, e.act) = (true, Some(ActArg::Sample));
        ppo(&e, false).expect("eval only");
        let sampled = read(&p_out.join("eval.json"));
        assert_eq!(sampled["energy_uj_per_chunk"], mean["energy_uj_per_chunk"]);
        assert_ne!(sampled["avg_return"], mean["avg_return"]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
