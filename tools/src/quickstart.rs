//! `lsdppo quickstart` (the README's main job on a small default) and `lsdppo bench
//! train`. Quickstart: expert demonstrations of one task → SDP pretraining → evaluation on
//! the trainer → export → the fixed-point policy in the simulator, with counted energy of
//! the SNN and of the ANN of the same widths; everything lands in `runs/quickstart/`
//! (report.md, summary.json, loss.svg, the dataset, checkpoint and blob), trained with the
//! settings of the committed `configs/fast.toml`. `bench train` times the trainer's own
//! pretraining step. Not for paper-scale runs (use the individual commands).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use expert::{GenConfig, generate};
use rand::{Rng, SeedableRng};
use serde_json::json;
use sim::Dataset;
use train::eval::{Backend, EvalConfig, EvalResult, evaluate, evaluate_blob};
use train::export::{ExportOptions, blob, safetensors_bytes, write_atomic};
use train::layers::{Mat, ParamSet};
use train::optim::AdamW;
use train::pretrain::{Checkpoint, PretrainConfig, Windows, checkpoint_path, train as run_train};
use train::sdp::SdpConfig;

use crate::train_cmds::ConfigFile;

/// Arguments of `lsdppo quickstart`.
#[derive(Debug, Args)]
pub struct QuickstartArgs {
    /// Task.
    #[arg(long, default_value = "hatch")]
    pub task: String,
    /// Demonstrations to generate.
    #[arg(long, default_value_t = 40)]
    pub demos: usize,
    /// Pretraining epochs.
    #[arg(long, default_value_t = 300)]
    pub epochs: usize,
    /// Evaluation episodes per backend.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Seed of everything.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run directory (replaced if it holds a previous quickstart).
    #[arg(long, default_value = "runs/quickstart")]
    pub out: PathBuf,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The curve plots of the commands; kept here for the commands that still name them by
/// this path.
use report::plot::line_svg;

/// The committed settings the quickstart trains with (also what the README and the
/// pretraining study scripts pass to `lsdppo pretrain --config`).
const FAST_CONFIG: &str = include_str!("../../configs/fast.toml");

/// The network and pretraining settings of a quickstart of `epochs` epochs: those of
/// `configs/fast.toml` (the CPU default network unless the file has a `[net]`), with the
/// warm-up and the EMA start scaled to keep their share of the run when `epochs` differs
/// from the file's.
fn settings(
    obs_dim: usize,
    action_dim: usize,
    epochs: usize,
    seed: u64,
) -> Result<(SdpConfig, PretrainConfig)> {
    let file = ConfigFile::parse(FAST_CONFIG, "configs/fast.toml")?;
    let net = file
        .net
        .unwrap_or_else(|| SdpConfig::cpu_default(obs_dim, action_dim));
    let base = file.train.unwrap_or_default();
    let of = base.epochs.max(1);
    let cfg = PretrainConfig {
        epochs,
        warmup_epochs: (epochs * base.warmup_epochs).div_ceil(of),
        ema_start_epoch: epochs * base.ema_start_epoch / of,
        seed,
        ..base
    };
    Ok((net, cfg))
}

fn eval_line(r: &EvalResult) -> String {
    format!(
        "| {} | {:.2} [{:.2}, {:.2}] | {:.2} | {:.1} | {:.3} | {:.3} |",
        r.backend,
        r.success_rate,
        r.success_ci95[0],
        r.success_ci95[1],
        r.avg_return,
        r.mean_length,
        r.energy_uj_per_chunk,
        r.ann_energy_uj_per_chunk
    )
}

/// `lsdppo quickstart`.
pub fn quickstart(args: &QuickstartArgs) -> Result<()> {
    let start = Instant::now();
    let dir = &args.out;
    if dir.exists() {
        if !dir.join("summary.json").exists() && std::fs::read_dir(dir)?.next().is_some() {
            bail!(
                "{} exists and is not a quickstart run; choose another --out",
                dir.display()
            );
        }
        std::fs::remove_dir_all(dir).with_context(|| format!("clearing {}", dir.display()))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;

    println!(
        "[1/5] {} expert demonstrations of `{}`…",
        args.demos, args.task
    );
    let mut gcfg = GenConfig::new(&args.task);
    (gcfg.episodes, gcfg.seed) = (args.demos, args.seed);
    let g = generate(&gcfg, &|_, _| {})?;
    if g.episodes.len() < args.demos {
        bail!(
            "the expert produced only {} of {} demonstrations",
            g.episodes.len(),
            args.demos
        );
    }
    let spec = sim::Env::new(&args.task, gcfg.params.clone())?
        .spec()
        .clone();
    let data = Dataset::new(spec, g.episodes)?;
    data.write(&dir.join(format!("{}.demos", args.task)))?;
    println!("      {} attempts, {:.1} s", g.attempts, g.seconds);

    println!(
        "[2/5] pretraining the CPU-default SDP for {} epochs…",
        args.epochs
    );
    let (net, cfg) = settings(
        data.spec.obs_dim,
        data.spec.action_dim,
        args.epochs,
        args.seed,
    )?;
    let mut ck = Checkpoint::new(&args.task, net, cfg, &data)?;
    let windows = Windows::of(&data, ck.net.config.horizon)?;
    let t = Instant::now();
    let mut last_sps = 0.0;
    run_train(
        &mut ck,
        &windows,
        args.epochs,
        Some(&checkpoint_path(dir)),
        &mut |r| {
            last_sps = r.samples_per_s;
            if r.epoch % 50 == 0 || r.epoch == r.epochs {
                println!(
                    "      epoch {}/{}: loss {:.4}, {:.0} samples/s",
                    r.epoch, r.epochs, r.loss, r.samples_per_s
                );
            }
        },
    )?;
    let train_s = t.elapsed().as_secs_f64();
    write_atomic(
        &dir.join("loss.svg"),
        line_svg("pretraining loss (ε-MSE)", "loss", &ck.losses).as_bytes(),
    )?;

    let ev = |backend| EvalConfig {
        task: args.task.clone(),
        episodes: args.episodes,
        seed: args.seed ^ 0xE7A1,
        backend,
        max_episode_steps: None,
        end_on_success: false,
        mean_path: false,
    };
    println!(
        "[3/5] evaluating the trainer's policy ({} episodes)…",
        args.episodes
    );
    let trainer = evaluate(&ck, &ev(Backend::Trainer))?;
    println!("[4/5] exporting the EMA weights…");
    let opts = ExportOptions::for_task(&args.task);
    let bytes = blob(&ck.net, &ck.ema, &ck.normalization, opts)?;
    let blob_path = dir.join(format!("{}.sdp", args.task));
    write_atomic(&blob_path, &bytes)?;
    write_atomic(
        &blob_path.with_extension("safetensors"),
        &safetensors_bytes(&ck.net, &ck.ema, &ck.normalization, opts)?,
    )?;
    println!(
        "[5/5] running the fixed-point policy ({} episodes)…",
        args.episodes
    );
    let fixed = evaluate_blob(&bytes, None, &ev(Backend::Fixed))?;
    let seconds = start.elapsed().as_secs_f64();

    let mut report = String::new();
    let _ = writeln!(report, "# Quickstart: `{}`\n", args.task);
    let _ = writeln!(
        report,
        "{} expert demonstrations ({} attempts), CPU-default SDP (H {}, M {}, T {}, K {}) pretrained for {} epochs \
         ({:.0} s, {last_sps:.0} samples/s), final loss {:.4}. Total {seconds:.0} s.\n",
        args.demos,
        g.attempts,
        ck.net.config.hidden,
        ck.net.config.blocks,
        ck.net.config.snn_t,
        ck.net.config.k_steps,
        args.epochs,
        train_s,
        ck.losses.last().copied().unwrap_or(f32::NAN)
    );
    let _ = writeln!(
        report,
        "| backend | success [95 % CI] | return | length | µJ/chunk (SNN, FP32 45 nm) | µJ/chunk (ANN, same widths) |"
    );
    let _ = writeln!(report, "|---|---|---|---|---|---|");
    let _ = writeln!(report, "{}", eval_line(&trainer));
    let _ = writeln!(report, "{}", eval_line(&fixed));
    let _ = writeln!(
        report,
        "\nEnergy is counted by infer-core on the operations it executed. Loss curve: `loss.svg`."
    );
    write_atomic(&dir.join("report.md"), report.as_bytes())?;
    let summary = json!({
        "task": fixed.task, "backend": fixed.backend, "episodes": fixed.episodes,
        "success_rate": fixed.success_rate, "success_ci95": fixed.success_ci95, "avg_return": fixed.avg_return,
        "mean_length": fixed.mean_length, "energy_uj_per_chunk": fixed.energy_uj_per_chunk,
        "ann_energy_uj_per_chunk": fixed.ann_energy_uj_per_chunk, "seconds": seconds,
        "run_dir": dir.display().to_string(),
        "trainer_success_rate": trainer.success_rate, "final_loss": ck.losses.last(),
        "demo_attempts": g.attempts, "train_seconds": train_s,
    });
    write_atomic(
        &dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    print!("\n{report}");
    println!("written to {}", dir.display());
    if args.json {
        println!("{summary}");
    }
    Ok(())
}

/// Arguments of `lsdppo bench train`.
#[derive(Debug, Args)]
pub struct BenchTrainArgs {
    /// Observation length of the benchmarked networks.
    #[arg(long, default_value_t = 31)]
    pub obs_dim: usize,
    /// Minimum measuring time per configuration, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Also time the PyTorch reference (python/lsdppo_ref) on the same step in this run and
    /// report the ratio; PYTHON defaults to python/.venv/bin/python if it exists, else
    /// python3.
    #[arg(long, value_name = "PYTHON")]
    pub against_pytorch: Option<Option<PathBuf>>,
    /// Threads of the PyTorch reference.
    #[arg(long, default_value_t = 2)]
    pub pytorch_threads: usize,
    /// Time only this configuration (default: both).
    #[arg(long, value_parser = ["cpu", "paper"])]
    pub only: Option<String>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo bench train`: samples/s of the pretraining step (the trainer's own
/// [`train::pretrain::train`] on one batch of 256 per epoch: noise draw, forward, backward
/// in its gradient chunks, AdamW) on seeded random windows; with `--against-pytorch`, the
/// PyTorch reference's samples/s on the same step right after each configuration, and the
/// ratio.
pub fn bench_train(args: &BenchTrainArgs) -> Result<serde_json::Value> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be a positive number");
    }
    let mut rows = Vec::new();
    let cpu = crate::cpu::CpuInfo::detect();
    println!("{}", cpu.line());
    let torch = match &args.against_pytorch {
        Some(python) => {
            let py = crate::pytorch::PyTorch::find(python.as_deref())?;
            println!(
                "PyTorch {} reference, {} threads, timed right after each configuration",
                py.version, args.pytorch_threads
            );
            if let Some(w) = crate::pytorch::load_warning(cpu.threads) {
                println!("{w}");
            }
            Some(py)
        }
        None => None,
    };
    let batch = 256;
    let base = PretrainConfig {
        // Long enough that the cosine schedule never ends during a measurement.
        epochs: usize::MAX / 2,
        batch,
        lr: 1e-4,
        lr_min: 1e-4,
        warmup_epochs: 0,
        ..Default::default()
    };
    println!(
        "pretraining step = forward + backward + AdamW on a batch of {batch}, both cores ({} gradient chunks)",
        base.chunks
    );
    for (name, net) in [
        ("cpu", SdpConfig::cpu_default(args.obs_dim, 7)),
        ("paper", SdpConfig::paper(args.obs_dim, 7)),
    ] {
        if args.only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let mut ck = bench_checkpoint(&net, &base);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let windows = Windows {
            obs: Mat::from_fn(net.obs_dim, batch, |_, _| rng.random_range(-1.0..1.0)),
            actions: Mat::from_fn(net.chunk_len(), batch, |_, _| rng.random_range(-1.0..1.0)),
        };
        // One epoch is one batch: one step of the trainer.
        let step = |ck: &mut Checkpoint| run_train(ck, &windows, ck.epoch + 1, None, &mut |_| {});
        step(&mut ck)?;
        let started = Instant::now();
        let mut steps = 0usize;
        while steps < 3 || started.elapsed().as_secs_f64() < args.seconds {
            step(&mut ck)?;
            steps += 1;
        }
        let sps = (steps * batch) as f64 / started.elapsed().as_secs_f64();
        let mut row =
            json!({"name": name, "hidden": net.hidden, "blocks": net.blocks, "samples_per_s": sps});
        let mut line = format!(
            "{name:<6} H {:>4} M {} T {}: {sps:>8.0} samples/s",
            net.hidden, net.blocks, net.snn_t
        );
        if let Some(py) = &torch {
            let r = py.bench("train", &net, args.seconds, args.pytorch_threads, batch)?;
            let theirs = r["samples_per_s"]
                .as_f64()
                .filter(|v| *v > 0.0)
                .ok_or_else(|| {
                    anyhow::anyhow!("the PyTorch reference printed no samples_per_s: {r}")
                })?;
            let _ = write!(
                line,
                "; PyTorch {theirs:.0} samples/s ({} threads): {:.2}×",
                args.pytorch_threads,
                sps / theirs
            );
            row["pytorch_samples_per_s"] = json!(theirs);
            row["ratio_vs_pytorch"] = json!(sps / theirs);
            row["pytorch_threads"] = json!(args.pytorch_threads);
        }
        println!("{line}");
        rows.push(row);
    }
    let out = json!({ "configs": rows, "cpu": cpu.json() });
    if args.json {
        println!("{out}");
    }
    Ok(out)
}

/// A fresh pretraining state of `net` for the benchmark (identity normalisation: the
/// windows are already in [-1, 1]).
fn bench_checkpoint(net: &SdpConfig, cfg: &PretrainConfig) -> Checkpoint {
    let mut params = ParamSet::new();
    let sdp = train::sdp::Sdp::new(net.clone(), &mut params, cfg.seed);
    let unit = |n: usize| (vec![-1.0f32; n], vec![1.0f32; n]);
    let ((obs_min, obs_max), (action_min, action_max)) = (unit(net.obs_dim), unit(net.action_dim));
    Checkpoint {
        task: "bench".into(),
        net: sdp,
        config: cfg.clone(),
        ema: params.clone(),
        optim: AdamW::new(&params, cfg.weight_decay),
        params,
        epoch: 0,
        global_step: 0,
        normalization: sim::record::Normalization {
            obs_min,
            obs_max,
            action_min,
            action_max,
        },
        losses: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quickstart_trains_with_the_committed_fast_config() {
        let text = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/fast.toml"),
        )
        .expect("configs/fast.toml");
        let file = ConfigFile::parse(&text, "configs/fast.toml").expect("parses");
        let (net, cfg) = settings(31, 7, 300, 9).expect("settings");
        // At the file's own epoch count the quickstart uses exactly the file's settings.
        let want = PretrainConfig {
            seed: 9,
            ..file.train.expect("[train]")
        };
        assert_eq!(cfg, want);
        assert_eq!(net, SdpConfig::cpu_default(31, 7));
        // The values the quickstart was written with (and the README quotes).
        assert_eq!((cfg.lr, cfg.lr_min, cfg.checkpoint_every), (1e-3, 1e-4, 50));
        // Other epoch counts keep the warm-up at 1/20 and the EMA start at 1/5 of the run.
        for e in 1..=400 {
            let (_, c) = settings(31, 7, e, 0).expect("settings");
            assert_eq!(
                (c.epochs, c.warmup_epochs, c.ema_start_epoch),
                (e, e.div_ceil(20), e / 5),
                "{e} epochs"
            );
        }
    }

    #[test]
    fn bench_train_times_the_trainer_and_keeps_its_keys() {
        let args = BenchTrainArgs {
            obs_dim: 9,
            seconds: 0.01,
            against_pytorch: None,
            pytorch_threads: 2,
            only: None,
            json: true,
        };
        let out = bench_train(&args).expect("bench");
        for row in out["configs"].as_array().expect("configs") {
            assert!(row["samples_per_s"].as_f64().expect("samples_per_s") > 0.0);
            let keys: Vec<&String> = row.as_object().expect("row").keys().collect();
            assert!(
                keys.iter().all(|k| !k.contains("pytorch")),
                "no PyTorch figure without --against-pytorch: {keys:?}"
            );
        }
        assert!(out["cpu"]["simd"].is_string());
        assert!(
            bench_train(&BenchTrainArgs {
                seconds: 0.0,
                ..args
            })
            .is_err()
        );
    }
}
