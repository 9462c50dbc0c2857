//! `lsdppo pretrain`, `lsdppo export` and `lsdppo eval`: thin commands over the `train`
//! crate with progress bars, metrics files and `--json` summaries. Not for the training
//! mathematics (see `train`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;
use sim::Dataset;
use train::eval::{Backend, EvalConfig, EvalResult, evaluate, evaluate_blob};
use train::export::{ExportOptions, blob, safetensors_bytes, write_atomic};
use train::pretrain::{
    Checkpoint, EpochReport, PretrainConfig, Windows, checkpoint_path, train as run_train,
};
use train::sdp::SdpConfig;

/// Network size presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum NetPreset {
    /// Widths 256, M = 2, T = 3, K = 20.
    Cpu,
    /// The paper's widths 2048, M = 1, condition [512, 64].
    Paper,
}

/// Arguments of `lsdppo pretrain`.
#[derive(Debug, Args)]
pub struct PretrainArgs {
    /// Demonstrations written by `lsdppo demos`.
    #[arg(long)]
    pub demos: PathBuf,
    /// Run directory (checkpoint `pretrain.ckpt`, `metrics.jsonl`).
    #[arg(long)]
    pub out: PathBuf,
    /// Network preset (ignored with --config).
    #[arg(long, value_enum, default_value_t = NetPreset::Cpu)]
    pub preset: NetPreset,
    /// TOML file with `[net]` (SdpConfig) and/or `[train]` (PretrainConfig) tables.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Network kind: snn (the SDP) or ann (the DP baseline: the ANN diffusion MLP of the
    /// same widths, two Mish layers); applied to the preset or the config's `[net]`.
    #[arg(long, value_enum, default_value_t = KindArg::Snn)]
    pub kind: KindArg,
    /// Width of the hidden layers (overrides the preset's or the config's `hidden`).
    #[arg(long, value_name = "H")]
    pub hidden: Option<usize>,
    /// Number of residual blocks M (SNN) or Mish layers (ANN); overrides the preset's or
    /// the config's `blocks`.
    #[arg(long, value_name = "M")]
    pub blocks: Option<usize>,
    /// Epochs (overrides the config).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Seed (overrides the config).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Weight λ of the firing-rate penalty (overrides the config's `spike_penalty`): the
    /// loss becomes ε-MSE + λ × the SNN's mean spikes per neuron and timestep; 0 is off.
    #[arg(long, value_name = "LAMBDA")]
    pub spike_penalty: Option<f32>,
    /// Continue the run in --out from its checkpoint (with its own epochs, seed and
    /// settings: --epochs, --seed or --config that differ are refused).
    #[arg(long)]
    pub resume: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `--kind` of `lsdppo pretrain`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KindArg {
    /// Spiking diffusion policy.
    Snn,
    /// ANN diffusion MLP (DP).
    Ann,
}

/// A pretraining config file: `[net]` (SdpConfig) and/or `[train]` (PretrainConfig);
/// unknown keys are errors, unlisted fields keep their defaults.
#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ConfigFile {
    /// The network, if the file fixes it.
    pub(crate) net: Option<SdpConfig>,
    /// The training settings, if the file lists any.
    pub(crate) train: Option<PretrainConfig>,
}

impl ConfigFile {
    /// Parses the TOML `text` of the file named `origin` (for the error message).
    pub(crate) fn parse(text: &str, origin: &str) -> Result<Self> {
        toml::from_str(text).with_context(|| format!("parsing {origin}"))
    }
}

/// The progress bar of the long subcommands (position, message, elapsed time, ETA).
pub(crate) fn bar(len: u64, prefix: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_prefix(prefix.to_owned());
    pb
}

/// `lsdppo pretrain`.
pub fn pretrain(args: &PretrainArgs) -> Result<()> {
    let data = Dataset::read(&args.demos, None)?;
    let task = data.spec.name.clone();
    // Removed again if the run fails before writing anything into it.
    let _run = train::run::RunDir::create(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let ckpt = checkpoint_path(&args.out);
    let mut ck = if args.resume {
        let ck = Checkpoint::load(&ckpt)?;
        if ck.task != task {
            bail!(
                "{} is a run of task `{}`, the demos are `{task}`",
                ckpt.display(),
                ck.task
            );
        }
        // A resumed run keeps its own schedule: settings that would change it are refused,
        // not ignored.
        if let Some(e) = args.epochs.filter(|e| *e != ck.config.epochs) {
            bail!(
                "--resume continues the run's schedule of {} epochs; --epochs {e} would change it (start a new run instead)",
                ck.config.epochs
            );
        }
        if let Some(s) = args.seed.filter(|s| *s != ck.config.seed) {
            bail!(
                "--resume continues the run's seed {}; --seed {s} differs",
                ck.config.seed
            );
        }
        if let Some(l) = args
            .spike_penalty
            .filter(|l| l.to_bits() != ck.config.spike_penalty.to_bits())
        {
            bail!(
                "--resume continues the run's spike penalty {}; --spike-penalty {l} differs",
                ck.config.spike_penalty
            );
        }
        if args.hidden.is_some() || args.blocks.is_some() {
            bail!(
                "--hidden and --blocks are for new runs; a resumed run keeps the network in its checkpoint"
            );
        }
        if let Some(p) = &args.config {
            bail!(
                "--config {} is for new runs; a resumed run keeps the settings in its checkpoint",
                p.display()
            );
        }
        ck
    } else {
        if ckpt.exists() {
            bail!(
                "{} exists; pass --resume to continue it or choose another --out",
                ckpt.display()
            );
        }
        let file = match &args.config {
            Some(p) => ConfigFile::parse(
                &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
                &p.display().to_string(),
            )?,
            None => ConfigFile::default(),
        };
        let (od, ad) = (data.spec.obs_dim, data.spec.action_dim);
        let mut net = file.net.unwrap_or_else(|| match args.preset {
            NetPreset::Cpu => SdpConfig::cpu_default(od, ad),
            NetPreset::Paper => SdpConfig::paper(od, ad),
        });
        if let Some(h) = args.hidden {
            net.hidden = h;
        }
        if args.kind == KindArg::Ann {
            net = net.ann_of();
        }
        if let Some(m) = args.blocks {
            net.blocks = m;
        }
        if net.hidden == 0 || net.blocks == 0 {
            bail!(
                "the network needs hidden ≥ 1 and blocks ≥ 1 (got hidden {}, blocks {})",
                net.hidden,
                net.blocks
            );
        }
        let mut cfg = file.train.unwrap_or_default();
        if let Some(e) = args.epochs {
            cfg.epochs = e;
            cfg.warmup_epochs = cfg.warmup_epochs.min(e.div_ceil(10));
            cfg.ema_start_epoch = cfg.ema_start_epoch.min(e / 5);
        }
        if let Some(s) = args.seed {
            cfg.seed = s;
        }
        if let Some(l) = args.spike_penalty {
            cfg.spike_penalty = l;
        }
        Checkpoint::new(&task, net, cfg, &data)?
    };
    let windows = Windows::of(&data, ck.net.config.horizon)?;
    // Lines past the checkpoint's epoch (written before a crash) are dropped on resume.
    let mut metrics = train::run::RunDir::at(&args.out)
        .metrics_by("epoch", args.resume.then_some(ck.epoch as u64))?;
    let total = ck.config.epochs;
    let pb = bar(total as u64, &format!("pretrain {task}"));
    pb.set_position(ck.epoch as u64);
    let mut last = None;
    let mut write_err = None;
    let mut on_epoch = |r: &EpochReport| {
        pb.set_position(r.epoch as u64);
        pb.set_message(format!(
            "loss {:.4}, {:.0} samples/s",
            r.loss, r.samples_per_s
        ));
        let mut line =
            json!({"epoch": r.epoch, "loss": r.loss, "lr": r.lr, "samples_per_s": r.samples_per_s});
        if let Some(rate) = r.spike_rate {
            line["spike_rate"] = json!(rate);
        }
        if let Err(e) = metrics.append(&line) {
            write_err.get_or_insert(e);
        }
        last = Some(*r);
    };
    run_train(&mut ck, &windows, total, Some(&ckpt), &mut on_epoch)?;
    pb.finish_and_clear();
    if let Some(e) = write_err {
        return Err(e.into());
    }
    let loss = ck.losses.last().copied().unwrap_or(f32::NAN);
    let sps = last.map_or(0.0, |r| r.samples_per_s);
    println!(
        "{task}: {} epochs over {} windows, final loss {loss:.4}, {sps:.0} samples/s; checkpoint {}",
        ck.epoch,
        windows.len(),
        ckpt.display()
    );
    let rate = last.and_then(|r| r.spike_rate);
    if let Some(rate) = rate {
        println!(
            "spike rate {rate:.4} per neuron and timestep (last epoch), penalty weight {}",
            ck.config.spike_penalty
        );
    }
    if args.json {
        let mut line = json!({"task": task, "epochs": ck.epoch, "windows": windows.len(),
               "loss": loss, "samples_per_s": sps, "checkpoint": ckpt.display().to_string(),
               "spike_penalty": ck.config.spike_penalty});
        if let Some(rate) = rate {
            line["spike_rate"] = json!(rate);
        }
        println!("{line}");
    }
    Ok(())
}

/// Arguments of `lsdppo export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// A checkpoint written by `lsdppo pretrain`.
    #[arg(long)]
    pub ckpt: PathBuf,
    /// Output blob (a `.safetensors` file is written beside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Bits of the quantized weights: 8, 16, or 32 (two i16 planes, 31 significant bits:
    /// the fixed path then agrees with f32 about as well as two f32 implementations, at
    /// twice the ACs and MACs of 16).
    #[arg(long, default_value_t = 16, value_parser = parse_bits)]
    pub weight_bits: u8,
    /// Leave the f32 weights out (a flight blob; infer-core's f32 path then refuses it).
    #[arg(long)]
    pub no_f32: bool,
    /// Replace an existing blob and safetensors file (refused otherwise).
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

pub(crate) fn parse_bits(s: &str) -> std::result::Result<u8, String> {
    match s {
        "8" => Ok(8),
        "16" => Ok(16),
        "32" => Ok(32),
        _ => Err(format!("weight bits must be 8, 16 or 32, not `{s}`")),
    }
}

/// `lsdppo export`.
pub fn export(args: &ExportArgs) -> Result<()> {
    let st_path = args.out.with_extension("safetensors");
    if st_path == args.out {
        bail!(
            "--out {} names the blob; the safetensors file is written beside it (give e.g. {})",
            args.out.display(),
            args.out.with_extension("sdp").display()
        );
    }
    let existing = [&args.out, &st_path].into_iter().find(|p| p.exists());
    if let Some(p) = existing.filter(|_| !args.force) {
        bail!("{} exists; pass --force to replace it", p.display());
    }
    let ck = Checkpoint::load(&args.ckpt)?;
    let opts = ExportOptions {
        weight_bits: args.weight_bits,
        with_f32: !args.no_f32,
        ..ExportOptions::for_task(&ck.task)
    };
    let bytes = blob(&ck.net, &ck.ema, &ck.normalization, opts)?;
    infer_core::Model::from_bytes(&bytes)
        .map_err(|e| anyhow::anyhow!("exported blob does not validate: {e}"))?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomic(&args.out, &bytes)?;
    write_atomic(
        &st_path,
        &safetensors_bytes(&ck.net, &ck.ema, &ck.normalization, opts)?,
    )?;
    println!(
        "{}: {} bytes (i{} weights{}), EMA weights of epoch {}; safetensors {}",
        args.out.display(),
        bytes.len(),
        args.weight_bits,
        if args.no_f32 { "" } else { " + f32" },
        ck.epoch,
        st_path.display()
    );
    if args.json {
        println!(
            "{}",
            json!({"out": args.out.display().to_string(), "blob_bytes": bytes.len(), "weight_bits": args.weight_bits,
                   "safetensors": st_path.display().to_string(), "task": ck.task})
        );
    }
    Ok(())
}

/// Backend names on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    /// The trainer's forward pass (needs a checkpoint).
    Trainer,
    /// infer-core f32.
    F32,
    /// infer-core fixed point.
    Fixed,
}

/// Arguments of `lsdppo eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A checkpoint (`.ckpt`) or an exported blob (`.sdp`).
    #[arg(long)]
    pub model: PathBuf,
    /// Task name.
    #[arg(long)]
    pub task: String,
    /// Episodes.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which implementation acts.
    #[arg(long, value_enum, default_value_t = BackendArg::Fixed)]
    pub backend: BackendArg,
    /// Episode length override, control steps.
    #[arg(long)]
    pub max_episode_steps: Option<usize>,
    /// End each episode at its first success.
    #[arg(long)]
    pub end_on_success: bool,
    /// Sample each chunk along the mean path of the reverse chain (no per-step DDPM
    /// noise; the f32 and fixed backends): how much the sampling noise costs.
    #[arg(long)]
    pub mean_path: bool,
    /// Save the successful episode of lowest index as a one-episode dataset (poses for
    /// `lsdppo plot-episode` and `lsdppo report`); nothing is written if none succeeded.
    #[arg(long)]
    pub save_success: Option<PathBuf>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

fn is_checkpoint(path: &Path) -> Result<bool> {
    let mut head = [0u8; 8];
    let mut f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    std::io::Read::read_exact(&mut f, &mut head)
        .with_context(|| format!("{}: too short to be a model", path.display()))?;
    Ok([
        train::pretrain::CKPT_MAGIC,
        train::pretrain::CKPT_MAGIC_V2,
        train::pretrain::CKPT_MAGIC_V1,
    ]
    .contains(&&head))
}

/// `lsdppo eval`.
pub fn eval(args: &EvalArgs) -> Result<()> {
    let backend = match args.backend {
        BackendArg::Trainer => Backend::Trainer,
        BackendArg::F32 => Backend::F32,
        BackendArg::Fixed => Backend::Fixed,
    };
    let cfg = EvalConfig {
        task: args.task.clone(),
        episodes: args.episodes,
        seed: args.seed,
        backend,
        max_episode_steps: args.max_episode_steps,
        end_on_success: args.end_on_success,
        mean_path: args.mean_path,
    };

    let checkpoint = is_checkpoint(&args.model)?;
    // Where the successful episode goes must be writable before the evaluation runs.
    if let Some(dir) = (args.save_success.as_deref())
        .and_then(Path::parent)
        .filter(|d| !d.as_os_str().is_empty())
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    eprintln!(
        "evaluating {} episodes of {} on the {} backend…",
        args.episodes,
        args.task,
        backend.name()
    );
    let r = if checkpoint {
        evaluate(&Checkpoint::load(&args.model)?, &cfg)?
    } else {
        let bytes = std::fs::read(&args.model)
            .with_context(|| format!("reading {}", args.model.display()))?;
        evaluate_blob(&bytes, None, &cfg).with_context(|| args.model.display().to_string())?
    };
    // The results first: a failure to save the episode must not lose them.
    println!("{}", eval_line(&r));
    if args.json {
        println!("{}", eval_json(&r));
    }
    if let Some(path) = &args.save_success {
        save_success(
            &r,
            path,
            &format!("lsdppo eval --model {}", args.model.display()),
            args.seed,
        )?;
    }
    Ok(())
}

/// Writes the first successful episode of `r` (if any) as a one-episode dataset.
pub fn save_success(r: &EvalResult, path: &Path, source: &str, seed: u64) -> Result<()> {
    let Some(ep) = &r.first_success else {
        return Ok(());
    };
    let spec = sim::Env::new(&r.task, sim::Params::default())?
        .spec()
        .clone();
    let mut data = sim::Dataset::new(spec, vec![ep.clone()])?;
    data.generator = Some(sim::record::Generator {
        source: source.to_string(),
        seed,
        noise: 0.0,
        attempts: r.episodes,
        successes: (r.success_rate * r.episodes as f64).round() as usize,
        retries: None,
        shard: None,
    });
    data.seal()?;
    data.write(path)?;
    Ok(())
}

/// The human-readable summary line of an evaluation.
pub fn eval_line(r: &EvalResult) -> String {
    format!(
        "{} / {}: success {:.3} [{:.3}, {:.3}] over {} episodes, return {:.2}, length {:.1}, {:.2} µJ per chunk (ANN {:.2}), {:.1} µJ per episode",
        r.task,
        r.backend,
        r.success_rate,
        r.success_ci95[0],
        r.success_ci95[1],
        r.episodes,
        r.avg_return,
        r.mean_length,
        r.energy_uj_per_chunk,
        r.ann_energy_uj_per_chunk,
        r.energy_uj_per_episode
    )
}

/// The `--json` object of an evaluation (the shape `lsdppo report` reads).
pub fn eval_json(r: &EvalResult) -> serde_json::Value {
    let finite = |v: f64| {
        if v.is_finite() {
            json!(v)
        } else {
            serde_json::Value::Null
        }
    };
    json!({"task": r.task, "backend": r.backend, "episodes": r.episodes, "success_rate": r.success_rate,
           "success_ci95": r.success_ci95, "avg_return": r.avg_return, "mean_length": r.mean_length,
           "energy_uj_per_chunk": finite(r.energy_uj_per_chunk), "ann_energy_uj_per_chunk": finite(r.ann_energy_uj_per_chunk),
           "energy_uj_per_chunk_by_preset": r.energy_uj_per_chunk_by_preset.iter()
               .map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
           "energy_uj_per_episode": finite(r.energy_uj_per_episode),
           "energy_uj_per_episode_by_preset": r.energy_uj_per_episode_by_preset.iter()
               .map(|(k, v)| (k.to_string(), json!(v))).collect::<serde_json::Map<_, _>>(),
           "failed_by_stage": r.failed_by_stage})
}

#[cfg(test)]
mod tests {
    use super::ConfigFile;

    #[test]
    fn the_committed_fast_config_parses_and_keeps_defaults() {
        let text = include_str!("../../configs/fast.toml");
        let file: ConfigFile = toml::from_str(text).expect("configs/fast.toml parses");
        let t = file.train.expect("[train]");
        assert_eq!(t.epochs, 300);
        assert!((t.lr - 1e-3).abs() < 1e-9);
        assert_eq!(t.batch, 256, "unlisted fields keep their defaults");
        assert!(file.net.is_none());
        assert!(
            toml::from_str::<ConfigFile>("[train]\nepocs = 3").is_err(),
            "typos are errors"
        );
    }
}

#[cfg(test)]
mod command_tests;
