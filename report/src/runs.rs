//! Reading run folders: `<runs>/<task>/<method>/eval.json` (the last line of `lsdppo eval
//! --json`), the fine-tuning curves in `metrics.jsonl`, and which blob a method folder kept.
//!
//! What it is for: turning the files the scripts leave into typed [`Entry`] rows and
//! curves, in the simulator's task order and the paper's method order. What it is not for:
//! formatting (see [`crate::tables`]) or drawing (see [`crate::plot`]).

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::{Error, Result};

/// Methods in the order of the paper's tables, with their printed names.
pub const METHODS: [(&str, &str); 21] = [
    ("gbc", "GBC"),
    ("gbc-sample", "GBC (sampled actions)"),
    ("ppo", "PPO"),
    ("ppo-sample", "PPO (sampled actions)"),
    ("gppo", "GPPO"),
    ("gppo-sample", "GPPO (sampled actions)"),
    ("dp", "DP"),
    ("dppo", "DPPO"),
    ("sdp", "SDP"),
    ("sdppo", "SDPPO"),
    ("l-sdppo", "L-SDPPO"),
    ("sdppo-best", "SDPPO (best validation)"),
    ("l-sdppo-best", "L-SDPPO (best validation)"),
    ("sdppo-sel", "SDPPO (second selection)"),
    ("l-sdppo-sel", "L-SDPPO (second selection)"),
    ("sdppo-ema", "SDPPO (weight average)"),
    ("l-sdppo-ema", "L-SDPPO (weight average)"),
    ("sdppo-ema-best", "SDPPO (weight average, best validation)"),
    (
        "l-sdppo-ema-best",
        "L-SDPPO (weight average, best validation)",
    ),
    ("sdppo-ema-sel", "SDPPO (weight average, second selection)"),
    (
        "l-sdppo-ema-sel",
        "L-SDPPO (weight average, second selection)",
    ),
];

/// The methods of the ablation (Table III).
pub const ABLATION: [&str; 13] = [
    "sdp",
    "sdppo",
    "l-sdppo",
    "sdppo-best",
    "l-sdppo-best",
    "sdppo-sel",
    "l-sdppo-sel",
    "sdppo-ema",
    "l-sdppo-ema",
    "sdppo-ema-best",
    "l-sdppo-ema-best",
    "sdppo-ema-sel",
    "l-sdppo-ema-sel",
];

/// One evaluated (task, method).
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Task name.
    pub task: String,
    /// Method folder name.
    pub method: String,
    /// Episodes evaluated.
    pub episodes: u64,
    /// Success rate.
    pub sr: f64,
    /// Wilson 95 % interval.
    pub ci: [f64; 2],
    /// Counted energy per chunk, µJ (FP32 45 nm); `None` when not applicable.
    pub ec: Option<f64>,
    /// Average return.
    pub ar: f64,
    /// Energy per chunk at the paper's widths, µJ, executed accounting (only with
    /// `--paper-widths`).
    pub ec_paper: Option<f64>,
    /// The same in the paper accounting (every layer at every denoising step).
    pub ec_paper_all_steps: Option<f64>,
}

fn method_rank(m: &str) -> (usize, String) {
    (
        METHODS
            .iter()
            .position(|(k, _)| *k == m)
            .unwrap_or(METHODS.len()),
        m.to_string(),
    )
}

/// The printed name of a method folder (the folder name for methods the paper lacks).
pub fn display(m: &str) -> String {
    METHODS
        .iter()
        .find(|(k, _)| *k == m)
        .map_or_else(|| m.to_string(), |(_, d)| (*d).to_string())
}

fn task_rank(t: &str) -> (usize, String) {
    (sim::task_index(t).unwrap_or(usize::MAX), t.to_string())
}

fn sorted_dirs(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let io = |e| Error::io("reading", dir, e);
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io)? {
        let e = e.map_err(io)?;
        if e.file_type().map_err(io)?.is_dir() {
            out.push((e.file_name().to_string_lossy().into_owned(), e.path()));
        }
    }
    out.sort();
    Ok(out)
}

fn number(v: &Value, key: &str, path: &Path) -> Result<f64> {
    match v.get(key).and_then(Value::as_f64) {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(Error::bad(
            path,
            format!("`{key}` is missing or not a finite number"),
        )),
    }
}

/// Reads one eval.json of `task`/`method`.
pub fn read_entry(task: &str, method: &str, path: &Path) -> Result<Entry> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io("reading", path, e))?;
    let v: Value = serde_json::from_str(text.trim())
        .map_err(|e| Error::bad(path, format!("not a JSON object: {e}")))?;
    if let Some(t) = v.get("task").and_then(Value::as_str)
        && t != task
    {
        return Err(Error::bad(
            path,
            format!("evaluates task `{t}` but sits in the `{task}` folder"),
        ));
    }
    let sr = number(&v, "success_rate", path)?;
    if !(0.0..=1.0).contains(&sr) {
        return Err(Error::bad(
            path,
            format!("success_rate {sr} is outside [0, 1]"),
        ));
    }
    let ci = match v.get("success_ci95").and_then(Value::as_array) {
        Some(a) if a.len() == 2 => [
            a[0].as_f64().unwrap_or(f64::NAN),
            a[1].as_f64().unwrap_or(f64::NAN),
        ],
        _ => return Err(Error::bad(path, "`success_ci95` must be a pair")),
    };
    let ec = match v.get("energy_uj_per_chunk") {
        None | Some(Value::Null) => None,
        Some(_) => Some(number(&v, "energy_uj_per_chunk", path)?),
    };
    Ok(Entry {
        task: task.to_string(),
        method: method.to_string(),
        episodes: v.get("episodes").and_then(Value::as_u64).unwrap_or(0),
        sr,
        ci,
        ec,
        ar: number(&v, "avg_return", path)?,
        ec_paper: None,
        ec_paper_all_steps: None,
    })
}

/// Every `<runs>/<task>/<method>/eval.json`, tasks in the simulator's order and methods in
/// the paper's.
pub fn collect(runs: &Path) -> Result<Vec<Entry>> {
    let mut out = Vec::new();
    for (task, tdir) in sorted_dirs(runs)? {
        if !sim::TASK_NAMES.contains(&task.as_str()) {
            continue; // e.g. the report folder itself
        }
        for (method, mdir) in sorted_dirs(&tdir)? {
            let p = mdir.join("eval.json");
            if p.exists() {
                out.push(read_entry(&task, &method, &p)?);
            }
        }
    }
    out.sort_by_key(|e| (task_rank(&e.task), method_rank(&e.method)));
    if out.is_empty() {
        return Err(Error::NoRuns {
            runs: runs.to_path_buf(),
        });
    }
    Ok(out)
}

/// The tasks of `entries`, in the simulator's order.
pub fn tasks_of(entries: &[Entry]) -> Vec<String> {
    let mut t: Vec<String> = entries.iter().map(|e| e.task.clone()).collect();
    t.sort_by_key(|x| task_rank(x));
    t.dedup();
    t
}

/// The methods of `entries` (only those in `only`, if given), in the paper's order.
pub fn methods_of(entries: &[Entry], only: Option<&[&str]>) -> Vec<String> {
    let mut m: Vec<String> = entries
        .iter()
        .map(|e| e.method.clone())
        .filter(|m| only.is_none_or(|o| o.contains(&m.as_str())))
        .collect();
    m.sort_by_key(|x| method_rank(x));
    m.dedup();
    m
}

/// Fine-tuning curves of one method folder.
#[derive(Debug, Clone, PartialEq)]
pub struct Curves {
    /// Training success rate per iteration.
    pub success_rate: Vec<f32>,
    /// Training average return per iteration.
    pub avg_return: Vec<f32>,
}

/// The fine-tuning curves in `<dir>/metrics.jsonl`, if it has any (lines without both
/// `success_rate` and `avg_return`, e.g. pretraining losses, are skipped).
pub fn curves(dir: &Path) -> Result<Option<Curves>> {
    let p = dir.join("metrics.jsonl");
    if !p.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| Error::io("reading", &p, e))?;
    let (mut sr, mut ret) = (Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate() {
        let v: Value = serde_json::from_str(line)
            .map_err(|e| Error::bad(&p, format!("line {}: not JSON: {e}", i + 1)))?;
        let (Some(s), Some(r)) = (
            v.get("success_rate").and_then(Value::as_f64),
            v.get("avg_return").and_then(Value::as_f64),
        ) else {
            continue;
        };
        sr.push(s as f32);
        ret.push(r as f32);
    }
    Ok((!sr.is_empty()).then_some(Curves {
        success_rate: sr,
        avg_return: ret,
    }))
}

/// The blob a method folder evaluated, if it kept one.
pub fn blob_of(dir: &Path) -> Option<PathBuf> {
    ["finetuned.sdp", "model.sdp"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.exists())
}

/// FP32 45 nm energy (µJ) of one chunk of the paper-width version of the blob at `path`,
/// executed and paper accounting ([`train::energy::paper_width_energies`]).
pub fn paper_width_energies(path: &Path) -> Result<(f64, f64)> {
    let bytes = std::fs::read(path).map_err(|e| Error::io("reading", path, e))?;
    train::energy::paper_width_energies(&bytes).map_err(|e| Error::bad(path, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/report-runs")
    }

    #[test]
    fn malformed_or_misplaced_eval_files_are_named_in_the_error() {
        let dir = std::env::temp_dir().join(format!("lsdppo-report-{}", std::process::id()));
        let m = dir.join("hatch").join("sdp");
        std::fs::create_dir_all(&m).expect("mkdir");
        std::fs::write(m.join("eval.json"), "{\"success_rate\": 1.5}").expect("write");
        let err = format!("{:#}", collect(&dir).expect_err("bad SR"));
        assert!(
            err.contains("eval.json") && err.contains("success_rate"),
            "{err}"
        );
        std::fs::write(
            m.join("eval.json"),
            "{\"task\":\"stow\",\"success_rate\":0.5,\"success_ci95\":[0.4,0.6],\"avg_return\":1}",
        )
        .expect("write");
        let err = format!("{:#}", collect(&dir).expect_err("wrong task"));
        assert!(err.contains("stow") && err.contains("hatch"), "{err}");
        std::fs::write(m.join("eval.json"), "not json").expect("write");
        assert!(collect(&dir).is_err());
        let _ = std::fs::remove_dir_all(&dir);
        let empty = std::env::temp_dir().join(format!("lsdppo-report-e-{}", std::process::id()));
        std::fs::create_dir_all(&empty).expect("mkdir");
        assert!(format!("{:#}", collect(&empty).expect_err("empty")).contains("eval.json"));
        let _ = std::fs::remove_dir_all(&empty);
    }

    #[test]
    fn the_fixture_reads_in_task_and_method_order() {
        let entries = collect(&fixture()).expect("fixture reads");
        assert_eq!(entries.len(), 7);
        assert_eq!(tasks_of(&entries), ["hatch", "stow"]);
        assert_eq!(methods_of(&entries, None)[0], "gbc");
    }
}
