//! The PyTorch reference (`python/lsdppo_ref`) seen from Rust: finding the interpreter
//! and the package, running its benchmark in the same invocation as `lsdppo bench
//! train|infer --against-pytorch` and parsing the one JSON line it prints, and the hidden
//! `lsdppo bench parity-ref` that prints what the Python parity check compares with (ε̂
//! of the trainer's float forward on an exported `.safetensors` for seeded random inputs,
//! and infer-core's f32 `act` on the matching blob). Not for the networks themselves (they
//! live in `train` and in `python/lsdppo_ref/model.py`) nor for timing the Rust side.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use infer_core::{ActOptions, Model, NoiseMode, OpCounts, Workspace};
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};
use train::diffusion::standard_normal;
use train::layers::{Mat, ParamSet};
use train::sdp::{Sdp, SdpConfig};

/// The interpreter `--against-pytorch` runs when none is named: `python/.venv/bin/python`
/// (what `scripts/setup-pytorch-ref.sh` makes) if it exists, else `python3`.
pub fn default_python() -> PathBuf {
    package_root()
        .map(|root| root.join(".venv/bin/python"))
        .filter(|p| p.exists())
        .unwrap_or_else(|| PathBuf::from("python3"))
}

/// The `python/` folder holding `lsdppo_ref`: under the current directory if it is
/// there, else in the source tree this binary was built from.
pub fn package_root() -> Option<PathBuf> {
    let here = PathBuf::from("python");
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python");
    [here, built]
        .into_iter()
        .find(|p| p.join("lsdppo_ref/__init__.py").exists())
}

/// The 1-minute load average (`/proc/loadavg`), if the OS reports one.
pub fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// A line warning that side-by-side figures are unreliable when the machine is busier
/// than it has cores (other processes take the cores PyTorch's OpenMP threads spin on; at
/// a load of 7 on 2 cores its 2-thread step ran 6× slower than its 1-thread one here).
pub fn load_warning(threads: usize) -> Option<String> {
    let load = load_average()?;
    (load > threads as f64 * 0.75).then(|| {
        format!(
            "warning: load average {load:.1} on {threads} logical CPUs: other work shares the cores, \
             so both sides (PyTorch's OpenMP threads most) run slower than on a quiet machine; \
             repeat when it is quiet or compare with --pytorch-threads 1"
        )
    })
}

/// A Python interpreter able to run the reference (checked by [`PyTorch::find`]).
#[derive(Debug, Clone)]
pub struct PyTorch {
    python: PathBuf,
    root: PathBuf,
    /// `torch.__version__`.
    pub version: String,
}

impl PyTorch {
    /// Checks that `python` (or [`default_python`]) runs and imports `torch` and
    /// `safetensors`, with an error naming what is missing.
    pub fn find(python: Option<&Path>) -> Result<Self> {
        let python = python.map_or_else(default_python, Path::to_owned);
        let root = package_root().ok_or_else(|| {
            anyhow!(
                "--against-pytorch: the PyTorch reference package (python/lsdppo_ref) was not found \
                 under the current directory nor in the source tree"
            )
        })?;
        let out = Command::new(&python)
            .args(["-c", "import torch, safetensors; print(torch.__version__)"])
            .output()
            .with_context(|| {
                format!(
                    "--against-pytorch: cannot run the Python interpreter `{}` (set one up with \
                     scripts/setup-pytorch-ref.sh or name one: --against-pytorch PYTHON)",
                    python.display()
                )
            })?;
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let last = err.lines().last().unwrap_or("").trim();
            bail!(
                "--against-pytorch: `{}` cannot import torch and safetensors ({last}); run \
                 scripts/setup-pytorch-ref.sh (it makes python/.venv) or name an interpreter \
                 that has them: --against-pytorch PYTHON",
                python.display()
            );
        }
        Ok(Self {
            python,
            root,
            version: String::from_utf8_lossy(&out.stdout).trim().to_owned(),
        })
    }

    /// Runs `python -m lsdppo_ref.<module> <args>` and parses the last stdout line as JSON.
    pub fn run(&self, module: &str, args: &[String]) -> Result<Value> {
        let out = Command::new(&self.python)
            .arg("-m")
            .arg(format!("lsdppo_ref.{module}"))
            .args(args)
            .env("PYTHONPATH", &self.root)
            .output()
            .with_context(|| format!("running {}", self.python.display()))?;
        if !out.status.success() {
            bail!(
                "the PyTorch reference failed ({}): {} {}",
                out.status,
                String::from_utf8_lossy(&out.stdout).trim(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let text = String::from_utf8_lossy(&out.stdout);
        let line = text.lines().last().unwrap_or("");
        serde_json::from_str(line)
            .with_context(|| format!("parsing the reference's output {line:?}"))
    }

    /// Times the reference on `net`: `what` is "train" (samples/s of a training step on a
    /// batch of `batch`) or "infer" (median µs of a batch-1 action chunk).
    pub fn bench(
        &self,
        what: &str,
        net: &SdpConfig,
        seconds: f64,
        threads: usize,
        batch: usize,
    ) -> Result<Value> {
        let args = [
            what.to_owned(),
            "--config".into(),
            serde_json::to_string(net)?,
            "--seconds".into(),
            seconds.to_string(),
            "--threads".into(),
            threads.to_string(),
            "--batch".into(),
            batch.to_string(),
        ];
        self.run("bench", &args)
    }
}

/// The trainer's network and weights from the bytes of a `.safetensors` export
/// ([`train::import::read_safetensors`]: config from its `sdp_config` metadata, every
/// tensor by name, shapes, dtypes and values checked).
pub fn load_safetensors(bytes: &[u8]) -> Result<(Sdp, ParamSet)> {
    let imported = train::import::read_safetensors(bytes)?;
    Ok((imported.net, imported.params))
}

/// Arguments of the hidden `lsdppo bench parity-ref`.
#[derive(Debug, Args)]
pub struct ParityRefArgs {
    /// The `.safetensors` written by `lsdppo export`.
    #[arg(long)]
    pub safetensors: PathBuf,
    /// The `.sdp` blob exported with it (must keep its f32 weights).
    #[arg(long)]
    pub blob: PathBuf,
    /// Random ε̂ inputs.
    #[arg(long, default_value_t = 64)]
    pub samples: usize,
    /// Seed of the inputs.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// `lsdppo bench parity-ref`: prints the reference JSON of `python -m lsdppo_ref.parity`.
pub fn parity_ref(args: &ParityRefArgs) -> Result<()> {
    let st = std::fs::read(&args.safetensors)
        .with_context(|| format!("reading {}", args.safetensors.display()))?;
    let blob =
        std::fs::read(&args.blob).with_context(|| format!("reading {}", args.blob.display()))?;
    println!("{}", parity_reference(&st, &blob, args.samples, args.seed)?);
    Ok(())
}

/// The reference values: `eps` (inputs `x` B × chunk, `k`, `s` B × obs drawn from `seed`,
/// and the trainer's ε̂ on the safetensors weights at the blob's SDLI strength) and `chain`
/// (for 4 observations: the normalised observation, infer-core's initial x^K, and the
/// actions of its f32 path on the blob in mean-path mode; skipped for a fine-tuned blob,
/// whose second weight set the safetensors does not hold) and `grad` (the MSE loss of ε̂
/// against seeded targets on the first 16 inputs and its gradient for every tensor, the
/// training step's backward pass).
pub fn parity_reference(st: &[u8], blob: &[u8], samples: usize, seed: u64) -> Result<Value> {
    let (net, ps) = load_safetensors(st)?;
    let model = Model::from_bytes(blob).map_err(|e| anyhow!("blob: {e}"))?;
    let c = &net.config;
    let spec = model.spec();
    let same = (
        usize::from(spec.obs_dim),
        usize::from(spec.hidden),
        usize::from(spec.blocks),
        usize::from(spec.k_steps),
        spec.chunk_len(),
    ) == (c.obs_dim, c.hidden, c.blocks, c.k_steps, c.chunk_len());
    if !same {
        bail!("the blob and the safetensors describe different networks");
    }
    let psi = c.sdli.map_or(0.0, |s| s.psi_max);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let b = samples.max(1);
    let x = Mat::from_fn(c.chunk_len(), b, |_, _| standard_normal(&mut rng));
    let k: Vec<usize> = (0..b).map(|_| rng.random_range(0..c.k_steps)).collect();
    let s = Mat::from_fn(c.obs_dim, b, |_, _| rng.random_range(-1.0f32..1.0));
    let (eps, _) = net.forward(&ps, &x, &k, &s, psi);
    let cols = |m: &Mat| -> Vec<Vec<f32>> {
        m.column_iter()
            .map(|col| col.iter().copied().collect())
            .collect()
    };
    let chain = if spec.has_finetuned {
        json!({"skipped": "a fine-tuned blob (two weight sets); the safetensors holds one"})
    } else if !spec.has_f32 {
        json!({"skipped": "the blob has no f32 weights"})
    } else {
        let size = model.workspace_size();
        let (mut vals, mut spk) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
        let mut cases = Vec::new();
        for case in 0..4u64 {
            let obs: Vec<f32> = (0..c.obs_dim)
                .map(|i| {
                    let (lo, hi) = model.obs_bounds(i).unwrap_or((-1.0, 1.0));
                    lo + (hi - lo) * rng.random_range(0.0f32..1.0)
                })
                .collect();
            let obs_norm: Vec<f32> = obs
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let (lo, hi) = model.obs_bounds(i).unwrap_or((-1.0, 1.0));
                    train::export::to_unit(v, lo, hi)
                })
                .collect();
            let act_seed = seed.wrapping_add(case);
            let mut sm = infer_core::rng::SplitMix64::new(act_seed);
            let x_init: Vec<f32> = (0..c.chunk_len())
                .map(|_| sm.gaussian_q16() as f32 / 65536.0)
                .collect();
            let mut actions = vec![0.0f32; c.chunk_len()];
            let mut ws = Workspace::new(&mut vals, &mut spk);
            infer_core::act(
                &model,
                &obs,
                ActOptions {
                    seed: act_seed,
                    noise: NoiseMode::MeanPath,
                },
                &mut ws,
                &mut OpCounts::default(),
                &mut actions,
            )
            .map_err(|e| anyhow!("act: {e}"))?;
            cases.push(json!({"obs_norm": obs_norm, "x_init": x_init, "actions": actions}));
        }
        let bounds: Vec<(f32, f32)> = (0..c.action_dim)
            .map(|i| model.action_bounds(i).unwrap_or((-1.0, 1.0)))
            .collect();
        json!({
            "psi": spec.sdli.map_or(0.0, |p| p.psi), "std_floor": spec.std_floor,
            "action_min": bounds.iter().map(|b| b.0).collect::<Vec<_>>(),
            "action_max": bounds.iter().map(|b| b.1).collect::<Vec<_>>(),
            "cases": cases,
        })
    };
    // The training step's gradient: MSE of ε̂ against seeded targets on the first (at
    // most) 16 inputs, backward through the surrogate, every tensor row-major.
    let gb = b.min(16);
    let target = Mat::from_fn(c.chunk_len(), gb, |_, _| standard_normal(&mut rng));
    let (xg, sg) = (x.columns(0, gb).into_owned(), s.columns(0, gb).into_owned());
    let (pred, cache) = net.forward(&ps, &xg, &k[..gb], &sg, psi);
    let (loss, dpred) = train::layers::mse(&pred, &target);
    let mut grads = ps.zeros_like();
    net.backward(&ps, &mut grads, &cache, &dpred);
    let grad_map: serde_json::Map<String, Value> = ps
        .names
        .iter()
        .zip(&grads)
        .map(|(name, g)| {
            let flat: Vec<f32> = (0..g.nrows())
                .flat_map(|i| (0..g.ncols()).map(move |j| g[(i, j)]))
                .collect();
            (name.clone(), json!(flat))
        })
        .collect();
    Ok(json!({
        "eps": {"psi": psi, "x": cols(&x), "k": k, "s": cols(&s), "eps": cols(&eps)},
        "chain": chain,
        "grad": {"samples": gb, "target": cols(&target), "loss": loss, "grads": grad_map},
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use train::export::{ExportOptions, blob, safetensors_bytes};
    use train::sdp::SdliConfig;

    /// `python -m lsdppo_ref parity` on a safetensors file, a blob and the Rust reference
    /// JSON: it must pass on all 4 chain cases; returns its report.
    fn parity_check(py: &PyTorch, name: &str, st: &Path, blob: &Path, reference: &Path) -> Value {
        let arg = |p: &Path| p.display().to_string();
        let out = py
            .run(
                "parity",
                &[
                    "--safetensors".into(),
                    arg(st),
                    "--blob".into(),
                    arg(blob),
                    "--reference".into(),
                    arg(reference),
                ],
            )
            .expect("the parity check runs and passes");
        println!("{name}: {out}");
        assert_eq!(out["ok"], true, "{name}: {out}");
        assert_eq!(out["chain_cases"], 4, "{name}: {out}");
        out
    }

    /// The PyTorch reference, or `None` after printing why the test is SKIPPED.
    fn torch_or_skip() -> Option<PyTorch> {
        PyTorch::find(None)
            .map_err(|e| println!("SKIPPED: {e:#}"))
            .ok()
    }

    /// The Python reference against the trainer's ε̂ (1e-5), infer-core's f32 chain (1e-5
    /// of the action range) and the training step's gradients on small exported networks
    /// (SNN, SNN + SDLI, ANN); SKIPPED where torch is not importable.
    #[test]
    fn pytorch_reference_reproduces_the_f32_eps_within_1e_5() {
        let Some(py) = torch_or_skip() else {
            return;
        };
        let dir = std::env::temp_dir().join(format!("lsdppo-parity-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        for (name, ann, sdli) in [
            ("snn", false, false),
            ("sdli", false, true),
            ("ann", true, false),
        ] {
            let mut cfg = SdpConfig::cpu_default(9, 3);
            (cfg.hidden, cfg.cond_hidden, cfg.k_steps, cfg.k_finetune) = (48, 32, 8, 4);
            // A strong gate (ψ 0.8) so that SDLI changes the spikes of the test network.
            cfg.sdli = sdli.then_some(SdliConfig {
                psi_max: 0.8,
                ..SdliConfig::default()
            });
            if ann {
                cfg = cfg.ann_of();
            }
            let mut ps = ParamSet::new();
            let net = Sdp::new(cfg, &mut ps, 11);
            // Larger LayerNorm gains make the test network spike more.
            for n in &net.norms {
                ps.tensors[n.gain] *= 1.5;
            }
            let norm = sim::record::Normalization {
                obs_min: vec![-2.0; 9],
                obs_max: vec![3.0; 9],
                action_min: vec![-0.5, -1.0, 0.0],
                action_max: vec![0.5, 2.0, 1.0],
            };
            let st =
                safetensors_bytes(&net, &ps, &norm, ExportOptions::default()).expect("safetensors");
            let bytes = blob(&net, &ps, &norm, ExportOptions::default()).expect("blob");
            let reference = parity_reference(&st, &bytes, 32, 5).expect("reference");
            // ε̂ must depend on the inputs (spikes fire), or the comparison proves little.
            let eps = reference["eps"]["eps"].as_array().expect("eps");
            assert!(
                eps.iter().any(|e| e != &eps[0]),
                "{name}: ε̂ is the same for every input"
            );
            let (st_path, ref_path) = (
                dir.join(format!("{name}.safetensors")),
                dir.join(format!("{name}.json")),
            );
            std::fs::write(&st_path, &st).expect("write");
            std::fs::write(&ref_path, reference.to_string()).expect("write");
            let blob_arg = Path::new("unused-with-reference");
            let out = parity_check(&py, name, &st_path, blob_arg, &ref_path);
            assert!(out["grad_max_rel_diff"].is_f64(), "{name}: {out}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A freshly initialised torch model saved by `python -m lsdppo_ref.save`, imported by
    /// `lsdppo import` into a blob: the blob evaluates in the simulator on infer-core's f32
    /// path, and its f32 action chunks match the torch model's own chain (and the trainer's
    /// ε̂ on the imported weights matches torch's) within 1e-5; SNN + SDLI and ANN.
    /// SKIPPED where torch is not importable.
    #[test]
    fn a_torch_model_saved_as_safetensors_imports_into_a_blob_matching_torch() {
        let Some(py) = torch_or_skip() else {
            return;
        };
        let dir = std::env::temp_dir().join(format!("lsdppo-torch-import-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        let env = sim::Env::new("hatch", sim::Params::default()).expect("env");
        let (obs, act) = (env.spec().obs_dim, env.spec().action_dim);
        for (name, ann) in [("snn", false), ("ann", true)] {
            let mut cfg = SdpConfig::cpu_default(obs, act);
            (cfg.hidden, cfg.cond_hidden, cfg.k_steps, cfg.k_finetune) = (32, 24, 6, 3);
            cfg.sdli = (!ann).then_some(SdliConfig {
                psi_max: 0.8,
                ..SdliConfig::default()
            });
            if ann {
                cfg = cfg.ann_of();
            }
            let st_path = dir.join(format!("{name}.safetensors"));
            let saved = py
                .run(
                    "save",
                    &[
                        "--config".into(),
                        serde_json::to_string(&cfg).expect("json"),
                        "--out".into(),
                        st_path.display().to_string(),
                        "--seed".into(),
                        "7".into(),
                        "--ln-gain".into(),
                        "1.5".into(),
                        "--task".into(),
                        "hatch".into(),
                        "--obs-range".into(),
                        "-2".into(),
                        "3".into(),
                    ],
                )
                .expect("torch saves the model");
            println!("{name}: saved {saved}");
            let blob_path = dir.join(format!("{name}.sdp"));
            crate::import_cmd::import(&crate::import_cmd::ImportArgs {
                safetensors: st_path.clone(),
                out: blob_path.clone(),
                weight_bits: None,
                no_f32: false,
                force: false,
                json: true,
            })
            .expect("lsdppo import");
            let (st, bytes) = (
                std::fs::read(&st_path).expect("safetensors"),
                std::fs::read(&blob_path).expect("blob"),
            );
            let model = Model::from_bytes(&bytes).expect("valid blob");
            assert_eq!(model.spec().task, 0, "the task travels in the metadata");
            // `lsdppo eval`-able: a short episode on the f32 path.
            let eval = train::eval::EvalConfig {
                task: "hatch".into(),
                episodes: 1,
                seed: 0,
                backend: train::eval::Backend::F32,
                max_episode_steps: Some(8),
                end_on_success: false,
                mean_path: false,
            };
            let r = train::eval::evaluate_blob(&bytes, None, &eval).expect("eval");
            assert_eq!(r.episodes, 1);
            let reference = parity_reference(&st, &bytes, 32, 5).expect("reference");
            let ref_path = dir.join(format!("{name}.json"));
            std::fs::write(&ref_path, reference.to_string()).expect("write");
            parity_check(&py, name, &st_path, &blob_path, &ref_path);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn against_pytorch_takes_an_optional_interpreter() {
        use crate::cli::{BenchCommand, Cli, Command};
        use clap::Parser;
        let parse = |extra: &[&str]| {
            let mut argv = vec!["lsdppo", "bench", "train"];
            argv.extend_from_slice(extra);
            match Cli::try_parse_from(argv).expect("parses").command {
                Some(Command::Bench(BenchCommand::Train(a))) => a.against_pytorch,
                other => panic!("{other:?}"),
            }
        };
        assert_eq!(parse(&[]), None);
        assert_eq!(parse(&["--against-pytorch"]), Some(None));
        assert_eq!(
            parse(&["--against-pytorch", "/opt/py/bin/python"]),
            Some(Some(PathBuf::from("/opt/py/bin/python")))
        );
        // Without torch the benchmark stops before timing anything, naming what is missing.
        let args = crate::quickstart::BenchTrainArgs {
            obs_dim: 9,
            seconds: 0.01,
            against_pytorch: Some(Some(PathBuf::from("/nonexistent/python"))),
            pytorch_threads: 2,
            only: None,
            json: true,
        };
        let err = crate::quickstart::bench_train(&args).expect_err("no interpreter");
        assert!(
            format!("{err:#}").contains("/nonexistent/python"),
            "{err:#}"
        );
    }

    #[test]
    fn a_missing_interpreter_is_a_clear_error() {
        let err = PyTorch::find(Some(Path::new("/nonexistent/python"))).expect_err("no python");
        let text = format!("{err:#}");
        assert!(
            text.contains("/nonexistent/python") && text.contains("--against-pytorch"),
            "{text}"
        );
    }
}
