//! A training run's folder, the same for fine-tuning and every baseline: where the state
//! file lives and whether a fresh run may start there ([`RunDir::check_fresh`]), the
//! per-iteration metrics log that a resumed run trims to the iterations its saved state
//! holds ([`RunDir::metrics`], [`MetricsLog`]), the best-validation record
//! ([`BestValidation`]) and the wall-clock budget of one invocation ([`Budget`]).
//!
//! What it is not for: what a row of metrics holds, or how a policy is trained, validated
//! or exported — callers hand in serialisable rows and finished blobs.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;
use serde_json::Value;

use crate::export::write_atomic;
use crate::{Error, Result};

/// The metrics log of a run.
pub const METRICS: &str = "metrics.jsonl";
/// The best validation so far (JSON: at least `iteration` and `val_success_rate`).
pub const BEST_JSON: &str = "best.json";
/// The blob of the best validation.
pub const BEST_BLOB: &str = "best.sdp";
/// One line per validation.
pub const VALIDATION: &str = "validation.jsonl";

/// A run folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
    /// Set when [`RunDir::create`] made the folder: the last clone to go removes it again
    /// if nothing was written into it (a run that failed before its first file leaves no
    /// empty folder behind).
    _created: Option<std::sync::Arc<Created>>,
}

/// A folder this process created; dropping it removes the folder if it is still empty
/// (`remove_dir` refuses a non-empty one, so written results always stay).
#[derive(Debug)]
struct Created(PathBuf);

impl Drop for Created {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.0);
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_owned(),
        source,
    }
}

impl RunDir {
    /// The folder `root`, created (with its parents) when missing.
    /// If this call made it, it is removed again when the last clone of the returned value
    /// is dropped with the folder still empty.
    pub fn create(root: &Path) -> Result<Self> {
        let fresh = !root.exists();
        std::fs::create_dir_all(root).map_err(io_err(root))?;
        Ok(Self {
            root: root.to_owned(),
            _created: fresh.then(|| std::sync::Arc::new(Created(root.to_owned()))),
        })
    }

    /// The folder `root` as it is (nothing is created).
    pub fn at(root: &Path) -> Self {
        Self {
            root: root.to_owned(),
            _created: None,
        }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The file `name` inside the folder.
    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Refuses to start a fresh run over an existing state file `state`.
    pub fn check_fresh(&self, state: &str) -> Result<()> {
        let path = self.path(state);
        if path.exists() {
            return Err(Error::BadFile {
                path,
                reason: "exists; pass --resume or choose another --out".into(),
            });
        }
        Ok(())
    }

    /// Opens the metrics log for appending. A fresh run (`saved` = None) starts it empty; a
    /// resumed run whose state holds `saved` iterations keeps only the lines with
    /// `iteration` ≤ `saved`, so lines written after the last state save (a crash between
    /// the two) do not outlive it and the file always matches the state.
    pub fn metrics(&self, saved: Option<u32>) -> Result<MetricsLog> {
        self.metrics_by("iteration", saved.map(u64::from))
    }

    /// [`RunDir::metrics`] for a log whose rows count in `key` (pretraining counts
    /// `epoch`s): a resumed run keeps the rows with `key` ≤ `saved`.
    pub fn metrics_by(&self, key: &str, saved: Option<u64>) -> Result<MetricsLog> {
        let path = self.path(METRICS);
        let mut rows = Vec::new();
        let mut kept = String::new();
        if let Some(saved) = saved
            && path.exists()
        {
            let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
            for (k, line) in text.lines().enumerate() {
                let v: Value = serde_json::from_str(line).map_err(|e| Error::BadFile {
                    path: path.clone(),
                    reason: format!("malformed line {}: {e}", k + 1),
                })?;
                if v[key].as_u64().is_some_and(|i| i <= saved) {
                    kept.push_str(line);
                    kept.push('\n');
                    rows.push(v);
                }
            }
        }
        write_atomic(&path, kept.as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        Ok(MetricsLog { path, file, rows })
    }

    /// Appends one JSON line to the file `name` (created when missing).
    pub fn append_line(&self, name: &str, line: &Value) -> Result<()> {
        let path = self.path(name);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        writeln!(f, "{line}").map_err(io_err(&path))
    }

    /// The best validation so far: read from `best.json` when resuming and it exists,
    /// none otherwise.
    pub fn best(&self, resume: bool) -> Result<BestValidation> {
        self.best_as(resume, BEST_JSON, BEST_BLOB)
    }

    /// [`RunDir::best`] kept in the files `json` and `blob` of the folder instead (a second
    /// series of validations, such as of a running average of the weights).
    pub fn best_as(&self, resume: bool, json: &str, blob: &str) -> Result<BestValidation> {
        let path = self.path(json);
        let best = if resume && path.exists() {
            let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
            let bad = |reason: &str| Error::BadFile {
                path: path.clone(),
                reason: reason.into(),
            };
            let v: Value = serde_json::from_str(&text).map_err(|_| bad("not JSON"))?;
            match (v["iteration"].as_u64(), v["val_success_rate"].as_f64()) {
                (Some(i), Some(sr)) => Some((i as u32, sr)),
                _ => return Err(bad("needs iteration and val_success_rate")),
            }
        } else {
            None
        };
        Ok(BestValidation {
            json: path,
            blob: self.path(blob),
            best,
        })
    }
}

/// The metrics log of a run, open for appending, with the lines kept from before.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    file: std::fs::File,
    rows: Vec<Value>,
}

impl MetricsLog {
    /// The lines kept when the log was opened (a resumed run's earlier iterations).
    pub fn rows(&self) -> &[Value] {
        &self.rows
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one row as a JSON line.
    pub fn append<T: Serialize>(&mut self, row: &T) -> Result<()> {
        let line = serde_json::to_string(row).map_err(|e| Error::BadFile {
            path: self.path.clone(),
            reason: e.to_string(),
        })?;
        writeln!(self.file, "{line}").map_err(io_err(&self.path))
    }
}

/// The best validation of a run: (iteration, success rate), with its JSON record and blob.
#[derive(Debug, Clone)]
pub struct BestValidation {
    json: PathBuf,
    blob: PathBuf,
    best: Option<(u32, f64)>,
}

impl BestValidation {
    /// (iteration, validation success rate) of the best so far.
    pub fn get(&self) -> Option<(u32, f64)> {
        self.best
    }

    /// Offers the validation of `iteration` with `success_rate`: when it is the first or
    /// beats the best strictly, `blob` becomes `best.sdp` and `record` `best.json`.
    /// Returns whether it did.
    pub fn offer(
        &mut self,
        iteration: u32,
        success_rate: f64,
        record: &Value,
        blob: &[u8],
    ) -> Result<bool> {
        if !self.best.is_none_or(|(_, b)| success_rate > b) {
            return Ok(false);
        }
        write_atomic(&self.blob, blob)?;
        write_atomic(&self.json, record.to_string().as_bytes())?;
        self.best = Some((iteration, success_rate));
        Ok(true)
    }
}

/// The wall-clock budget of one invocation (`--max-minutes`).
#[derive(Debug, Clone, Copy)]
pub struct Budget {
    started: Instant,
    max_minutes: Option<f64>,
}

impl Budget {
    /// A budget of `max_minutes` (none: unlimited) starting now; refuses a limit that is
    /// not a positive number.
    pub fn new(max_minutes: Option<f64>) -> Result<Self> {
        if max_minutes.is_some_and(|m| !(m.is_finite() && m > 0.0)) {
            return Err(Error::Config("max_minutes must be a positive number"));
        }
        Ok(Self {
            started: Instant::now(),
            max_minutes,
        })
    }

    /// The limit, minutes.
    pub fn limit(&self) -> Option<f64> {
        self.max_minutes
    }

    /// Whether the time since the start has passed the limit.
    pub fn exhausted(&self) -> bool {
        self.max_minutes
            .is_some_and(|m| self.started.elapsed().as_secs_f64() > m * 60.0)
    }

    /// Minutes since the start.
    pub fn minutes(&self) -> f64 {
        self.started.elapsed().as_secs_f64() / 60.0
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_created_folder_left_empty_is_removed_and_one_with_results_stays() {
        let base = std::env::temp_dir().join(format!("lsdppo-rundir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&base);
        let (empty, used) = (base.join("empty"), base.join("used"));
        {
            let a = RunDir::create(&empty).expect("create");
            let copy = a.clone();
            drop(a);
            assert!(empty.is_dir(), "a clone still holds the folder");
            drop(copy);
        }
        assert!(
            !empty.exists(),
            "an empty folder this run created is removed"
        );
        {
            let run = RunDir::create(&used).expect("create");
            std::fs::write(run.path("metrics.jsonl"), b"{}\n").expect("write");
        }
        assert!(used.join("metrics.jsonl").exists(), "results stay");
        // A folder that existed before is never removed, even empty.
        let before = base.join("before");
        std::fs::create_dir_all(&before).expect("mkdir");
        drop(RunDir::create(&before).expect("create"));
        assert!(before.is_dir());
        let _ = std::fs::remove_dir_all(&base);
    }

    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("lsdppo-run-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_resumed_log_keeps_only_the_iterations_of_the_saved_state() {
        let d = temp("metrics");
        let run = RunDir::create(&d).expect("create");
        let mut log = run.metrics(None).expect("fresh");
        for i in 1..=4u32 {
            log.append(&serde_json::json!({"iteration": i, "x": i * 10}))
                .expect("append");
        }
        drop(log);
        let log = run.metrics(Some(2)).expect("resume");
        let its: Vec<u64> = log
            .rows()
            .iter()
            .map(|v| v["iteration"].as_u64().unwrap_or(0))
            .collect();
        assert_eq!(its, [1, 2]);
        let text = std::fs::read_to_string(run.path(METRICS)).expect("read");
        assert_eq!(text.lines().count(), 2, "{text}");
        // A fresh run starts the log empty.
        drop(log);
        assert!(run.metrics(None).expect("fresh").rows().is_empty());
        assert!(
            std::fs::read_to_string(run.path(METRICS))
                .expect("read")
                .is_empty()
        );
        std::fs::write(run.path(METRICS), "not json\n").expect("write");
        let err = run.metrics(Some(1)).expect_err("malformed").to_string();
        assert!(err.contains("malformed line 1"), "{err}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn the_best_validation_moves_only_on_a_strict_improvement_and_reloads() {
        let d = temp("best");
        let run = RunDir::create(&d).expect("create");
        std::fs::write(run.path("s.state"), b"x").expect("state");
        assert!(run.check_fresh("s.state").is_err());
        assert!(run.check_fresh("other.state").is_ok());
        let mut best = run.best(false).expect("best");
        assert_eq!(best.get(), None);
        let rec = |i: u32, sr: f64| serde_json::json!({"iteration": i, "val_success_rate": sr});
        assert!(best.offer(0, 0.5, &rec(0, 0.5), b"a").expect("offer"));
        assert!(!best.offer(1, 0.5, &rec(1, 0.5), b"b").expect("offer"));
        assert!(best.offer(2, 0.75, &rec(2, 0.75), b"c").expect("offer"));
        assert_eq!(std::fs::read(run.path(BEST_BLOB)).expect("blob"), b"c");
        assert_eq!(run.best(true).expect("reload").get(), Some((2, 0.75)));
        assert_eq!(run.best(false).expect("fresh").get(), None);
        std::fs::write(run.path(BEST_JSON), "{}").expect("write");
        assert!(run.best(true).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_budget_refuses_bad_limits_and_runs_out() {
        assert!(Budget::new(Some(0.0)).is_err());
        assert!(Budget::new(Some(f64::NAN)).is_err());
        assert!(!Budget::new(None).expect("none").exhausted());
        let b = Budget::new(Some(1e-9)).expect("tiny");
        std::thread::sleep(std::time::Duration::from_millis(2));
        assert!(b.exhausted());
    }
}
