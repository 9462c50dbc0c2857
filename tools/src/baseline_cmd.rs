//! `lsdppo baseline gbc`: trains the Gaussian behaviour-cloning baseline on a demonstration
//! file and evaluates it like every other method (same episodes, seeds and `eval.json`
//! shape, MACs priced by infer-core's energy presets), so `lsdppo report` can set it
//! beside the diffusion policies. Not for the GBC mathematics (see `train::gbc`).

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use train::eval::{Backend, EvalConfig};
use train::export::write_atomic;
use train::gbc::{GbcCheckpoint, GbcConfig};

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

/// Arguments of `lsdppo baseline ppo|gppo`.
#[derive(Debug, Args)]
pub struct PpoArgs {
    /// Task (ppo; gppo takes it from the GBC checkpoint).
    #[arg(long)]
    pub task: Option<String>,
    /// GBC checkpoint to start from (gppo).
    #[arg(long)]
    pub gbc: Option<PathBuf>,
    /// Run directory (ppo.state, metrics.jsonl, curves, eval.json, episode.demos).
    #[arg(long)]
    pub out: PathBuf,
    /// PPO iterations (one episode per environment each).
    #[arg(long, default_value_t = 100)]
    pub iterations: u32,
    /// Parallel environments.
    #[arg(long, default_value_t = 16)]
    pub envs: usize,
    /// Actor learning rate.
    #[arg(long, default_value_t = 3e-4)]
    pub actor_lr: f32,
    /// Critic-only iterations first.
    #[arg(long, default_value_t = 0)]
    pub critic_warmup: u32,
    /// Stop after the iteration that passes this many minutes (state saved; --resume).
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluation episodes at the end (0: none).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Evaluation: act with the mean chunk or a seeded draw from the Gaussian.
    #[arg(long, value_enum, default_value_t = ActArg::Mean)]
    pub act: ActArg,
    /// Only evaluate the ppo.state already in --out (rewrites its eval.json).
    #[arg(long, conflicts_with = "resume")]
    pub eval_only: bool,
    /// Base seed of the evaluation episodes.
    #[arg(long, default_value_t = 1)]
    pub eval_seed: u64,
    /// Continue the state in --out.
    #[arg(long)]
    pub resume: bool,
    /// Print one JSON object (the evaluation) as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// How a Gaussian policy (GBC, PPO, GPPO) acts in evaluation (`--act`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ActArg {
    /// The Gaussian's mean chunk.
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
    use train::gauss_ppo::{GaussPpo, PpoConfig};
    if args.envs == 0 || args.iterations == 0 {
        bail!("--envs and --iterations must be at least 1");
    }
    if !(args.actor_lr.is_finite() && args.actor_lr > 0.0) {
        bail!("--actor-lr must be a positive number");
    }
    let name = if from_gbc { "gppo" } else { "ppo" };
    let state = args.out.join("ppo.state");
    if args.eval_only {
        if args.episodes == 0 {
            bail!("--eval-only needs --episodes ≥ 1");
        }
        let ppo = GaussPpo::load(&state)
            .with_context(|| format!("--eval-only reads {}", state.display()))?;
        return evaluate_ppo(&ppo, args, name);
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut ppo = if args.resume {
        let p = GaussPpo::load(&state)?;
        if p.n_envs() != args.envs {
            bail!("{} was run with --envs {}", state.display(), p.n_envs());
        }
        p
    } else {
        if state.exists() {
            bail!(
                "{} exists; pass --resume or choose another --out",
                state.display()
            );
        }
        let mut cfg = PpoConfig {
            actor_lr: args.actor_lr,
            critic_warmup_iters: args.critic_warmup,
            seed: args.seed,
            ..Default::default()
        };
        if from_gbc {
            let path = args.gbc.as_ref().context("gppo needs --gbc <gbc.ckpt>")?;
            let ck = GbcCheckpoint::load(path)?;
            if let Some(t) = &args.task
                && *t != ck.task
            {
                bail!("--task {t} but {} is for `{}`", path.display(), ck.task);
            }
            let env = sim::Env::new(&ck.task, sim::Params::default())?;
            cfg.steps_per_iter = env.spec().max_episode_steps.div_ceil(ck.config.horizon);
            GaussPpo::from_gbc(&ck, args.envs, cfg)
        } else {
            let task = args.task.as_ref().context("ppo needs --task")?;
            let env = sim::Env::new(task, sim::Params::default())?;
            let spec = env.spec();
            let horizon = GbcConfig::default().horizon;
            cfg.steps_per_iter = spec.max_episode_steps.div_ceil(horizon);
            GaussPpo::from_scratch(
                task,
                spec.obs_dim,
                spec.action_dim,
                horizon,
                &GbcConfig::default().hidden,
                args.envs,
                cfg,
            )
        }
    };
    let mut envs: Vec<sim::Env> = (0..args.envs)
        .map(|_| sim::Env::new(&ppo.task, sim::Params::default()))
        .collect::<std::result::Result<_, _>>()?;
    let metrics_path = args.out.join("metrics.jsonl");
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;
    let pb = crate::train_cmds::bar(u64::from(args.iterations), &format!("{name} {}", ppo.task));
    pb.set_position(u64::from(ppo.iteration));
    let mut tracker = train::finetune::EpisodeTracker::new(args.envs);
    let started = std::time::Instant::now();
    while ppo.iteration < args.iterations {
        if args
            .max_minutes
            .is_some_and(|m| started.elapsed().as_secs_f64() > m * 60.0)
        {
            break;
        }
        let st = ppo.iterate(&mut envs, &mut tracker)?;
        writeln!(metrics, "{}", serde_json::to_string(&st)?)
            .with_context(|| format!("writing {}", metrics_path.display()))?;
        ppo.save(&state)?;
        pb.set_position(u64::from(st.iteration));
        pb.set_message(format!(
            "SR {:.2}, return {:.1}, KL {:.4}, std {:.3}",
            st.success_rate, st.avg_return, st.approx_kl, st.mean_std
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
    if args.episodes == 0 {
        return Ok(());
    }
    evaluate_ppo(&ppo, args, name)
}

fn evaluate_ppo(ppo: &train::gauss_ppo::GaussPpo, args: &PpoArgs, name: &str) -> Result<()> {
    let cfg = EvalConfig {
        task: ppo.task.clone(),
        episodes: args.episodes,
        seed: args.eval_seed,
        backend: Backend::F32,
        max_episode_steps: None,
        end_on_success: false,
    };
    let r = train::gauss_ppo::evaluate(ppo, &cfg, args.act.mode())?;
    finish_eval(&r, &args.out, name, args.eval_seed, args.json)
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
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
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
    let mut lines = String::new();
    for (e, l) in ck.losses.iter().enumerate() {
        lines.push_str(&serde_json::json!({"epoch": e + 1, "loss": l}).to_string());
        lines.push('\n');
    }
    write_atomic(&args.out.join("metrics.jsonl"), lines.as_bytes())?;
    let svg = crate::quickstart::line_svg("GBC negative log-likelihood", "NLL", &ck.losses);
    write_atomic(&args.out.join("loss.svg"), svg.as_bytes())?;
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
        let args = |out: &str, gbc: Option<PathBuf>| PpoArgs {
            task: Some("hatch".into()),
            gbc,
            out: dir.join(out),
            iterations: 2,
            envs: 2,
            actor_lr: 3e-4,
            critic_warmup: 0,
            max_minutes: None,
            seed: 0,
            episodes: 2,
            act: ActArg::Mean,
            eval_only: false,
            eval_seed: 1,
            resume: false,
            json: false,
        };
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
        ppo(&gp, true).expect("gppo");
        // GPPO samples and scores with its std floored at GPPO_MIN_STD.
        let st = train::gauss_ppo::GaussPpo::load(&gp.out.join("ppo.state")).expect("state");
        let s =
            train::layers::Mat::from_fn(data.spec.obs_dim, 8, |i, j| ((i + 3 * j) as f32).sin());
        let floor = train::gauss_ppo::GPPO_MIN_STD.ln();
        let (_, own, _) = sure.net.forward(&sure.params, &s);
        assert!(own.max() < floor, "the GBC's own stds lie below the floor");
        let (_, ls, _) = st.net.forward(&st.params, &s);
        assert!(ls.iter().all(|&l| l >= floor - 1e-6), "min {}", ls.min());
        for (a, name) in [(&p, "ppo"), (&gp, "gppo")] {
            let metrics = std::fs::read_to_string(a.out.join("metrics.jsonl")).expect("metrics");
            assert_eq!(metrics.lines().count(), 2, "{name}: one line per iteration");
            let v = read(&a.out.join("eval.json"));
            assert_eq!(v["episodes"], 2);
            let entry = crate::report_cmd::read_entry("hatch", name, &a.out.join("eval.json"))
                .expect("report entry");
            assert!(entry.ec.is_some(), "{name}: MACs priced");
        }
        // A second fresh run into the same folder is refused.
        assert!(ppo(&p, false).is_err());
        // Sampled re-evaluation of the saved state: same energy, other chunks.
        let mean = read(&p.out.join("eval.json"));
        let mut e = args("ppo", None);
        (e.eval_only, e.act) = (true, ActArg::Sample);
        ppo(&e, false).expect("eval only");
        let sampled = read(&p.out.join("eval.json"));
        assert_eq!(sampled["energy_uj_per_chunk"], mean["energy_uj_per_chunk"]);
        assert_ne!(sampled["avg_return"], mean["avg_return"]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
