//! `lsdppo finetune --method sdppo|l-sdppo`: DPPO fine-tuning of a pretrained checkpoint
//! in the simulator, with a progress bar, per-iteration metrics (JSONL), an SR/return
//! learning-curve SVG, a resumable state file, and at the end an infer-core blob holding
//! the frozen base and the fine-tuned weight set. Not for the PPO mathematics (see
//! `train::finetune`).

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::ProgressBar;
use serde_json::json;
use train::export::{ExportOptions, blob_with, write_atomic};
use train::finetune::{EpisodeTracker, FinetuneConfig, Finetuner, RewardMode, TrainScope};
use train::pretrain::Checkpoint;
use train::sdp::SdliConfig;

/// The fine-tuning method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// DPPO over the denoising chain of the SDP.
    Sdppo,
    /// SDPPO plus state-dependent latency injection.
    LSdppo,
    /// The DPPO baseline: the same DPPO code on an ANN diffusion checkpoint
    /// (`lsdppo pretrain --kind ann`).
    Dppo,
}

impl Method {
    /// The name used in run folders and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sdppo => "sdppo",
            Self::LSdppo => "l-sdppo",
            Self::Dppo => "dppo",
        }
    }
}

/// Which weights PPO moves (`--train-scope`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Scope {
    /// Every layer of the trainable copy.
    All,
    /// The decoder only.
    Decoder,
}

/// The fine-tuning reward (`--reward`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RewardArg {
    /// The environment's staged reward.
    Env,
    /// 1 per step in success.
    Success,
}

/// Arguments of `lsdppo finetune`.
#[derive(Debug, Args)]
pub struct FinetuneArgs {
    /// Pretraining checkpoint.
    #[arg(long)]
    pub ckpt: PathBuf,
    /// sdppo or l-sdppo.
    #[arg(long, value_enum)]
    pub method: Method,
    /// Run directory (state, metrics.jsonl, curves.svg, finetuned.sdp).
    #[arg(long)]
    pub out: PathBuf,
    /// PPO iterations.
    #[arg(long, default_value_t = 20)]
    pub iterations: u32,
    /// Parallel environments.
    #[arg(long, default_value_t = 8)]
    pub envs: usize,
    /// Episode length override (control steps); one iteration runs one episode per env.
    #[arg(long)]
    pub max_episode_steps: Option<usize>,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Weight c_b of the behaviour-cloning term (paper Eq. 23); needs --demos.
    #[arg(long, default_value_t = 0.0, requires = "demos")]
    pub bc_coef: f32,
    /// Demonstrations for the BC term (normalised with the checkpoint's statistics).
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Multiplier of the clip schedule ε_i (1 = the paper's 0.001 … 0.01).
    #[arg(long, default_value_t = 1.0)]
    pub clip_scale: f32,
    /// Actor learning rate (AdamW).
    #[arg(long, default_value_t = 1e-4)]
    pub actor_lr: f32,
    /// Critic learning rate (AdamW).
    #[arg(long, default_value_t = 1e-3)]
    pub critic_lr: f32,
    /// Update epochs per iteration.
    #[arg(long, default_value_t = 10)]
    pub update_epochs: usize,
    /// Minibatch size in (chunk step, denoising step) samples.
    #[arg(long, default_value_t = 500)]
    pub minibatch: usize,
    /// Iterations that train only the critic before the actor moves.
    #[arg(long, default_value_t = 2)]
    pub critic_warmup: u32,
    /// Weight c_e of the entropy term (paper Eq. 24).
    #[arg(long, default_value_t = 0.0)]
    pub ent_coef: f32,
    /// SDLI warm-up N_w in PPO iterations (default: a quarter of --iterations; 0: ψ_max
    /// from the first iteration).
    #[arg(long)]
    pub psi_warmup: Option<u32>,
    /// SDLI final gate strength ψ_max.
    #[arg(long, default_value_t = 0.2)]
    pub psi_max: f32,
    /// Use the inverted SDLI gate σ((δ − τ)/κ) (early SNN timesteps see more of the state).
    #[arg(long)]
    pub sdli_inverted: bool,
    /// SDLI adaptation before PPO (l-sdppo only, needs --demos; not in the paper): epochs
    /// of the pretraining ε-MSE on the demonstrations with the gate at ψ_max, every layer,
    /// then both network copies start from the adapted weights (see
    /// train::finetune::Finetuner::adapt_sdli). 0: none. Ignored with --resume: the saved
    /// state already holds the adapted weights.
    #[arg(long, default_value_t = 0)]
    pub sdli_adapt_epochs: usize,
    /// Learning rate of the SDLI adaptation (AdamW, constant).
    #[arg(long, default_value_t = 1e-4)]
    pub sdli_adapt_lr: f32,
    /// Which actor weights PPO moves: all (the paper) or decoder (the read-out of the
    /// spike rates only; exact gradients, see train::finetune::TrainScope).
    #[arg(long, value_enum, default_value_t = Scope::All)]
    pub train_scope: Scope,
    /// The reward PPO maximises: env (the task's staged reward) or success (1 per step in
    /// success, 0 otherwise).
    #[arg(long, value_enum, default_value_t = RewardArg::Env)]
    pub reward: RewardArg,
    /// Every N iterations (0: never), evaluate the current policy on the fixed-point path
    /// over validation seeds and keep the best one as best.sdp (validation.jsonl, best.json).
    #[arg(long, default_value_t = 0)]
    pub eval_every: u32,
    /// Validation episodes.
    #[arg(long, default_value_t = 50)]
    pub eval_episodes: usize,
    /// Base seed of the validation episodes (keep it apart from the test seeds).
    #[arg(long, default_value_t = 1000)]
    pub eval_seed: u64,
    /// Stop after the iteration that passes this many minutes of wall-clock time in this
    /// invocation (the state is saved, the blob exported; `--resume` continues).
    #[arg(long)]
    pub max_minutes: Option<f64>,
    /// Continue the state in --out.
    #[arg(long)]
    pub resume: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo finetune`.
pub fn finetune(args: &FinetuneArgs) -> Result<()> {
    if args.envs == 0 {
        bail!("--envs must be at least 1");
    }
    for (name, v) in [
        ("--clip-scale", args.clip_scale),
        ("--actor-lr", args.actor_lr),
        ("--critic-lr", args.critic_lr),
    ] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{name} must be a positive number, got {v}");
        }
    }
    if let Some(m) = args.max_minutes
        && !(m.is_finite() && m > 0.0)
    {
        bail!("--max-minutes must be a positive number, got {m}");
    }
    for (name, v) in [("--ent-coef", args.ent_coef), ("--bc-coef", args.bc_coef)] {
        if !(v.is_finite() && v >= 0.0) {
            bail!("{name} must be a non-negative number, got {v}");
        }
    }
    if !(args.psi_max.is_finite() && (0.0..=1.0).contains(&args.psi_max)) {
        bail!("--psi-max must lie in [0, 1], got {}", args.psi_max);
    }
    if args.update_epochs == 0 || args.minibatch == 0 {
        bail!("--update-epochs and --minibatch must be at least 1");
    }
    let ck = Checkpoint::load(&args.ckpt)?;
    let ann = ck.net.config.kind == train::sdp::NetKind::Ann;
    if ann != (args.method == Method::Dppo) {
        bail!(
            "{} holds {} network; --method {} needs {}",
            args.ckpt.display(),
            if ann {
                "an ANN (DP)"
            } else {
                "a spiking (SDP)"
            },
            args.method.name(),
            if args.method == Method::Dppo {
                "an ANN checkpoint (lsdppo pretrain --kind ann)"
            } else {
                "a spiking checkpoint"
            }
        );
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let state_path = args.out.join("finetune.state");
    let make_env = || -> Result<sim::Env> {
        let mut e = sim::Env::new(&ck.task, sim::Params::default())?;
        if let Some(n) = args.max_episode_steps {
            e = e.with_max_episode_steps(n);
        }
        Ok(e)
    };
    let mut envs: Vec<sim::Env> = (0..args.envs).map(|_| make_env()).collect::<Result<_>>()?;
    let episode_steps = envs[0].spec().max_episode_steps;
    let mut ft = if args.resume {
        let ft = Finetuner::load(&state_path)?;
        if ft.n_envs() != args.envs {
            bail!(
                "{} was run with --envs {}, not {}",
                state_path.display(),
                ft.n_envs(),
                args.envs
            );
        }
        if ft.use_sdli != (args.method == Method::LSdppo) {
            bail!(
                "{} is a {} run; resume it with that --method",
                state_path.display(),
                if ft.use_sdli { "l-sdppo" } else { "sdppo" }
            );
        }
        ft
    } else {
        if state_path.exists() {
            bail!(
                "{} exists; pass --resume or choose another --out",
                state_path.display()
            );
        }
        let mut net = ck.net.clone();
        let use_sdli = args.method == Method::LSdppo;
        if use_sdli {
            net.config.sdli = Some(SdliConfig {
                warmup_iters: args.psi_warmup.unwrap_or((args.iterations / 4).max(1)),
                psi_max: args.psi_max,
                inverted: args.sdli_inverted,
                ..Default::default()
            });
        }
        let n = &ck.normalization;
        let cfg = FinetuneConfig {
            iterations: args.iterations,
            steps_per_iter: episode_steps.div_ceil(net.config.horizon),
            seed: args.seed,
            bc_coef: args.bc_coef,
            ent_coef: args.ent_coef,
            clip_scale: args.clip_scale,
            actor_lr: args.actor_lr,
            critic_lr: args.critic_lr,
            update_epochs: args.update_epochs,
            minibatch: args.minibatch,
            critic_warmup_iters: args.critic_warmup,
            reward: match args.reward {
                RewardArg::Env => RewardMode::Env,
                RewardArg::Success => RewardMode::Success,
            },
            scope: match args.train_scope {
                Scope::All => TrainScope::All,
                Scope::Decoder => TrainScope::Decoder,
            },
            ..Default::default()
        };
        Finetuner::new(
            net,
            &ck.ema,
            (n.obs_min.clone(), n.obs_max.clone()),
            (n.action_min.clone(), n.action_max.clone()),
            cfg,
            args.envs,
            use_sdli,
        )?
    };
    if let Some(path) = &args.demos {
        let mut data = sim::Dataset::read(path, None)?;
        if data.spec.name != ck.task {
            bail!(
                "{} holds `{}` demonstrations, the checkpoint is for `{}`",
                path.display(),
                data.spec.name,
                ck.task
            );
        }
        // The BC windows use the pretraining normalisation, as the network expects.
        data.normalization = ck.normalization.clone();
        ft.set_bc_data(train::pretrain::Windows::of(&data, ft.net.config.horizon)?);
    }
    if args.sdli_adapt_epochs > 0 && !args.resume {
        if args.method != Method::LSdppo {
            bail!("--sdli-adapt-epochs applies to --method l-sdppo only");
        }
        if args.demos.is_none() {
            bail!("--sdli-adapt-epochs needs --demos (the adaptation trains on them)");
        }
        let pb = crate::train_cmds::bar(
            args.sdli_adapt_epochs as u64,
            &format!("SDLI adaptation {}", ck.task),
        );
        let mut log = String::new();
        ft.adapt_sdli(
            args.sdli_adapt_epochs,
            args.sdli_adapt_lr,
            256,
            &mut |e, loss| {
                pb.set_position(e as u64);
                pb.set_message(format!("loss {loss:.4}"));
                log.push_str(&format!("{}\n", json!({"epoch": e, "loss": loss})));
            },
        )?;
        pb.finish_and_clear();
        write_atomic(&args.out.join("sdli_adapt.jsonl"), log.as_bytes())?;
        // Saved at iteration 0, so a crash later resumes from the adapted weights.
        ft.save(&state_path)?;
    }
    let metrics_path = args.out.join("metrics.jsonl");
    // Lines of iterations the saved state does not hold (a crash between the metrics line
    // and the state save) are dropped, so the file always matches the state.
    let (mut srs, mut rets) = (Vec::new(), Vec::new());
    let mut kept = String::new();
    if args.resume && metrics_path.exists() {
        let text = std::fs::read_to_string(&metrics_path)
            .with_context(|| format!("reading {}", metrics_path.display()))?;
        for line in text.lines() {
            let v: serde_json::Value = serde_json::from_str(line)
                .with_context(|| format!("malformed line in {}", metrics_path.display()))?;
            let it = v["iteration"].as_u64().unwrap_or(u64::MAX);
            if it <= u64::from(ft.iteration) {
                srs.push(v["success_rate"].as_f64().unwrap_or(0.0) as f32);
                rets.push(v["avg_return"].as_f64().unwrap_or(0.0) as f32);
                kept.push_str(line);
                kept.push('\n');
            }
        }
    }
    write_atomic(&metrics_path, kept.as_bytes())?;
    let mut metrics = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&metrics_path)
        .with_context(|| format!("opening {}", metrics_path.display()))?;
    let pb = crate::train_cmds::bar(u64::from(args.iterations), &format!("finetune {}", ck.task));
    pb.set_position(u64::from(ft.iteration));
    let task = sim::TASK_NAMES
        .iter()
        .position(|t| *t == ck.task)
        .map_or(255, |i| i as u8);
    let blob_of = |ft: &Finetuner| -> Result<Vec<u8>> {
        Ok(blob_with(
            &ft.net,
            &ft.base,
            Some(&ft.actor),
            &ck.normalization,
            ExportOptions {
                task,
                ..Default::default()
            },
        )?)
    };
    let val_path = args.out.join("validation.jsonl");
    let best_path = args.out.join("best.json");
    let mut best: Option<(u32, f64)> = if args.resume && best_path.exists() {
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&best_path)
                .with_context(|| format!("reading {}", best_path.display()))?,
        )
        .with_context(|| format!("{}: not JSON", best_path.display()))?;
        match (v["iteration"].as_u64(), v["val_success_rate"].as_f64()) {
            (Some(i), Some(sr)) => Some((i as u32, sr)),
            _ => bail!(
                "{}: needs iteration and val_success_rate",
                best_path.display()
            ),
        }
    } else {
        None
    };
    let fresh = best.is_none();
    let mut validate = |ft: &Finetuner, pb: &ProgressBar| -> Result<()> {
        let bytes = blob_of(ft)?;
        let cfg = train::eval::EvalConfig {
            task: ck.task.clone(),
            episodes: args.eval_episodes.max(1),
            seed: args.eval_seed,
            backend: train::eval::Backend::Fixed,
            max_episode_steps: args.max_episode_steps,
            end_on_success: false,
        };
        let r = train::eval::evaluate_blob(&bytes, None, &cfg)?;
        let line = json!({"iteration": ft.iteration, "val_success_rate": r.success_rate,
                          "val_ci95": r.success_ci95, "val_avg_return": r.avg_return,
                          "val_episodes": r.episodes, "val_seed": args.eval_seed});
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&val_path)
            .with_context(|| format!("opening {}", val_path.display()))?;
        writeln!(f, "{line}").with_context(|| format!("writing {}", val_path.display()))?;
        if best.is_none_or(|(_, b)| r.success_rate > b) {
            write_atomic(&args.out.join("best.sdp"), &bytes)?;
            write_atomic(&best_path, line.to_string().as_bytes())?;
            best = Some((ft.iteration, r.success_rate));
        }
        pb.println(format!(
            "validation at iteration {}: SR {:.2} over {} episodes (best {:.2} at {})",
            ft.iteration,
            r.success_rate,
            r.episodes,
            best.map_or(0.0, |b| b.1),
            best.map_or(0, |b| b.0)
        ));
        Ok(())
    };
    if args.eval_every > 0 && ft.iteration == 0 && fresh {
        validate(&ft, &pb)?;
    }
    let mut tracker = EpisodeTracker::new(args.envs);
    let started = std::time::Instant::now();
    while ft.iteration < args.iterations {
        if let Some(m) = args.max_minutes
            && started.elapsed().as_secs_f64() > m * 60.0
        {
            pb.println(format!(
                "--max-minutes {m} reached after iteration {}; --resume continues",
                ft.iteration
            ));
            break;
        }
        let st = ft.iterate(&mut envs, &mut tracker)?;
        pb.set_position(u64::from(st.iteration));
        pb.set_message(format!(
            "SR {:.2}, return {:.1}, KL {:.4}, clip {:.2}, EV {:.2}",
            st.success_rate, st.avg_return, st.approx_kl, st.clip_frac, st.explained_variance
        ));
        writeln!(metrics, "{}", serde_json::to_string(&st)?)
            .with_context(|| format!("writing {}", metrics_path.display()))?;
        srs.push(st.success_rate as f32);
        rets.push(st.avg_return as f32);
        ft.save(&state_path)?;
        if args.eval_every > 0 && ft.iteration % args.eval_every == 0 {
            validate(&ft, &pb)?;
        }
    }
    pb.finish_and_clear();
    let svg_sr = crate::quickstart::lines_svg(
        &format!("{} success rate per iteration", ck.task),
        "iteration",
        "SR",
        &[("", &srs)],
    );
    write_atomic(&args.out.join("success_rate.svg"), svg_sr.as_bytes())?;
    let svg_ret = crate::quickstart::lines_svg(
        &format!("{} return per iteration", ck.task),
        "iteration",
        "return",
        &[("", &rets)],
    );
    write_atomic(&args.out.join("return.svg"), svg_ret.as_bytes())?;
    let bytes = blob_of(&ft)?;
    let blob_path = args.out.join("finetuned.sdp");
    write_atomic(&blob_path, &bytes)?;
    println!(
        "{}: {} iterations of {:?} over {} envs; last SR {:.2}, return {:.1}; blob {}",
        ck.task,
        ft.iteration,
        args.method,
        args.envs,
        srs.last().copied().unwrap_or(0.0),
        rets.last().copied().unwrap_or(0.0),
        blob_path.display()
    );
    if args.json {
        println!(
            "{}",
            json!({"task": ck.task, "method": args.method.name(),
                   "iterations": ft.iteration, "minutes": started.elapsed().as_secs_f64() / 60.0,
                   "best_validation": best.map(|(i, sr)| json!({"iteration": i, "val_success_rate": sr})),
                   "success_rate": srs.last(), "avg_return": rets.last(), "blob": blob_path.display().to_string(),
                   "run_dir": args.out.display().to_string()})
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(
        ckpt: &std::path::Path,
        out: &std::path::Path,
        method: Method,
        iterations: u32,
    ) -> FinetuneArgs {
        FinetuneArgs {
            ckpt: ckpt.to_owned(),
            method,
            out: out.to_owned(),
            iterations,
            envs: 2,
            max_episode_steps: Some(8),
            seed: 0,
            bc_coef: 0.0,
            demos: None,
            clip_scale: 1.0,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            update_epochs: 1,
            minibatch: 16,
            critic_warmup: 0,
            ent_coef: 0.0,
            psi_warmup: None,
            psi_max: 0.2,
            sdli_inverted: false,
            sdli_adapt_epochs: 0,
            sdli_adapt_lr: 1e-4,
            train_scope: Scope::Decoder,
            reward: RewardArg::Env,
            eval_every: 1,
            eval_episodes: 1,
            eval_seed: 1000,
            max_minutes: None,
            resume: false,
            json: false,
        }
    }

    #[test]
    fn finetune_resumes_keeps_metrics_consistent_and_refuses_mismatches() {
        let dir = std::env::temp_dir().join(format!("lsdppo-ftcmd-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("mkdir");
        // A tiny untrained checkpoint of the hatch task.
        let data = crate::test_support::random_hatch_dataset(12);
        let spec = data.spec.clone();
        let mut net = train::sdp::SdpConfig::cpu_default(spec.obs_dim, spec.action_dim);
        (net.hidden, net.cond_hidden, net.k_steps, net.k_finetune) = (16, 16, 4, 2);
        let ck = Checkpoint::new("hatch", net, Default::default(), &data).expect("ckpt");
        let ckpt = dir.join("pretrain.ckpt");
        ck.save(&ckpt).expect("save");
        let out = dir.join("ft");
        finetune(&args(&ckpt, &out, Method::Sdppo, 1)).expect("first run");
        assert!(
            finetune(&args(&ckpt, &out, Method::Sdppo, 2)).is_err(),
            "no --resume"
        );
        // A line the state does not hold (as after a crash) is dropped on resume.
        let m = out.join("metrics.jsonl");
        let mut text = std::fs::read_to_string(&m).expect("metrics");
        text.push_str("{\"iteration\":7,\"success_rate\":0.0,\"avg_return\":0.0}\n");
        std::fs::write(&m, text).expect("write");
        let mut a = args(&ckpt, &out, Method::Sdppo, 2);
        a.resume = true;
        finetune(&a).expect("resume");
        let lines: Vec<serde_json::Value> = std::fs::read_to_string(&m)
            .expect("metrics")
            .lines()
            .map(|l| serde_json::from_str(l).expect("json"))
            .collect();
        let its: Vec<u64> = lines
            .iter()
            .map(|v| v["iteration"].as_u64().expect("it"))
            .collect();
        assert_eq!(its, [1, 2]);
        // Validation at iterations 0, 1, 2; the best blob and the final blob exist.
        let val = std::fs::read_to_string(out.join("validation.jsonl")).expect("validation");
        assert_eq!(val.lines().count(), 3);
        assert!(out.join("best.sdp").exists() && out.join("finetuned.sdp").exists());
        // Resuming with another env count or method is refused with the reason.
        let mut b = args(&ckpt, &out, Method::Sdppo, 3);
        (b.resume, b.envs) = (true, 3);
        assert!(format!("{:#}", finetune(&b).expect_err("envs")).contains("--envs 2"));
        let mut c = args(&ckpt, &out, Method::LSdppo, 3);
        c.resume = true;
        assert!(format!("{:#}", finetune(&c).expect_err("method")).contains("sdppo"));
        // SDLI adaptation: L-SDPPO only, with demonstrations; it logs every epoch and saves
        // the adapted state before the first iteration.
        let demos = dir.join("hatch.demos");
        data.write(&demos).expect("demos");
        let mut e = args(&ckpt, &dir.join("a"), Method::Sdppo, 0);
        (e.sdli_adapt_epochs, e.demos) = (2, Some(demos.clone()));
        let err = finetune(&e).expect_err("sdppo");
        assert!(format!("{err:#}").contains("l-sdppo only"), "{err:#}");
        e.method = Method::LSdppo;
        e.demos = None;
        let err = finetune(&e).expect_err("no demos");
        assert!(format!("{err:#}").contains("--demos"), "{err:#}");
        e.demos = Some(demos);
        finetune(&e).expect("adapt");
        let log = std::fs::read_to_string(dir.join("a/sdli_adapt.jsonl")).expect("log");
        assert_eq!(log.lines().count(), 2);
        assert!(dir.join("a/finetune.state").exists());
        // DPPO needs an ANN checkpoint.
        let err = finetune(&args(&ckpt, &dir.join("d"), Method::Dppo, 1)).expect_err("kind");
        assert!(format!("{err:#}").contains("ANN"), "{err:#}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
