//! `lsdppo energy` and `lsdppo bench infer`: run infer-core's counting kernel on a blob
//! (or a seeded synthetic model of a named shape, built by `train::energy`) and report
//! counted operations, energy under every preset in both accountings (`executed`: what
//! the kernels ran, the default; `paper`: every layer at every denoising step), and
//! latency. Not for training or
//! evaluation in the simulator, nor for the synthetic models themselves (`train::energy`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use infer_core::{EnergyModel, I16F16, Model, ModelKind, ModelSpec, OpCounts};
use serde_json::{Value, json};
use train::energy::{self, Buffers, act_options, count_chunk, observation, synthetic_blob};

/// Named model shapes for synthetic models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// The project's CPU default: widths 256, M = 2, T = 3, K = 20, condition [256, 64].
    Cpu,
    /// The paper's widths: 2048, M = 1, time 32, condition [512, 64], K = 20.
    Paper,
}

/// Network kind of a synthetic model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Kind {
    /// Spiking diffusion policy.
    Snn,
    /// ANN diffusion MLP (the DP / DPPO baselines).
    Ann,
}

/// Numeric path of infer-core.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Path {
    /// Integer fixed point (what flies).
    Fixed,
    /// f32 reference.
    F32,
}

/// Which model a command runs: a blob file, or a synthetic model of a preset's shape with
/// seeded random weights (`lsdppo energy`, `lsdppo crosscheck`).
#[derive(Debug, Clone, Args)]
pub struct ModelSource {
    /// A model blob exported by `lsdppo export`.
    #[arg(long, conflicts_with = "random", required_unless_present = "random")]
    pub model: Option<PathBuf>,
    /// Build a synthetic model of this shape with seeded random weights instead.
    #[arg(long, value_enum)]
    pub random: Option<Preset>,
    /// Observation length of the synthetic model.
    #[arg(long, default_value_t = 31, requires = "random")]
    pub obs_dim: u16,
    /// Network kind of the synthetic model.
    #[arg(long, value_enum, default_value_t = Kind::Snn, requires = "random")]
    pub kind: Kind,
}

impl ModelSource {
    /// The blob's bytes: the file, or the synthetic model with weights from `seed`.
    pub fn blob(&self, seed: u64) -> Result<Vec<u8>> {
        match (&self.model, self.random) {
            (Some(path), _) => std::fs::read(path)
                .with_context(|| format!("reading model blob {}", path.display())),
            (None, Some(preset)) => Ok(synthetic_blob(
                &preset_spec(preset, self.kind, self.obs_dim),
                seed,
            )?),
            (None, None) => bail!("give --model <file> or --random <preset>"),
        }
    }

    /// The validated model of `blob`, errors naming the file.
    pub fn parse<'a>(&self, blob: &'a [u8]) -> Result<Model<'a>> {
        Model::from_bytes(blob).map_err(|e| match &self.model {
            Some(p) => anyhow::anyhow!("{}: {e}", p.display()),
            None => anyhow::anyhow!("{e}"),
        })
    }
}

/// Arguments of `lsdppo energy`.
#[derive(Debug, Args)]
pub struct EnergyArgs {
    /// The model: a blob file or a synthetic one.
    #[command(flatten)]
    pub source: ModelSource,
    /// Seed of the synthetic weights, the observation and the sampler noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Which numeric path runs.
    #[arg(long, value_enum, default_value_t = Path::Fixed)]
    pub path: Path,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
    /// Fail (exit code 1, measured and allowed figures in the message) when one chunk's
    /// executed energy under --preset exceeds this many µJ.
    #[arg(long)]
    pub budget_uj: Option<f64>,
    /// The energy preset --budget-uj is priced with (fp32_45nm, int32_45nm, int16_45nm,
    /// int8_45nm).
    #[arg(long, default_value = "fp32_45nm")]
    pub preset: String,
    /// Fail when one chunk executes more accumulates (ACs) than this.
    #[arg(long)]
    pub budget_acs: Option<u64>,
    /// Fail when one chunk executes more multiply-accumulates (MACs) than this.
    #[arg(long)]
    pub budget_macs: Option<u64>,
}

impl EnergyArgs {
    /// The budget flags.
    pub fn limits(&self) -> crate::energy_budget::Limits {
        crate::energy_budget::Limits {
            uj: self.budget_uj,
            preset: self.preset.clone(),
            acs: self.budget_acs,
            macs: self.budget_macs,
        }
    }
}

impl From<Preset> for energy::Preset {
    fn from(p: Preset) -> Self {
        match p {
            Preset::Cpu => Self::Cpu,
            Preset::Paper => Self::Paper,
        }
    }
}

impl From<Kind> for ModelKind {
    fn from(k: Kind) -> Self {
        match k {
            Kind::Snn => Self::Snn,
            Kind::Ann => Self::Ann,
        }
    }
}

impl From<Path> for energy::Path {
    fn from(p: Path) -> Self {
        match p {
            Path::Fixed => Self::Fixed,
            Path::F32 => Self::F32,
        }
    }
}

/// The spec of a synthetic preset ([`energy::preset_spec`] with the command-line names).
pub fn preset_spec(preset: Preset, kind: Kind, obs_dim: u16) -> ModelSpec {
    energy::preset_spec(preset.into(), kind.into(), obs_dim)
}

/// µJ per preset of `counts` in the executed (`paper` false) or paper accounting.
fn energy_object(counts: &OpCounts, paper: bool) -> Value {
    let map: serde_json::Map<String, Value> = EnergyModel::PRESETS
        .iter()
        .map(|p| {
            let uj = if paper {
                p.of_paper(counts)
            } else {
                p.of(counts)
            };
            (p.name.to_string(), json!(uj))
        })
        .collect();
    Value::Object(map)
}

/// What `lsdppo energy` prints: the human-readable table and the JSON summary.
#[derive(Debug)]
pub struct EnergyReport {
    /// The table for people.
    pub text: String,
    /// The `--json` object.
    pub json: Value,
}

/// `lsdppo energy`.
pub fn energy(args: &EnergyArgs) -> Result<()> {
    let limits = args.limits();
    limits.validate()?;
    let mut report = energy_report(args)?;
    let verdict = limits
        .any()
        .then(|| limits.check(&report.json))
        .transpose()?;
    if let Some(v) = &verdict {
        report.text += &v.text();
        report.json["budget"] = v.json();
    }
    print!("{}", report.text);
    if args.json {
        println!("{}", report.json);
    }
    match verdict {
        Some(v) if !v.within() => bail!(v.failure()),
        _ => Ok(()),
    }
}

/// Runs one chunk as `lsdppo energy` does and builds its report.
pub fn energy_report(args: &EnergyArgs) -> Result<EnergyReport> {
    use std::fmt::Write as _;
    let blob = args.source.blob(args.seed)?;
    let model = args.source.parse(&blob)?;
    let spec = *model.spec();
    let obs = observation(&model, args.seed);
    let counts = count_chunk(&model, &obs, args.seed, args.path.into())?;
    // The ANN-equivalent of the same widths, counted by the same kernel.
    let ann_counts = match spec.kind {
        ModelKind::Snn => {
            energy::synthetic_counts(&spec.ann_equivalent(), args.seed, args.path.into())?
        }
        ModelKind::Ann => counts,
    };
    let layers: Vec<Value> = (0..spec.layer_count())
        .map(|l| {
            let c = counts.layers[l];
            let g = spec.layer(l);
            json!({
                "name": spec.layer_name(l), "fan_in": g.fan_in, "fan_out": g.fan_out,
                "synaptic": g.synaptic, "calls": c.calls, "macs": c.macs, "acs": c.acs,
                "spikes_in": c.spikes_in, "spikes_out": c.spikes_out, "neuron_updates": c.neuron_updates,
            })
        })
        .collect();
    let kind = match spec.kind {
        ModelKind::Snn => "snn",
        ModelKind::Ann => "ann",
    };
    let path = match args.path {
        Path::Fixed => "fixed-point",
        Path::F32 => "f32",
    };
    let mut text = String::new();
    writeln!(
        text,
        "{kind} model: obs_dim {}, K {}, T {}, hidden {}, blocks {}, {path} path, one action chunk ({} denoising steps)",
        spec.obs_dim, spec.k_steps, spec.snn_t, spec.hidden, spec.blocks, counts.denoise_steps
    )?;
    let header = [
        "layer",
        "in",
        "out",
        "calls",
        "MACs",
        "ACs",
        "spikes in",
        "spikes out",
    ];
    writeln!(
        text,
        "{:<12} {:>6} {:>6} {:>6} {:>12} {:>12} {:>10} {:>10}",
        header[0], header[1], header[2], header[3], header[4], header[5], header[6], header[7]
    )?;
    for l in 0..spec.layer_count() {
        let (c, g) = (counts.layers[l], spec.layer(l));
        writeln!(
            text,
            "{:<12} {:>6} {:>6} {:>6} {:>12} {:>12} {:>10} {:>10}",
            spec.layer_name(l),
            g.fan_in,
            g.fan_out,
            c.calls,
            c.macs,
            c.acs,
            c.spikes_in,
            c.spikes_out
        )?;
    }
    writeln!(
        text,
        "total: {} MACs, {} ACs, {} spikes, {} LIF updates",
        counts.macs(),
        counts.acs(),
        counts.spikes(),
        counts.neuron_updates()
    )?;
    writeln!(
        text,
        "paper accounting (every layer at every denoising step): {} MACs, {} ACs; ANN-equivalent {} MACs",
        counts.paper_macs, counts.paper_acs, ann_counts.paper_macs
    )?;
    writeln!(
        text,
        "{:<12} {:>14} {:>14} {:>20} {:>20}",
        "µJ per chunk", "executed", "paper", "ANN-equiv. executed", "ANN-equiv. paper"
    )?;
    for p in EnergyModel::PRESETS {
        writeln!(
            text,
            "{:<12} {:>14.3} {:>14.3} {:>20.3} {:>20.3}",
            p.name,
            p.of(&counts),
            p.of_paper(&counts),
            p.of(&ann_counts),
            p.of_paper(&ann_counts)
        )?;
    }
    let json = json!({
        "kind": kind, "obs_dim": spec.obs_dim, "k_steps": spec.k_steps,
        "macs": counts.macs(), "acs": counts.acs(),
        "energy_uj": energy_object(&counts, false),
        "ann_equivalent_energy_uj": energy_object(&ann_counts, false),
        "ann_equivalent_macs": ann_counts.macs(),
        "spikes": counts.spikes(),
        "layers": layers,
        "accounting": "executed",
        "paper_accounting": {
            "macs": counts.paper_macs, "acs": counts.paper_acs,
            "energy_uj": energy_object(&counts, true),
            "ann_equivalent_energy_uj": energy_object(&ann_counts, true),
        },
    });
    Ok(EnergyReport { text, json })
}

/// Arguments of `lsdppo bench infer`.
#[derive(Debug, Args)]
pub struct BenchInferArgs {
    /// Observation length of the benchmarked models (31: the capping task's in the paper).
    #[arg(long, default_value_t = 31)]
    pub obs_dim: u16,
    /// Minimum measuring time per configuration, seconds.
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Also time the PyTorch reference (python/lsdppo_ref) on the same batch-1 chunk in this
    /// run and report the ratios; PYTHON defaults to python/.venv/bin/python if it exists,
    /// else python3.
    #[arg(long, value_name = "PYTHON")]
    pub against_pytorch: Option<Option<std::path::PathBuf>>,
    /// Threads of the PyTorch reference.
    #[arg(long, default_value_t = 2)]
    pub pytorch_threads: usize,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// Median wall time of `f` in µs: one warm-up, then runs until `seconds` and ≥ 5 runs.
fn median_us(seconds: f64, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 5 || start.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64() * 1e6);
        if times.len() >= 10_000 {
            break;
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// `lsdppo bench infer`: median µs of one `act` on the fixed and f32 paths; with
/// `--against-pytorch`, the PyTorch reference's batch-1 chunk of the same network (its
/// default initialisation, the same widths) timed right after, and the ratios.
pub fn bench_infer(args: &BenchInferArgs) -> Result<Value> {
    if !(args.seconds.is_finite() && args.seconds > 0.0) {
        bail!("--seconds must be a positive number");
    }
    let cpu = crate::cpu::CpuInfo::detect();
    println!("{}", cpu.line());
    println!(
        "infer-core kernels dispatched at SIMD level {}",
        infer_core::simd::level()
    );
    let torch = match &args.against_pytorch {
        Some(python) => Some(crate::pytorch::PyTorch::find(python.as_deref())?),
        None => None,
    };
    let configs = [
        ("cpu-snn", Preset::Cpu, Kind::Snn),
        ("paper-snn", Preset::Paper, Kind::Snn),
        ("cpu-ann", Preset::Cpu, Kind::Ann),
        ("paper-ann", Preset::Paper, Kind::Ann),
    ];
    let mut rows = Vec::new();
    println!(
        "one act = one action chunk, all K = 20 denoising steps, batch 1, one thread; median of ≥ {} s",
        args.seconds
    );
    if let Some(py) = &torch {
        println!(
            "PyTorch {} reference: the same chunk, {} threads, timed right after each configuration",
            py.version, args.pytorch_threads
        );
        if let Some(w) = crate::pytorch::load_warning(cpu.threads) {
            println!("{w}");
        }
    }
    println!(
        "{:<10} {:<6} {:>12} {:>16} {:>12} {:>14}",
        "config",
        "path",
        "act µs",
        "workspace bytes",
        "blob bytes",
        if torch.is_some() {
            "PyTorch / ours"
        } else {
            ""
        }
    );
    for (name, preset, kind) in configs {
        let spec = preset_spec(preset, kind, args.obs_dim);
        let blob = synthetic_blob(&spec, 1)?;
        let model = Model::from_bytes(&blob)?;
        let obs = observation(&model, 1);
        let obs_q = energy::quantize(&obs);
        let opts = act_options(1);
        let mut ours = Vec::new();
        for path in [Path::Fixed, Path::F32] {
            let mut counts = OpCounts::default();
            let us = match path {
                Path::Fixed => {
                    let mut b = Buffers::<I16F16>::new(&model);
                    median_us(args.seconds, || {
                        Ok(b.act(&model, &obs_q, opts, &mut counts).map(|_| ())?)
                    })?
                }
                Path::F32 => {
                    let mut b = Buffers::<f32>::new(&model);
                    median_us(args.seconds, || {
                        Ok(b.act(&model, &obs, opts, &mut counts).map(|_| ())?)
                    })?
                }
            };
            let path_name = match path {
                Path::Fixed => "fixed",
                Path::F32 => "f32",
            };
            ours.push((path_name, us, model.workspace_size().bytes()));
        }
        let pytorch_us = match &torch {
            Some(py) => {
                let net = train_config_of(&spec);
                let r = py.bench("infer", &net, args.seconds, args.pytorch_threads, 1)?;
                Some(r["chunk_us"].as_f64().filter(|v| *v > 0.0).ok_or_else(|| {
                    anyhow::anyhow!("the PyTorch reference printed no chunk_us: {r}")
                })?)
            }
            None => None,
        };
        for (path_name, us, ws) in ours {
            let mut row = json!({
                "name": name, "path": path_name, "act_us": us, "workspace_bytes": ws, "blob_bytes": blob.len(),
            });
            let ratio = match pytorch_us {
                Some(p) => {
                    row["pytorch_us"] = json!(p);
                    row["ratio_vs_pytorch"] = json!(p / us);
                    row["pytorch_threads"] = json!(args.pytorch_threads);
                    format!("{:>13.2}×", p / us)
                }
                None => String::new(),
            };
            println!(
                "{name:<10} {path_name:<6} {us:>12.1} {ws:>16} {:>12} {ratio}",
                blob.len()
            );
            rows.push(row);
        }
        if let Some(p) = pytorch_us {
            println!("{name:<10} {:<6} {p:>12.1}", "torch");
        }
    }
    if torch.is_some() {
        println!(
            "\"PyTorch / ours\": the PyTorch chunk's median µs over ours (> 1: ours is faster), same machine, same run"
        );
    }
    // The SIMD level infer-core's kernels dispatched to on this CPU (pulp's name: V4 is
    // AVX-512, V3 AVX2 + FMA, Scalar the baseline).
    let out =
        json!({ "configs": rows, "cpu": cpu.json(), "infer_core_simd": infer_core::simd::level() });
    if args.json {
        println!("{out}");
    }
    Ok(out)
}

/// The trainer's configuration of the network a synthetic preset spec describes (what the
/// PyTorch reference builds for the side-by-side chunk).
fn train_config_of(spec: &ModelSpec) -> train::sdp::SdpConfig {
    let mut c = train::sdp::SdpConfig::cpu_default(spec.obs_dim.into(), spec.action_dim.into());
    c.horizon = spec.horizon.into();
    c.k_steps = spec.k_steps.into();
    c.k_finetune = spec.k_finetune.into();
    c.hidden = spec.hidden.into();
    c.blocks = spec.blocks.into();
    c.snn_t = spec.snn_t.into();
    c.time_dim = spec.time_dim.into();
    c.time_hidden = spec.time_hidden.into();
    c.time_out = spec.time_out.into();
    c.cond_hidden = spec.cond_hidden.into();
    c.cond_out = spec.cond_out.into();
    c.lif_beta = spec.lif_beta;
    c.lif_threshold = spec.lif_threshold;
    c.ln_eps = spec.ln_eps;
    c.kind = match spec.kind {
        ModelKind::Snn => train::sdp::NetKind::Snn,
        ModelKind::Ann => train::sdp::NetKind::Ann,
    };
    c
}
