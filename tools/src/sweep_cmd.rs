//! `lsdppo sweep`: success against executed energy over every combination of model ×
//! weight bits × SDLI ψ, each evaluated on infer-core's fixed-point path by
//! [`train::eval::evaluate_blob`] (the code `lsdppo eval --backend fixed` runs), the
//! variants written by [`train::variant::blob_variant`]. Writes one result file per point
//! (a killed sweep resumes by skipping the points whose file matches), `sweep.csv`,
//! `sweep.json` and the Pareto plots (`report::plot::pareto_svg`). Not for the
//! evaluation itself (see `train::eval`) or for training.
//!
//! Choices:
//! - A model without SDLI has no ψ: with `--psi` it is evaluated once per weight bits at
//!   its own setting (ψ `null` in the JSON, empty in the CSV, `psinone` in the file name)
//!   and a note says so; it is not an error, so SDLI and plain models can share a sweep.
//! - The `pareto` flag of a point compares success rate and energy per chunk under the
//!   default preset (fp32_45nm); each plot marks the front of its own axes (its preset,
//!   per chunk or per episode).
//! - Every point's evaluation is seeded by `--seed` alone (the same episodes for every
//!   point), so results do not depend on `--threads` or on which points were resumed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use infer_core::{EnergyModel, Model};
use rayon::prelude::*;
use serde_json::{Value, json};
use train::eval::{Backend, EvalConfig, EvalResult, evaluate_blob};
use train::export::write_atomic;

/// Arguments of `lsdppo sweep`.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// Task name.
    #[arg(long)]
    pub task: String,
    /// Model blobs (`lsdppo export` / `lsdppo import`); they may differ in T, width and
    /// training method. File stems must differ (they name the point files).
    #[arg(long, num_args = 1.., required = true)]
    pub models: Vec<PathBuf>,
    /// Weight bits to re-quantize every model to, comma-separated (8,16); omitted: each
    /// model's own. Needs the blob's f32 weights for bits other than its own.
    #[arg(long, value_name = "BITS,...")]
    pub weight_bits: Option<String>,
    /// SDLI gate strengths ψ in [0, 1], comma-separated; omitted: each model's own.
    /// Models without SDLI are evaluated once at their own setting (a note says so).
    #[arg(long, value_name = "PSI,...")]
    pub psi: Option<String>,
    /// Episodes per point.
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Base seed of every point's evaluation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Episode length override, control steps (part of the configuration).
    #[arg(long)]
    pub max_episode_steps: Option<usize>,
    /// Output folder (points/, sweep.csv, sweep.json, pareto_*.svg); an existing one is
    /// resumed when its points match this configuration.
    #[arg(long)]
    pub out: PathBuf,
    /// Threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The energy preset the `pareto` flag is computed with.
pub const DEFAULT_PRESET: &str = "fp32_45nm";

/// What one run of a sweep did.
#[derive(Debug, Clone)]
pub struct SweepOutcome {
    /// The summary written to `sweep.json` (the `--json` line adds the run counters).
    pub summary: Value,
    /// Points evaluated in this run.
    pub evaluated: usize,
    /// Points taken from their existing files.
    pub reused: usize,
    /// Notes printed (models without SDLI, ignored files).
    pub notes: Vec<String>,
}

/// One combination to evaluate.
#[derive(Debug, Clone)]
struct Point {
    model: String,
    stem: String,
    hash: String,
    weight_bits: u8,
    psi: Option<f32>,
    spec: infer_core::ModelSpec,
    blob: Vec<u8>,
}

/// ψ as JSON: the decimal the user typed (0.1, not 0.10000000149011612), `null` without SDLI.
fn psi_json(psi: Option<f32>) -> Value {
    psi.map_or(Value::Null, |p| {
        json!(p.to_string().parse::<f64>().unwrap_or(f64::from(p)))
    })
}

impl Point {
    fn file_name(&self) -> String {
        let psi = self
            .psi
            .map_or_else(|| "none".to_string(), |p| p.to_string());
        format!("{}-w{}-psi{psi}.json", self.stem, self.weight_bits)
    }
}

/// A comma-separated list of `what`, each item parsed by `parse`; empty items, parse
/// failures and repeated values are errors naming the flag.
fn parse_list<T: PartialEq + Copy>(
    flag: &str,
    text: &str,
    parse: impl Fn(&str) -> Option<T>,
    expected: &str,
) -> Result<Vec<T>> {
    let mut out = Vec::new();
    for item in text.split(',') {
        let item = item.trim();
        let Some(v) = parse(item) else {
            bail!("--{flag} `{text}`: `{item}` is not {expected} (give a comma-separated list)");
        };
        if out.contains(&v) {
            bail!("--{flag} `{text}`: `{item}` is listed twice");
        }
        out.push(v);
    }
    Ok(out)
}

/// `--weight-bits` as a list of 8, 16 and 32.
pub fn parse_bits_list(text: &str) -> Result<Vec<u8>> {
    parse_list(
        "weight-bits",
        text,
        |s| match s {
            "8" => Some(8),
            "16" => Some(16),
            "32" => Some(32),
            _ => None,
        },
        "8, 16 or 32",
    )
}

/// `--psi` as a list of values in [0, 1].
pub fn parse_psi_list(text: &str) -> Result<Vec<f32>> {
    parse_list(
        "psi",
        text,
        |s| {
            s.parse::<f32>()
                .ok()
                .filter(|v| (0.0..=1.0).contains(v))
                .map(|v| v + 0.0)
        },
        "a number in [0, 1]",
    )
}

/// FNV-1a 64 of `bytes` ([`sim::record::fnv1a`]) as 16 hex digits: identifies a model file's bytes in the point
/// files (not a security hash; a changed file only has to be noticed).
pub fn model_hash(bytes: &[u8]) -> String {
    format!("{:016x}", sim::record::fnv1a(bytes))
}

/// The Pareto flags (shared with `lsdppo report`).
pub use report::plot::pareto_flags;

/// `lsdppo sweep`.
pub fn sweep(args: &SweepArgs) -> Result<()> {
    let out = run(args, true)?;
    for n in &out.notes {
        eprintln!("note: {n}");
    }
    print!("{}", table(&out.summary));
    println!(
        "{} points ({} evaluated, {} reused) in {}",
        out.summary["points"].as_array().map_or(0, Vec::len),
        out.evaluated,
        out.reused,
        args.out.display()
    );
    if args.json {
        let mut line = out.summary.clone();
        line["evaluated"] = json!(out.evaluated);
        line["reused"] = json!(out.reused);
        line["out"] = json!(args.out.display().to_string());
        println!("{line}");
    }
    Ok(())
}

/// Runs the sweep of `args` (a progress bar when `progress`) and writes its folder.
pub fn run(args: &SweepArgs, progress: bool) -> Result<SweepOutcome> {
    let env_spec = sim::Env::new(&args.task, sim::Params::default())
        .with_context(|| {
            format!(
                "--task `{}` (tasks: {})",
                args.task,
                sim::TASK_NAMES.join(", ")
            )
        })?
        .spec()
        .clone();
    let cfg = EvalConfig {
        task: args.task.clone(),
        episodes: args.episodes,
        seed: args.seed,
        backend: Backend::Fixed,
        max_episode_steps: args.max_episode_steps,
        end_on_success: false,
        mean_path: false,
    };
    cfg.check().context("--episodes / --max-episode-steps")?;
    if args.threads == Some(0) {
        bail!("--threads must be at least 1");
    }
    let bits = args
        .weight_bits
        .as_deref()
        .map(parse_bits_list)
        .transpose()?;
    let psis = args.psi.as_deref().map(parse_psi_list).transpose()?;
    let mut notes = Vec::new();
    let points = plan(
        args,
        &env_spec,
        bits.as_deref(),
        psis.as_deref(),
        &mut notes,
    )?;
    let key = |p: &Point| {
        json!({"task": args.task, "episodes": args.episodes, "seed": args.seed,
               "max_episode_steps": args.max_episode_steps, "model_hash": p.hash,
               "weight_bits": p.weight_bits, "psi": psi_json(p.psi)})
    };
    let dir = args.out.join("points");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut done: Vec<Option<Value>> = Vec::with_capacity(points.len());
    for p in &points {
        done.push(existing(&dir.join(p.file_name()), &key(p))?);
    }
    check_foreign_files(&dir, &points, args, &mut notes)?;
    let pending: Vec<usize> = (0..points.len()).filter(|&i| done[i].is_none()).collect();
    let reused = points.len() - pending.len();
    let pb = crate::train_cmds::bar(pending.len() as u64, &format!("sweep {}", args.task));
    if !progress {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let eval_all = || -> Result<Vec<(usize, Value)>> {
        pending
            .par_iter()
            .map(|&i| {
                let p = &points[i];
                let r = evaluate_blob(&p.blob, None, &cfg).with_context(|| {
                    format!(
                        "evaluating {} (w{}, psi {:?})",
                        p.model, p.weight_bits, p.psi
                    )
                })?;
                let result = point_json(p, &r);
                let file = json!({"key": key(p), "result": result});
                write_atomic(&dir.join(p.file_name()), format!("{file}\n").as_bytes())?;
                pb.inc(1);
                pb.set_message(p.file_name());
                Ok((i, result))
            })
            .collect()
    };
    let fresh = match args.threads {
        Some(k) => rayon::ThreadPoolBuilder::new()
            .num_threads(k)
            .build()
            .context("building the thread pool")?
            .install(eval_all)?,
        None => eval_all()?,
    };
    pb.finish_and_clear();
    let evaluated = fresh.len();
    for (i, v) in fresh {
        done[i] = Some(v);
    }
    let mut rows: Vec<Value> = done.into_iter().flatten().collect();
    let energy = |v: &Value, per: &str, preset: &str| {
        v[format!("energy_uj_per_{per}")][preset]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    let success = |v: &Value| v["success_rate"].as_f64().unwrap_or(f64::NAN);
    let pairs: Vec<(f64, f64)> = rows
        .iter()
        .map(|v| (success(v), energy(v, "chunk", DEFAULT_PRESET)))
        .collect();
    for (v, on) in rows.iter_mut().zip(pareto_flags(&pairs)) {
        v["pareto"] = json!(on);
    }
    let summary = json!({"task": args.task, "episodes": args.episodes, "seed": args.seed,
                         "max_episode_steps": args.max_episode_steps,
                         "pareto_preset": DEFAULT_PRESET, "notes": notes, "points": rows});
    write_atomic(
        &args.out.join("sweep.json"),
        format!("{summary}\n").as_bytes(),
    )?;
    write_atomic(&args.out.join("sweep.csv"), csv(&rows).as_bytes())?;
    for preset in EnergyModel::PRESETS {
        for per in ["chunk", "episode"] {
            let xy: Vec<(f64, f64)> = rows
                .iter()
                .map(|v| (success(v), energy(v, per, preset.name)))
                .collect();
            let front = pareto_flags(&xy);
            let pts: Vec<report::plot::ParetoPoint> = rows
                .iter()
                .zip(&xy)
                .zip(front)
                .map(|((v, &(s, e)), pareto)| report::plot::ParetoPoint {
                    energy: e,
                    success: s,
                    ci95: [
                        v["success_ci95"][0].as_f64().unwrap_or(s),
                        v["success_ci95"][1].as_f64().unwrap_or(s),
                    ],
                    pareto,
                })
                .collect();
            let svg = report::plot::pareto_svg(
                &format!(
                    "{}: success against executed energy ({}, {} points)",
                    args.task,
                    preset.name,
                    pts.len()
                ),
                &format!("executed energy per {per}, µJ ({})", preset.name),
                &pts,
            );
            write_atomic(
                &args.out.join(format!("pareto_{}_{per}.svg", preset.name)),
                svg.as_bytes(),
            )?;
        }
    }
    Ok(SweepOutcome {
        summary,
        evaluated,
        reused,
        notes,
    })
}

/// Loads every model and lists its points, refusing up front what cannot run.
fn plan(
    args: &SweepArgs,
    env_spec: &sim::TaskSpec,
    bits: Option<&[u8]>,
    psis: Option<&[f32]>,
    notes: &mut Vec<String>,
) -> Result<Vec<Point>> {
    let mut stems = BTreeMap::new();
    let mut points = Vec::new();
    for path in &args.models {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).with_context(|| format!("reading model {name}"))?;
        let model = Model::from_bytes(&bytes).map_err(|e| anyhow::anyhow!("model {name}: {e}"))?;
        let spec = *model.spec();
        if usize::from(spec.obs_dim) != env_spec.obs_dim
            || usize::from(spec.action_dim) != env_spec.action_dim
        {
            bail!(
                "model {name} is for observations of {} and actions of {}; task `{}` has {} and {}",
                spec.obs_dim,
                spec.action_dim,
                args.task,
                env_spec.obs_dim,
                env_spec.action_dim
            );
        }
        let stem = path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| name.clone());
        if let Some(other) = stems.insert(stem.clone(), name.clone()) {
            bail!(
                "models {other} and {name} share the file stem `{stem}`, which names their point files; rename one"
            );
        }
        let psi_list: Vec<Option<f32>> = match (spec.sdli, psis) {
            (Some(s), None) => vec![Some(s.psi)],
            (Some(_), Some(list)) => list.iter().copied().map(Some).collect(),
            (None, Some(_)) => {
                notes.push(format!(
                    "model {name} has no SDLI gate: evaluated once per weight bits without ψ (psi null)"
                ));
                vec![None]
            }
            (None, None) => vec![None],
        };
        let own = [spec.weight_bits];
        let hash = model_hash(&bytes);
        for &b in bits.unwrap_or(&own) {
            for &psi in &psi_list {
                let blob = train::variant::blob_variant(&bytes, Some(b), psi)
                    .with_context(|| format!("model {name} at {b} bits, psi {psi:?}"))?;
                let spec = *Model::from_bytes(&blob)
                    .map_err(|e| anyhow::anyhow!("model {name}: {e}"))?
                    .spec();
                points.push(Point {
                    model: name.clone(),
                    stem: stem.clone(),
                    hash: hash.clone(),
                    weight_bits: b,
                    psi,
                    spec,
                    blob,
                });
            }
        }
    }
    Ok(points)
}

/// The result in the point file at `path` when it was evaluated with `key`; `None` when
/// there is no file; an error naming the differing setting when it was not.
fn existing(path: &Path, key: &Value) -> Result<Option<Value>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let v: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a sweep point file", path.display()))?;
    if let Some(k) = key.as_object() {
        for (name, want) in k {
            let got = &v["key"][name];
            if got != want {
                bail!(
                    "{} is a point of a different configuration: {name} was {got}, now {want} (choose another --out or remove the folder)",
                    path.display()
                );
            }
        }
    }
    Ok(Some(v["result"].clone()))
}

/// Refuses point files of other settings (task, episodes, seed, episode length) and
/// notes files of points this sweep does not list (kept, left out of the summary).
fn check_foreign_files(
    dir: &Path,
    points: &[Point],
    args: &SweepArgs,
    notes: &mut Vec<String>,
) -> Result<()> {
    let ours: Vec<String> = points.iter().map(Point::file_name).collect();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    entries.sort();
    for path in entries {
        let name = path.file_name().map(|n| n.to_string_lossy().into_owned());
        if name.as_ref().is_some_and(|n| ours.contains(n)) {
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let v: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
        let settings = [
            ("task", json!(args.task)),
            ("episodes", json!(args.episodes)),
            ("seed", json!(args.seed)),
            ("max_episode_steps", json!(args.max_episode_steps)),
        ];
        for (field, want) in settings {
            let got = &v["key"][field];
            if *got != want {
                bail!(
                    "{} holds points of a different configuration: {} has {field} {got}, this sweep {want} (choose another --out or remove the folder)",
                    args.out.display(),
                    path.display()
                );
            }
        }
        notes.push(format!(
            "{} is not a point of this sweep; kept, left out of the summary",
            path.display()
        ));
    }
    Ok(())
}

/// The JSON of one point (without its `pareto` flag, set over the whole sweep).
fn point_json(p: &Point, r: &EvalResult) -> Value {
    let by = |v: &[(&str, f64)]| {
        v.iter()
            .map(|(k, e)| (k.to_string(), json!(e)))
            .collect::<serde_json::Map<_, _>>()
    };
    let spec = &p.spec;
    json!({"model": p.model, "weight_bits": p.weight_bits, "psi": psi_json(p.psi), "episodes": r.episodes,
           "success_rate": r.success_rate, "success_ci95": r.success_ci95,
           "energy_uj_per_chunk": by(&r.energy_uj_per_chunk_by_preset),
           "energy_uj_per_episode": by(&r.energy_uj_per_episode_by_preset),
           "avg_return": r.avg_return, "mean_length": r.mean_length, "model_hash": p.hash,
           "kind": match spec.kind { infer_core::ModelKind::Snn => "snn", infer_core::ModelKind::Ann => "ann" },
           "snn_t": spec.snn_t, "hidden": spec.hidden, "blocks": spec.blocks,
           "sdli": spec.sdli.is_some(), "finetuned": spec.has_finetuned})
}

/// `sweep.csv`: one row per point, energies per preset.
fn csv(rows: &[Value]) -> String {
    let presets: Vec<&str> = EnergyModel::PRESETS.iter().map(|p| p.name).collect();
    let mut s = String::from("model,weight_bits,psi,episodes,success_rate,ci95_lo,ci95_hi");
    for per in ["chunk", "episode"] {
        for p in &presets {
            s += &format!(",uj_per_{per}_{p}");
        }
    }
    s += ",pareto\n";
    for v in rows {
        let psi = v["psi"].as_f64().map_or(String::new(), |p| format!("{p}"));
        s += &format!(
            "{},{},{psi},{},{:.6},{:.6},{:.6}",
            v["model"].as_str().unwrap_or(""),
            v["weight_bits"],
            v["episodes"],
            v["success_rate"].as_f64().unwrap_or(f64::NAN),
            v["success_ci95"][0].as_f64().unwrap_or(f64::NAN),
            v["success_ci95"][1].as_f64().unwrap_or(f64::NAN)
        );
        for per in ["chunk", "episode"] {
            for p in &presets {
                s += &format!(
                    ",{:.6}",
                    v[format!("energy_uj_per_{per}")][*p]
                        .as_f64()
                        .unwrap_or(f64::NAN)
                );
            }
        }
        s += &format!(",{}\n", v["pareto"]);
    }
    s
}

/// The table printed for people.
fn table(summary: &Value) -> String {
    let points: Vec<&Value> = summary["points"].as_array().into_iter().flatten().collect();
    // The model column is as wide as its longest name, so long paths keep the columns aligned.
    let w = points
        .iter()
        .map(|v| v["model"].as_str().unwrap_or("").chars().count())
        .max()
        .unwrap_or(0)
        .max("model".len());
    let mut s = format!(
        "{:<w$} {:>4} {:>5} {:>8} {:>15} {:>12} {:>14} {:>6}\n",
        "model", "bits", "psi", "success", "95 % interval", "µJ/chunk", "µJ/episode", "pareto"
    );
    for v in points {
        let psi = v["psi"].as_f64().map_or("-".into(), |p| format!("{p:.2}"));
        s += &format!(
            "{:<w$} {:>4} {:>5} {:>8.3} {:>15} {:>12.3} {:>14.1} {:>6}\n",
            v["model"].as_str().unwrap_or(""),
            v["weight_bits"].as_u64().unwrap_or(0),
            psi,
            v["success_rate"].as_f64().unwrap_or(f64::NAN),
            format!(
                "[{:.3}, {:.3}]",
                v["success_ci95"][0].as_f64().unwrap_or(f64::NAN),
                v["success_ci95"][1].as_f64().unwrap_or(f64::NAN)
            ),
            v["energy_uj_per_chunk"][DEFAULT_PRESET]
                .as_f64()
                .unwrap_or(f64::NAN),
            v["energy_uj_per_episode"][DEFAULT_PRESET]
                .as_f64()
                .unwrap_or(f64::NAN),
            if v["pareto"] == json!(true) {
                "yes"
            } else {
                ""
            }
        );
    }
    s
}

#[cfg(test)]
mod tests;
