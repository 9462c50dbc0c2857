//! `lsdppo report`: the paper-style results tables built from run folders.
//!
//! The contract with the scripts that fill the folders: `<runs>/<task>/<method>/eval.json`
//! holds the last line of `lsdppo eval --json` for that method on that task; a method
//! folder may also hold `metrics.jsonl` (fine-tuning curves, one `IterStats` per line),
//! `episode.demos` (a successful episode saved by `lsdppo eval --save-success`) and the
//! evaluated blob (`finetuned.sdp` or `model.sdp`). From those the report writes Table II
//! (SR, EC, AR of every method), Table III (SDP, SDPPO, L-SDPPO) as Markdown and CSV,
//! learning curves per task and one trajectory plot per task.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::{Value, json};
use train::export::write_atomic;

/// Methods in the order of the paper's tables, with their printed names.
pub const METHODS: [(&str, &str); 13] = [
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
];

/// The methods of the ablation (Table III).
pub const ABLATION: [&str; 5] = ["sdp", "sdppo", "l-sdppo", "sdppo-best", "l-sdppo-best"];

/// Arguments of `lsdppo report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Root of the run folders (`<runs>/<task>/<method>/eval.json`).
    #[arg(long, default_value = "runs/ablation")]
    pub runs: PathBuf,
    /// Output folder (default: `<runs>/report`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also price every diffusion method at the paper's widths (hidden 2048, one block,
    /// seeded random weights) with the 45 nm FP32 constants.
    #[arg(long)]
    pub paper_widths: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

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
    /// Energy per chunk at the paper's widths, µJ (only with `--paper-widths`).
    pub ec_paper: Option<f64>,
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

fn display(m: &str) -> String {
    METHODS
        .iter()
        .find(|(k, _)| *k == m)
        .map_or_else(|| m.to_string(), |(_, d)| (*d).to_string())
}

fn task_rank(t: &str) -> (usize, String) {
    (
        sim::TASK_NAMES
            .iter()
            .position(|k| *k == t)
            .unwrap_or(usize::MAX),
        t.to_string(),
    )
}

fn sorted_dirs(dir: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))? {
        let e = e?;
        if e.file_type()?.is_dir() {
            out.push((e.file_name().to_string_lossy().into_owned(), e.path()));
        }
    }
    out.sort();
    Ok(out)
}

fn number(v: &Value, key: &str, path: &Path) -> Result<f64> {
    match v.get(key).and_then(Value::as_f64) {
        Some(x) if x.is_finite() => Ok(x),
        _ => bail!(
            "{}: `{key}` is missing or not a finite number",
            path.display()
        ),
    }
}

/// Reads one eval.json.
pub fn read_entry(task: &str, method: &str, path: &Path) -> Result<Entry> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let v: Value = serde_json::from_str(text.trim())
        .with_context(|| format!("{}: not a JSON object", path.display()))?;
    if let Some(t) = v.get("task").and_then(Value::as_str)
        && t != task
    {
        bail!(
            "{}: evaluates task `{t}` but sits in the `{task}` folder",
            path.display()
        );
    }
    let sr = number(&v, "success_rate", path)?;
    if !(0.0..=1.0).contains(&sr) {
        bail!("{}: success_rate {sr} is outside [0, 1]", path.display());
    }
    let ci = match v.get("success_ci95").and_then(Value::as_array) {
        Some(a) if a.len() == 2 => [
            a[0].as_f64().unwrap_or(f64::NAN),
            a[1].as_f64().unwrap_or(f64::NAN),
        ],
        _ => bail!("{}: `success_ci95` must be a pair", path.display()),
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
        bail!(
            "no <task>/<method>/eval.json under {} (run scripts/ablation.sh first)",
            runs.display()
        );
    }
    Ok(out)
}

fn tasks_of(entries: &[Entry]) -> Vec<String> {
    let mut t: Vec<String> = entries.iter().map(|e| e.task.clone()).collect();
    t.sort_by_key(|x| task_rank(x));
    t.dedup();
    t
}

fn methods_of(entries: &[Entry], only: Option<&[&str]>) -> Vec<String> {
    let mut m: Vec<String> = entries
        .iter()
        .map(|e| e.method.clone())
        .filter(|m| only.is_none_or(|o| o.contains(&m.as_str())))
        .collect();
    m.sort_by_key(|x| method_rank(x));
    m.dedup();
    m
}

fn sr_cell(e: &Entry) -> String {
    format!("{:.2} [{:.2}, {:.2}]", e.sr, e.ci[0], e.ci[1])
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".to_string(), |x| format!("{x:.digits$}"))
}

/// Means over the tasks a method has; the count says how many.
fn average(rows: &[&Entry], f: impl Fn(&Entry) -> Option<f64>) -> Option<f64> {
    let v: Vec<f64> = rows.iter().filter_map(|e| f(e)).collect();
    (!v.is_empty() && v.len() == rows.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

type Lookup<'a> = BTreeMap<(&'a str, &'a str), &'a Entry>;

fn lookup(entries: &[Entry]) -> Lookup<'_> {
    entries
        .iter()
        .map(|e| ((e.task.as_str(), e.method.as_str()), e))
        .collect()
}

/// One Markdown sub-table: methods as rows, tasks (and the average) as columns.
fn md_grid(
    title: &str,
    tasks: &[String],
    methods: &[String],
    map: &Lookup<'_>,
    cell: &dyn Fn(&Entry) -> String,
    avg: &dyn Fn(&[&Entry]) -> String,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "**{title}**\n");
    let _ = writeln!(s, "| Method | {} | Average |", tasks.join(" | "));
    let _ = writeln!(s, "|---|{}---|", "---|".repeat(tasks.len()));
    for m in methods {
        let rows: Vec<&Entry> = tasks
            .iter()
            .filter_map(|t| map.get(&(t.as_str(), m.as_str())).copied())
            .collect();
        let cells: Vec<String> = tasks
            .iter()
            .map(|t| {
                map.get(&(t.as_str(), m.as_str()))
                    .map_or("—".into(), |e| cell(e))
            })
            .collect();
        let a = if rows.len() == tasks.len() {
            avg(&rows)
        } else {
            format!("— ({}/{} tasks)", rows.len(), tasks.len())
        };
        let _ = writeln!(s, "| {} | {} | {a} |", display(m), cells.join(" | "));
    }
    s.push('\n');
    s
}

fn csv(entries: &[Entry], methods: &[String]) -> String {
    let mut s = String::from("task,method,episodes,sr,sr_ci_lo,sr_ci_hi,ec_uj,ar,ec_paper_uj\n");
    for e in entries.iter().filter(|e| methods.contains(&e.method)) {
        let _ = writeln!(
            s,
            "{},{},{},{:.4},{:.4},{:.4},{},{:.3},{}",
            e.task,
            display(&e.method),
            e.episodes,
            e.sr,
            e.ci[0],
            e.ci[1],
            e.ec.map_or(String::new(), |x| format!("{x:.4}")),
            e.ar,
            e.ec_paper.map_or(String::new(), |x| format!("{x:.3}")),
        );
    }
    s
}

/// The SR and EC grids both tables start with.
fn sr_and_ec(tasks: &[String], methods: &[String], map: &Lookup<'_>) -> String {
    md_grid("SR", tasks, methods, map, &sr_cell, &|r| {
        opt(average(r, |e| Some(e.sr)), 2)
    }) + &md_grid(
        "EC (µJ per chunk)",
        tasks,
        methods,
        map,
        &|e| opt(e.ec, 2),
        &|r| opt(average(r, |e| e.ec), 2),
    )
}

/// Table II (every method): Markdown and CSV.
pub fn table2(entries: &[Entry]) -> (String, String) {
    let (tasks, methods, map) = (
        tasks_of(entries),
        methods_of(entries, None),
        lookup(entries),
    );
    let mut md = String::from(
        "### Table II — success rate (SR, Wilson 95 % interval), energy per action chunk (EC, µJ, \
         FP32 45 nm, counted by infer-core), average return (AR)\n\n",
    );
    md += &sr_and_ec(&tasks, &methods, &map);
    md += &md_grid(
        "AR",
        &tasks,
        &methods,
        &map,
        &|e| format!("{:.1}", e.ar),
        &|r| opt(average(r, |e| Some(e.ar)), 1),
    );
    if entries.iter().any(|e| e.ec_paper.is_some()) {
        md += &md_grid(
            "EC at the paper's widths (µJ per chunk, seeded random weights, 45 nm)",
            &tasks,
            &methods,
            &map,
            &|e| opt(e.ec_paper, 1),
            &|r| opt(average(r, |e| e.ec_paper), 1),
        );
    }
    (md, csv(entries, &methods))
}

/// Table III (SDP, SDPPO, L-SDPPO): Markdown and CSV.
pub fn table3(entries: &[Entry]) -> (String, String) {
    let (tasks, map) = (tasks_of(entries), lookup(entries));
    let methods = methods_of(entries, Some(&ABLATION));
    let mut md = String::from(
        "### Table III — ablation: success rate (Wilson 95 % interval) and energy per chunk\n\n",
    );
    md += &sr_and_ec(&tasks, &methods, &map);
    (md, csv(entries, &methods))
}

/// Fine-tuning curves of one method folder: (SR, return) per iteration.
fn curves(dir: &Path) -> Result<Option<(Vec<f32>, Vec<f32>)>> {
    let p = dir.join("metrics.jsonl");
    if !p.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
    let (mut sr, mut ret) = (Vec::new(), Vec::new());
    for (i, line) in text.lines().enumerate() {
        let v: Value = serde_json::from_str(line)
            .with_context(|| format!("{} line {}: not JSON", p.display(), i + 1))?;
        let (Some(s), Some(r)) = (
            v.get("success_rate").and_then(Value::as_f64),
            v.get("avg_return").and_then(Value::as_f64),
        ) else {
            continue; // e.g. pretraining loss lines
        };
        sr.push(s as f32);
        ret.push(r as f32);
    }
    Ok((!sr.is_empty()).then_some((sr, ret)))
}

/// The blob a method folder evaluated, if it kept one.
fn blob_of(dir: &Path) -> Option<PathBuf> {
    ["finetuned.sdp", "model.sdp"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.exists())
}

/// FP32 45 nm energy of one chunk of the paper-width version of the blob at `path`.
fn paper_width_energy(path: &Path) -> Result<f64> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    train::energy::paper_width_energy(&bytes)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// `lsdppo report`.
pub fn report(args: &ReportArgs) -> Result<()> {
    let mut entries = collect(&args.runs)?;
    let out = args.out.clone().unwrap_or_else(|| args.runs.join("report"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if args.paper_widths {
        for e in &mut entries {
            if let Some(b) = blob_of(&args.runs.join(&e.task).join(&e.method)) {
                e.ec_paper = Some(paper_width_energy(&b)?);
            }
        }
    }
    let (md2, csv2) = table2(&entries);
    let (md3, csv3) = table3(&entries);
    let mut written = Vec::new();
    for (name, text) in [
        ("table2.md", &md2),
        ("table2.csv", &csv2),
        ("table3.md", &md3),
        ("table3.csv", &csv3),
    ] {
        write_atomic(&out.join(name), text.as_bytes())?;
        written.push(out.join(name));
    }
    for task in tasks_of(&entries) {
        let (mut names, mut srs, mut rets) = (Vec::new(), Vec::new(), Vec::new());
        let mut trajectory = None;
        for m in methods_of(&entries, None) {
            let dir = args.runs.join(&task).join(&m);
            if let Some((s, r)) = curves(&dir)? {
                names.push(display(&m));
                srs.push(s);
                rets.push(r);
            }
            let ep = dir.join("episode.demos");
            if ep.exists() {
                trajectory = Some((m.clone(), ep)); // the last method in table order wins
            }
        }
        if !names.is_empty() {
            for (what, data, label) in [("sr", &srs, "SR"), ("return", &rets, "return")] {
                let series: Vec<(&str, &[f32])> = names
                    .iter()
                    .map(String::as_str)
                    .zip(data.iter().map(Vec::as_slice))
                    .collect();
                let svg = crate::quickstart::lines_svg(
                    &format!("{task}: training {label} per fine-tuning iteration"),
                    "iteration",
                    label,
                    &series,
                );
                let p = out.join(format!("curves_{task}_{what}.svg"));
                write_atomic(&p, svg.as_bytes())?;
                written.push(p);
            }
        }
        if let Some((m, path)) = trajectory {
            let data = sim::Dataset::read(&path, None)?;
            if let Some(ep) = data.episodes.first() {
                let p = out.join(format!("trajectory_{task}.svg"));
                write_atomic(&p, crate::sim_cmds::episode_svg(ep).as_bytes())?;
                eprintln!("{task}: trajectory of a successful {} episode", display(&m));
                written.push(p);
            }
        }
    }
    print!("{md2}{md3}");
    println!("wrote {} files to {}", written.len(), out.display());
    if args.json {
        let rows: Vec<Value> = entries
            .iter()
            .map(|e| {
                json!({"task": e.task, "method": e.method, "episodes": e.episodes, "success_rate": e.sr,
                       "success_ci95": e.ci, "energy_uj_per_chunk": e.ec, "avg_return": e.ar,
                       "energy_uj_per_chunk_paper_widths": e.ec_paper})
            })
            .collect();
        println!(
            "{}",
            json!({"out": out.display().to_string(), "entries": rows,
                   "files": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()})
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/report-runs")
    }

    #[test]
    fn the_fixture_gives_the_expected_tables() {
        let entries = collect(&fixture()).expect("fixture reads");
        assert_eq!(entries.len(), 7);
        let (md3, csv3) = table3(&entries);
        let (md2, csv2) = table2(&entries);
        let golden = |name: &str| {
            std::fs::read_to_string(fixture().join("expected").join(name))
                .expect("golden file")
                .replace("\r\n", "\n")
        };
        assert_eq!(md3, golden("table3.md"), "table3.md:\n{md3}");
        assert_eq!(csv3, golden("table3.csv"), "table3.csv:\n{csv3}");
        assert_eq!(md2, golden("table2.md"), "table2.md:\n{md2}");
        assert_eq!(csv2, golden("table2.csv"), "table2.csv:\n{csv2}");
    }

    #[test]
    fn averages_are_means_over_tasks_and_gaps_are_marked() {
        let entries = collect(&fixture()).expect("fixture reads");
        let (md3, _) = table3(&entries);
        // SDP: hatch 1.00 and stow 0.49 → 0.745 → "0.74" or "0.75" by rounding of 0.745.
        let sdp = md3
            .lines()
            .find(|l| l.starts_with("| SDP |"))
            .expect("SDP row");
        assert!(
            sdp.ends_with(&format!("| {:.2} |", (1.0 + 0.49) / 2.0)),
            "{sdp}"
        );
        // GBC has no energy in the fixture: shown as a dash, not a number.
        let (md2, _) = table2(&entries);
        let gbc_ec = md2
            .split("**EC (µJ per chunk)**")
            .nth(1)
            .and_then(|s| s.lines().find(|l| l.starts_with("| GBC |")))
            .expect("GBC EC row");
        assert!(gbc_ec.contains("—"), "{gbc_ec}");
        // L-SDPPO ran on one of two tasks only.
        let l = md3
            .lines()
            .find(|l| l.starts_with("| L-SDPPO |"))
            .expect("row");
        assert!(l.contains("(1/2 tasks)"), "{l}");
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
}
