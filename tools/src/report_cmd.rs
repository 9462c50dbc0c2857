//! `lsdppo report`: the paper-style results tables and figures built from run folders, as
//! a thin command over the `report` crate (which reads the folders, builds the tables and
//! draws the plots); this file parses the flags and prints the tables and the `--json`
//! summary.
//!
//! The contract with the scripts that fill the folders: `<runs>/<task>/<method>/eval.json`
//! holds the last line of `lsdppo eval --json` for that method on that task; a method
//! folder may also hold `metrics.jsonl` (fine-tuning curves, one `IterStats` per line),
//! `episode.demos` (a successful episode saved by `lsdppo eval --save-success`) and the
//! evaluated blob (`finetuned.sdp` or `model.sdp`). From those the report writes Table II
//! (SR, EC, AR of every method), Table III (SDP, SDPPO, L-SDPPO) and the significance of
//! every improvement they can claim (one-sided two-proportion z-test) as Markdown and CSV,
//! learning curves per task and one trajectory plot per task.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use report::runs::display;
use serde_json::{Value, json};

pub use report::runs::{ABLATION, METHODS};
pub use report::{Entry, collect, read_entry};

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
    /// Run folders of further training seeds (the same layout, the same test episodes;
    /// repeatable): adds `seeds.md` and `seeds.csv`, one column per folder (`--runs`
    /// first) with each folder's own tests against its SDP (DP for DPPO).
    #[arg(long = "seed-runs", value_name = "DIR")]
    pub seed_runs: Vec<PathBuf>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo report`.
pub fn report(args: &ReportArgs) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| args.runs.join("report"));
    let r = report::write_report(&args.runs, &out, args.paper_widths)?;
    for (task, method) in &r.trajectories {
        eprintln!(
            "{task}: trajectory of a successful {} episode",
            display(method)
        );
    }
    print!(
        "{}{}{}",
        r.table2.markdown, r.table3.markdown, r.significance.markdown
    );
    let mut files = r.files.clone();
    if !args.seed_runs.is_empty() {
        let mut sets = vec![(args.runs.display().to_string(), r.entries.clone())];
        for dir in &args.seed_runs {
            sets.push((dir.display().to_string(), collect(dir)?));
        }
        let t = report::seeds_table(&sets);
        print!("{}", t.markdown);
        for (name, text) in [("seeds.md", &t.markdown), ("seeds.csv", &t.csv)] {
            let p = out.join(name);
            let tmp = out.join(format!(".{name}.tmp"));
            std::fs::write(&tmp, text)?;
            std::fs::rename(&tmp, &p)?;
            files.push(p);
        }
    }
    println!("wrote {} files to {}", files.len(), out.display());
    if args.json {
        let rows: Vec<Value> = r
            .entries
            .iter()
            .map(|e| {
                json!({"task": e.task, "method": e.method, "episodes": e.episodes, "success_rate": e.sr,
                       "success_ci95": e.ci, "energy_uj_per_chunk": e.ec, "avg_return": e.ar,
                       "energy_uj_per_chunk_paper_widths": e.ec_paper,
                       "energy_uj_per_chunk_paper_widths_paper_accounting": e.ec_paper_all_steps})
            })
            .collect();
        let sig: Vec<Value> = r
            .comparisons
            .iter()
            .map(|c| {
                json!({"task": c.task, "new": c.new, "base": c.base,
                       "k_new": c.new_counts.0, "n_new": c.new_counts.1,
                       "k_base": c.base_counts.0, "n_base": c.base_counts.1,
                       "z": c.test.map(|t| t.z), "p": c.test.map(|t| t.p)})
            })
            .collect();
        println!(
            "{}",
            json!({"out": out.display().to_string(), "entries": rows, "significance": sig,
                   "files": files.iter().map(|p| p.display().to_string()).collect::<Vec<_>>()})
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The arguments of a report of `runs` into `out`.
    fn args(runs: &std::path::Path, out: &std::path::Path, seed_runs: Vec<PathBuf>) -> ReportArgs {
        ReportArgs {
            runs: runs.to_path_buf(),
            out: Some(out.to_path_buf()),
            paper_widths: false,
            seed_runs,
            json: true,
        }
    }

    #[test]
    fn the_command_writes_the_fixture_tables_byte_for_byte() {
        let runs =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/report-runs");
        let out = std::env::temp_dir().join(format!("lsdppo-report-cmd-{}", std::process::id()));
        report(&args(&runs, &out, Vec::new())).expect("report");
        for name in [
            "table2.md",
            "table2.csv",
            "table3.md",
            "table3.csv",
            "significance.md",
            "significance.csv",
        ] {
            let got = std::fs::read_to_string(out.join(name)).expect("written");
            let want = std::fs::read_to_string(runs.join("expected").join(name))
                .expect("golden")
                .replace("\r\n", "\n");
            assert_eq!(got, want, "{name}");
        }
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn seed_runs_add_a_table_with_one_column_per_folder() {
        let runs =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/report-runs");
        let out = std::env::temp_dir().join(format!("lsdppo-report-seeds-{}", std::process::id()));
        report(&args(&runs, &out, vec![runs.clone()])).expect("report");
        let md = std::fs::read_to_string(out.join("seeds.md")).expect("seeds.md written");
        let csv = std::fs::read_to_string(out.join("seeds.csv")).expect("seeds.csv written");
        // The same folder twice: every row has two equal cells and their mean.
        assert!(md.contains("| SDPPO |"), "{md}");
        assert_eq!(
            csv.lines().count(),
            1 + 2 * collect(&runs).expect("fixture").len()
        );
        let bad = report(&args(&runs, &out, vec![out.join("no-such-folder")]));
        assert!(bad.is_err(), "a missing seed folder is an error");
        let _ = std::fs::remove_dir_all(&out);
    }
}
