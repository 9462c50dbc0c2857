//! `lsdppo finetune --method sdppo|l-sdppo|dppo`: DPPO fine-tuning of a pretrained
//! checkpoint in the simulator, with a progress bar, per-iteration metrics (JSONL), SR and
//! return learning-curve SVGs, a resumable state file, validation with a best blob, and at
//! the end an infer-core blob holding the frozen base and the fine-tuned weight set. The
//! settings come from flags and/or `--config FILE.toml` (see `settings`). Not for the PPO
//! mathematics (see `train::dppo`) or the run folder's bookkeeping (see `train::run`).

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use indicatif::ProgressBar;
use serde_json::json;
use train::dppo::{ActorAverage, Finetuner};
use train::eval::EvalResult;
use train::export::{ExportOptions, blob_with, write_atomic};
use train::layers::ParamSet;
use train::pretrain::Checkpoint;
use train::rl::EpisodeTracker;
use train::run::{BestValidation, Budget, RunDir, VALIDATION};

pub(crate) mod settings;

pub use settings::{FinetuneRun, FinetuneSettings, Method, RewardArg, Scope};

/// The state file in the run folder.
const STATE: &str = "finetune.state";
/// The running average of the actor weights (--actor-ema) in the run folder.
const AVERAGE: &str = "actor.avg";

/// The files of one validated policy: the actor's or the running average's.
struct ValFiles {
    /// What the progress line calls it.
    label: &'static str,
    /// The validation log.
    log: &'static str,
    /// The prefix of the --keep-validated blobs (`<prefix>-<iteration>.sdp`).
    keep: &'static str,
    /// The best validation's record and blob.
    best: (&'static str, &'static str),
    /// The blob written at the end.
    last: &'static str,
}

/// The actor's files.
const ACTOR_FILES: ValFiles = ValFiles {
    label: "validation",
    log: VALIDATION,
    keep: "val",
    best: (train::run::BEST_JSON, train::run::BEST_BLOB),
    last: "finetuned.sdp",
};

/// The running average's files.
const AVERAGE_FILES: ValFiles = ValFiles {
    label: "validation of the average",
    log: "validation-ema.jsonl",
    keep: "val-ema",
    best: ("best-ema.json", "best-ema.sdp"),
    last: "finetuned-ema.sdp",
};

/// Arguments of `lsdppo finetune`. Every flag but --config, --resume and --json may
/// instead be given as a key of the --config file (the flag's name with `_` for `-`);
/// a flag on the command line overrides the file.
#[derive(Debug, Default, Args)]
pub struct FinetuneArgs {
    /// TOML file of settings: every flag but --config, --resume and --json is a key named
    /// like it (`actor_lr = 1e-4`, `train_scope = "decoder"`, `max_minutes = 20`); unknown
    /// keys are refused; flags given here override the file (configs/ holds examples).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Pretraining checkpoint (required, here or in --config).
    #[arg(long)]
    pub ckpt: Option<PathBuf>,
    /// sdppo, l-sdppo or dppo (required, here or in --config).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Run directory (state, metrics.jsonl, success_rate.svg, return.svg, finetuned.sdp;
    /// required, here or in --config).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// PPO iterations [default: 40].
    #[arg(long)]
    pub iterations: Option<u32>,
    /// Parallel environments [default: 32].
    #[arg(long)]
    pub envs: Option<usize>,
    /// Episode length override (control steps); one iteration runs one episode per env.
    #[arg(long)]
    pub max_episode_steps: Option<usize>,
    /// Seed [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Weight c_b of the behaviour-cloning term (paper Eq. 23); needs --demos [default: 0.5
    /// with --demos, 0 without].
    #[arg(long)]
    pub bc_coef: Option<f32>,
    /// Demonstrations for the BC term (normalised with the checkpoint's statistics).
    #[arg(long)]
    pub demos: Option<PathBuf>,
    /// Multiplier of the clip schedule ε_i (1 = the paper's 0.001 … 0.01; the default 10
    /// gives 0.01 … 0.1, which lifted cap's L-SDPPO on one of two seeds at ≈ 1 M env steps;
    /// docs/RESULTS.md "Step size") [default: 10].
    #[arg(long)]
    pub clip_scale: Option<f32>,
    /// Actor learning rate (AdamW) [default: 3e-4].
    #[arg(long)]
    pub actor_lr: Option<f32>,
    /// Critic learning rate (AdamW) [default: 1e-3].
    #[arg(long)]
    pub critic_lr: Option<f32>,
    /// Update epochs per iteration [default: 10].
    #[arg(long)]
    pub update_epochs: Option<usize>,
    /// Minibatch size in (chunk step, denoising step) samples [default: 10000, the paper's].
    #[arg(long)]
    pub minibatch: Option<usize>,
    /// Iterations that train only the critic before the actor moves [default: 2].
    #[arg(long)]
    pub critic_warmup: Option<u32>,
    /// Early stop of each update on the approximate KL (DPPO's target_kl): the update
    /// ends at the first actor minibatch whose mean KL, measured before its step, exceeds
    /// this; metrics.jsonl's `actor_steps` counts the steps taken [default: off].
    #[arg(long)]
    pub target_kl: Option<f32>,
    /// Discount γ of the advantages and returns [default: 0.999, DPPO's].
    #[arg(long)]
    pub gamma: Option<f32>,
    /// GAE λ of the advantages (lower: less variance, more of the critic's bias; see
    /// `lsdppo probe --gae-lambda`) [default: 0.95, DPPO's].
    #[arg(long)]
    pub gae_lambda: Option<f32>,
    /// Weight c_e of the entropy term (paper Eq. 24) [default: 0].
    #[arg(long)]
    pub ent_coef: Option<f32>,
    /// Floor of the sampling std of the fine-tuned denoising steps during training, in
    /// (0, 1] (DPPO's is 0.1); evaluation does not use it [default: 0.03].
    #[arg(long)]
    pub min_std: Option<f32>,
    /// SDLI warm-up N_w in PPO iterations (default: 0 after an SDLI adaptation, else a
    /// quarter of --iterations; 0: ψ_max from the first iteration).
    #[arg(long)]
    pub psi_warmup: Option<u32>,
    /// SDLI final gate strength ψ_max [default: 0.2].
    #[arg(long)]
    pub psi_max: Option<f32>,
    /// Use the inverted SDLI gate σ((δ − τ)/κ) (early SNN timesteps see more of the state).
    #[arg(long)]
    pub sdli_inverted: bool,
    /// SDLI adaptation before PPO (l-sdppo only, needs --demos; not in the paper): epochs
    /// of the pretraining ε-MSE on the demonstrations with the gate at ψ_max, every layer,
    /// then both network copies start from the adapted weights (see
    /// train::dppo::Finetuner::adapt_sdli). 0: none. Ignored with --resume: the saved
    /// state already holds the adapted weights [default: 20 for l-sdppo with --demos,
    /// else 0].
    #[arg(long)]
    pub sdli_adapt_epochs: Option<usize>,
    /// Learning rate of the SDLI adaptation (AdamW, constant) [default: 1e-4].
    #[arg(long)]
    pub sdli_adapt_lr: Option<f32>,
    /// Which actor weights PPO moves: all (the paper) or decoder (the read-out of the
    /// spike rates only; exact gradients, see train::dppo::TrainScope) [default: decoder].
    #[arg(long, value_enum)]
    pub train_scope: Option<Scope>,
    /// The reward PPO maximises: env (the task's staged reward) or success (1 per step in
    /// success, 0 otherwise) [default: env].
    #[arg(long, value_enum)]
    pub reward: Option<RewardArg>,
    /// Every N iterations (0: never), evaluate the current policy on the fixed-point path
    /// over validation seeds and keep the best one as best.sdp (validation.jsonl,
    /// best.json) [default: 8].
    #[arg(long)]
    pub eval_every: Option<u32>,
    /// Validation episodes [default: 50].
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Base seed of the validation episodes (keep it apart from the test seeds)
    /// [default: 1000].
    #[arg(long)]
    pub eval_seed: Option<u64>,
    /// Keep every validated policy as `val-<iteration>.sdp` beside `best.sdp`, so that a
    /// second selection on other seeds can choose among them (scripts/ablation.sh with
    /// SELECT); about 14 MB per blob at H 512.
    #[arg(long)]
    pub keep_validated: bool,
    /// Keep a running average of the actor weights beside the run, avg ← d·avg + (1 − d)·actor
    /// after every iteration, with this decay d in (0, 1) (0.8 averages over about the last
    /// 5 iterations). PPO never reads it, so the run's own policies are those of a run
    /// without it; the average is validated beside them (validation-ema.jsonl,
    /// best-ema.sdp, `val-ema-<iteration>.sdp` with --keep-validated) and exported as
    /// finetuned-ema.sdp. Its state is actor.avg; a resumed run needs the same decay.
    #[arg(long)]
    pub actor_ema: Option<f32>,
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

/// `lsdppo finetune`: settings → checkpoint → run folder and state → BC data and SDLI
/// adaptation → iterations → curves, blob and summary.
pub fn finetune(args: &FinetuneArgs) -> Result<()> {
    let run = FinetuneSettings::of_args(args)?.into_run()?;
    let ck = load_checkpoint(&run)?;
    let dir = RunDir::create(&run.out)?;
    let mut envs = make_envs(&run, &ck.task)?;
    let episode_steps = envs[0].spec().max_episode_steps;
    let mut ft = if args.resume {
        resume_state(&run, &dir)?
    } else {
        dir.check_fresh(STATE)?;
        new_state(&run, &ck, episode_steps)?
    };
    attach_demos(&run, &ck, &mut ft)?;
    if run.s.adapt_epochs() > 0 && !args.resume {
        adapt_sdli(&run, &ck, &dir, &mut ft)?;
    }
    let mut avg = actor_average(&run, &dir, &ft, args.resume)?;
    let done = train(
        &run,
        &ck,
        &dir,
        &mut ft,
        avg.as_mut(),
        &mut envs,
        args.resume,
    )?;
    finish(&run, &ck, &dir, &ft, avg.as_ref(), &done, args.json)
}

/// The running average of --actor-ema: a new one from the starting actor (saved at once,
/// so that a crash in the first iteration leaves one to resume), or the saved one of a
/// resumed run. A resumed run that kept an average and is not given --actor-ema is refused,
/// as the average would silently fall behind.
fn actor_average(
    run: &FinetuneRun,
    dir: &RunDir,
    ft: &Finetuner,
    resume: bool,
) -> Result<Option<ActorAverage>> {
    let path = dir.path(AVERAGE);
    let Some(decay) = run.s.actor_ema else {
        if resume && path.exists() {
            bail!(
                "{} keeps a running average of the actor; resume it with --actor-ema and its decay",
                run.out.display()
            );
        }
        return Ok(None);
    };
    if resume {
        if !path.exists() {
            bail!(
                "{} was started without --actor-ema, so it has no average to resume",
                run.out.display()
            );
        }
        // Saved again: a catch-up (see ActorAverage::resume) is then on disk too.
        let avg = ActorAverage::resume(&path, decay, &ft.actor, ft.iteration)?;
        avg.save(&path)?;
        return Ok(Some(avg));
    }
    let avg = ActorAverage::new(decay, &ft.actor, ft.iteration)?;
    avg.save(&path)?;
    Ok(Some(avg))
}

/// The checkpoint, refused when its kind (SNN or ANN) does not fit the method.
fn load_checkpoint(run: &FinetuneRun) -> Result<Checkpoint> {
    let ck = Checkpoint::load(&run.ckpt)?;
    let ann = ck.net.config.kind == train::sdp::NetKind::Ann;
    if ann != (run.method == Method::Dppo) {
        bail!(
            "{} holds {} network; --method {} needs {}",
            run.ckpt.display(),
            if ann {
                "an ANN (DP)"
            } else {
                "a spiking (SDP)"
            },
            run.method.name(),
            if run.method == Method::Dppo {
                "an ANN checkpoint (lsdppo pretrain --kind ann)"
            } else {
                "a spiking checkpoint"
            }
        );
    }
    Ok(ck)
}

fn make_envs(run: &FinetuneRun, task: &str) -> Result<Vec<sim::Env>> {
    (0..run.s.envs)
        .map(|_| {
            let e = sim::Env::new(task, sim::Params::default())?;
            Ok(match run.s.max_episode_steps {
                Some(n) => e.with_max_episode_steps(n),
                None => e,
            })
        })
        .collect()
}

/// The saved state, refused when it was run with another env count or method.
fn resume_state(run: &FinetuneRun, dir: &RunDir) -> Result<Finetuner> {
    let path = dir.path(STATE);
    let ft = Finetuner::load(&path)?;
    if ft.n_envs() != run.s.envs {
        bail!(
            "{} was run with --envs {}, not {}",
            path.display(),
            ft.n_envs(),
            run.s.envs
        );
    }
    if ft.config.min_std.to_bits() != run.s.min_std.to_bits() {
        bail!(
            "{} was run with --min-std {}, not {}",
            path.display(),
            ft.config.min_std,
            run.s.min_std
        );
    }
    if ft.config.gamma.to_bits() != run.s.gamma.to_bits()
        || ft.config.lambda.to_bits() != run.s.gae_lambda.to_bits()
    {
        bail!(
            "{} was run with --gamma {} --gae-lambda {}, not {} and {}",
            path.display(),
            ft.config.gamma,
            ft.config.lambda,
            run.s.gamma,
            run.s.gae_lambda
        );
    }
    if ft.use_sdli != (run.method == Method::LSdppo) {
        bail!(
            "{} is a {} run; resume it with that --method",
            path.display(),
            if ft.use_sdli { "l-sdppo" } else { "sdppo" }
        );
    }
    Ok(ft)
}

/// A fresh state from the checkpoint's EMA weights (one episode per env per iteration).
fn new_state(run: &FinetuneRun, ck: &Checkpoint, episode_steps: usize) -> Result<Finetuner> {
    let mut net = ck.net.clone();
    let use_sdli = run.method == Method::LSdppo;
    if use_sdli {
        net.config.sdli = Some(run.s.sdli_config());
    }
    let n = &ck.normalization;
    let cfg = run
        .s
        .finetune_config(episode_steps.div_ceil(net.config.horizon));
    Ok(Finetuner::new(
        net,
        &ck.ema,
        (n.obs_min.clone(), n.obs_max.clone()),
        (n.action_min.clone(), n.action_max.clone()),
        cfg,
        run.s.envs,
        use_sdli,
    )?)
}

/// The demonstrations of --demos as BC windows in the pretraining normalisation.
fn attach_demos(run: &FinetuneRun, ck: &Checkpoint, ft: &mut Finetuner) -> Result<()> {
    let Some(path) = &run.s.demos else {
        return Ok(());
    };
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
    Ok(())
}

/// SDLI adaptation with a progress bar and its log; the adapted state is saved at
/// iteration 0, so a crash later resumes from the adapted weights.
fn adapt_sdli(run: &FinetuneRun, ck: &Checkpoint, dir: &RunDir, ft: &mut Finetuner) -> Result<()> {
    if run.method != Method::LSdppo {
        bail!("--sdli-adapt-epochs applies to --method l-sdppo only");
    }
    if run.s.demos.is_none() {
        bail!("--sdli-adapt-epochs needs --demos (the adaptation trains on them)");
    }
    let epochs = run.s.adapt_epochs();
    let pb = crate::train_cmds::bar(epochs as u64, &format!("SDLI adaptation {}", ck.task));
    let mut log = String::new();
    ft.adapt_sdli(epochs, run.s.sdli_adapt_lr, 256, &mut |e, loss| {
        pb.set_position(e as u64);
        pb.set_message(format!("loss {loss:.4}"));
        log.push_str(&format!("{}\n", json!({"epoch": e, "loss": loss})));
    })?;
    pb.finish_and_clear();
    write_atomic(&dir.path("sdli_adapt.jsonl"), log.as_bytes())?;
    ft.save(&dir.path(STATE))?;
    Ok(())
}

/// The blob of a policy: the frozen base and fine-tuned weights `actor` (the run's actor or
/// its running average).
fn blob_of(ft: &Finetuner, ck: &Checkpoint, actor: &ParamSet) -> Result<Vec<u8>> {
    let task = train::export::task_id(&ck.task);
    Ok(blob_with(
        &ft.net,
        &ft.base,
        Some(actor),
        &ck.normalization,
        ExportOptions {
            task,
            ..Default::default()
        },
    )?)
}

/// The file name of the policy validated at `iteration` under --keep-validated.
pub fn validated_blob(iteration: u32) -> String {
    kept_blob("val", iteration)
}

/// The file name of a kept validated blob with `prefix` (`val`, `val-ema`).
fn kept_blob(prefix: &str, iteration: u32) -> String {
    format!("{prefix}-{iteration:03}.sdp")
}

/// Evaluates a policy blob on the validation seeds.
fn evaluate(run: &FinetuneRun, ck: &Checkpoint, bytes: &[u8]) -> Result<EvalResult> {
    let cfg = train::eval::EvalConfig {
        task: ck.task.clone(),
        episodes: run.s.eval_episodes.max(1),
        seed: run.s.eval_seed,
        backend: train::eval::Backend::Fixed,
        max_episode_steps: run.s.max_episode_steps,
        end_on_success: false,
        mean_path: false,
    };
    Ok(train::eval::evaluate_blob(bytes, None, &cfg)?)
}

/// Logs the validation `r` of the policy `bytes` in `files.log`, keeps the best, and with
/// --keep-validated keeps the blob too.
#[allow(clippy::too_many_arguments)]
fn record(
    run: &FinetuneRun,
    dir: &RunDir,
    ft: &Finetuner,
    files: &ValFiles,
    bytes: &[u8],
    r: &EvalResult,
    best: &mut BestValidation,
    pb: &ProgressBar,
) -> Result<()> {
    let line = json!({"iteration": ft.iteration, "val_success_rate": r.success_rate,
                      "val_ci95": r.success_ci95, "val_avg_return": r.avg_return,
                      "val_episodes": r.episodes, "val_seed": run.s.eval_seed});
    dir.append_line(files.log, &line)?;
    if run.s.keep_validated {
        write_atomic(&dir.path(&kept_blob(files.keep, ft.iteration)), bytes)?;
    }
    best.offer(ft.iteration, r.success_rate, &line, bytes)?;
    let b = best.get();
    pb.println(format!(
        "{} at iteration {}: SR {:.2} over {} episodes (best {:.2} at {})",
        files.label,
        ft.iteration,
        r.success_rate,
        r.episodes,
        b.map_or(0.0, |b| b.1),
        b.map_or(0, |b| b.0)
    ));
    Ok(())
}

/// What the iterations left for the summary.
struct Done {
    srs: Vec<f32>,
    rets: Vec<f32>,
    best: Option<(u32, f64)>,
    best_avg: Option<(u32, f64)>,
    minutes: f64,
}

/// The iterations up to --iterations or the time budget: metrics line and state save per
/// iteration, validation every --eval-every.
fn train(
    run: &FinetuneRun,
    ck: &Checkpoint,
    dir: &RunDir,
    ft: &mut Finetuner,
    mut avg: Option<&mut ActorAverage>,
    envs: &mut [sim::Env],
    resume: bool,
) -> Result<Done> {
    let mut metrics = dir.metrics(resume.then_some(ft.iteration))?;
    let col = |k: &str| -> Vec<f32> {
        metrics
            .rows()
            .iter()
            .map(|v| v[k].as_f64().unwrap_or(0.0) as f32)
            .collect()
    };
    let (mut srs, mut rets) = (col("success_rate"), col("avg_return"));
    let pb = crate::train_cmds::bar(
        u64::from(run.s.iterations),
        &format!("finetune {}", ck.task),
    );
    pb.set_position(u64::from(ft.iteration));
    let mut best = dir.best(resume)?;
    let (j, b) = AVERAGE_FILES.best;
    let mut best_avg = dir.best_as(resume, j, b)?;
    let every = run.s.eval_every;
    let first = every > 0 && ft.iteration == 0 && best.get().is_none();
    // Validates the actor and, when kept, its running average; an average whose blob is
    // the actor's (as at the start) takes the actor's result instead of a second run.
    let mut validate_all = |ft: &Finetuner, avg: Option<&ActorAverage>| -> Result<()> {
        let bytes = blob_of(ft, ck, &ft.actor)?;
        let r = evaluate(run, ck, &bytes)?;
        record(run, dir, ft, &ACTOR_FILES, &bytes, &r, &mut best, &pb)?;
        if let Some(a) = avg {
            let avg_bytes = blob_of(ft, ck, &a.params)?;
            let avg_r = if avg_bytes == bytes {
                r
            } else {
                evaluate(run, ck, &avg_bytes)?
            };
            record(
                run,
                dir,
                ft,
                &AVERAGE_FILES,
                &avg_bytes,
                &avg_r,
                &mut best_avg,
                &pb,
            )?;
        }
        Ok(())
    };
    if first {
        validate_all(ft, avg.as_deref())?;
    }
    let mut tracker = EpisodeTracker::new(run.s.envs);
    let budget = Budget::new(run.s.max_minutes)?;
    while ft.iteration < run.s.iterations {
        if budget.exhausted() {
            pb.println(format!(
                "--max-minutes {} reached after iteration {}; --resume continues",
                budget.limit().unwrap_or(0.0),
                ft.iteration
            ));
            break;
        }
        let st = ft.iterate(envs, &mut tracker)?;
        pb.set_position(u64::from(st.iteration));
        pb.set_message(format!(
            "SR {:.2}, return {:.1}, KL {:.4}, clip {:.2}, EV {:.2}",
            st.success_rate, st.avg_return, st.approx_kl, st.clip_frac, st.explained_variance
        ));
        metrics.append(&st)?;
        srs.push(st.success_rate as f32);
        rets.push(st.avg_return as f32);
        ft.save(&dir.path(STATE))?;
        if let Some(a) = avg.as_deref_mut() {
            a.update(&ft.actor, ft.iteration)?;
            a.save(&dir.path(AVERAGE))?;
        }
        if every > 0 && ft.iteration.is_multiple_of(every) {
            validate_all(ft, avg.as_deref())?;
        }
    }
    pb.finish_and_clear();
    Ok(Done {
        srs,
        rets,
        best: best.get(),
        best_avg: best_avg.get(),
        minutes: budget.minutes(),
    })
}

/// Learning curves, the final blob, the summary line and the --json object.
fn finish(
    run: &FinetuneRun,
    ck: &Checkpoint,
    dir: &RunDir,
    ft: &Finetuner,
    avg: Option<&ActorAverage>,
    done: &Done,
    json: bool,
) -> Result<()> {
    for (name, what, label, ys) in [
        ("success_rate.svg", "success rate", "SR", &done.srs),
        ("return.svg", "return", "return", &done.rets),
    ] {
        let svg = report::plot::lines_svg(
            &format!("{} {what} per iteration", ck.task),
            "iteration",
            label,
            &[("", ys)],
        );
        write_atomic(&dir.path(name), svg.as_bytes())?;
    }
    let blob_path = dir.path(ACTOR_FILES.last);
    write_atomic(&blob_path, &blob_of(ft, ck, &ft.actor)?)?;
    let avg_json = match avg {
        Some(a) => {
            let path = dir.path(AVERAGE_FILES.last);
            write_atomic(&path, &blob_of(ft, ck, &a.params)?)?;
            json!({"decay": a.decay, "blob": path.display().to_string(),
                   "best_validation": done.best_avg.map(|(i, sr)| json!({"iteration": i, "val_success_rate": sr}))})
        }
        None => serde_json::Value::Null,
    };
    println!(
        "{}: {} iterations of {:?} over {} envs; last SR {:.2}, return {:.1}; blob {}",
        ck.task,
        ft.iteration,
        run.method,
        run.s.envs,
        done.srs.last().copied().unwrap_or(0.0),
        done.rets.last().copied().unwrap_or(0.0),
        blob_path.display()
    );
    if json {
        println!(
            "{}",
            json!({"task": ck.task, "method": run.method.name(),
                   "iterations": ft.iteration, "minutes": done.minutes,
                   "best_validation": done.best.map(|(i, sr)| json!({"iteration": i, "val_success_rate": sr})),
                   "success_rate": done.srs.last(), "avg_return": done.rets.last(),
                   "blob": blob_path.display().to_string(), "actor_ema": avg_json,
                   "run_dir": run.out.display().to_string()})
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests;
