//! The report folder: Table II and III (Markdown and CSV), the learning curves of every
//! task that has fine-tuning logs, a success-against-energy plot per task over every
//! method with a counted energy (its Pareto front marked), and one trajectory plot per
//! task that kept a successful episode, all written atomically into one folder.
//!
//! What it is for: `lsdppo report`, as a function tests can call. What it is not for:
//! printing or JSON (the command does that with the returned [`Report`]).

use std::path::{Path, PathBuf};

use train::export::write_atomic;

use crate::runs::{
    Entry, blob_of, collect, curves, display, methods_of, paper_width_energies, tasks_of,
};
use crate::tables::{Comparison, Table, comparisons, significance, table2, table3};
use crate::{Error, Result, plot};

/// What [`write_report`] produced.
#[derive(Debug, Clone)]
pub struct Report {
    /// The rows the tables were built from, in table order.
    pub entries: Vec<Entry>,
    /// Table II (every method).
    pub table2: Table,
    /// Table III (the ablation).
    pub table3: Table,
    /// The significance of every improvement the tables can claim (see
    /// [`crate::tables::COMPARISONS`]), as a table and as rows.
    pub significance: Table,
    /// The rows of `significance`.
    pub comparisons: Vec<Comparison>,
    /// Every file written, in writing order.
    pub files: Vec<PathBuf>,
    /// (task, method) of each trajectory plot: the method whose successful episode it shows.
    pub trajectories: Vec<(String, String)>,
}

/// Reads `runs`, prices every method that kept a blob at the paper's widths when
/// `paper_widths` is set, and writes the tables and plots into `out` (created if needed).
pub fn write_report(runs: &Path, out: &Path, paper_widths: bool) -> Result<Report> {
    let mut entries = collect(runs)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io("creating", out, e))?;
    if paper_widths {
        for e in &mut entries {
            if let Some(b) = blob_of(&runs.join(&e.task).join(&e.method)) {
                let (executed, paper) = paper_width_energies(&b)?;
                (e.ec_paper, e.ec_paper_all_steps) = (Some(executed), Some(paper));
            }
        }
    }
    let (t2, t3, sig) = (table2(&entries), table3(&entries), significance(&entries));
    let mut files = Vec::new();
    let mut write = |name: String, text: &str| -> Result<()> {
        let p = out.join(name);
        write_atomic(&p, text.as_bytes())?;
        files.push(p);
        Ok(())
    };
    for (name, text) in [
        ("table2.md", &t2.markdown),
        ("table2.csv", &t2.csv),
        ("table3.md", &t3.markdown),
        ("table3.csv", &t3.csv),
        ("significance.md", &sig.markdown),
        ("significance.csv", &sig.csv),
    ] {
        write(name.to_string(), text)?;
    }
    let mut trajectories = Vec::new();
    for task in tasks_of(&entries) {
        let (mut names, mut srs, mut rets) = (Vec::new(), Vec::new(), Vec::new());
        let mut trajectory = None;
        for m in methods_of(&entries, None) {
            let dir = runs.join(&task).join(&m);
            if let Some(c) = curves(&dir)? {
                names.push(display(&m));
                srs.push(c.success_rate);
                rets.push(c.avg_return);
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
                let svg = plot::lines_svg(
                    &format!("{task}: training {label} per fine-tuning iteration"),
                    "iteration",
                    label,
                    &series,
                );
                write(format!("curves_{task}_{what}.svg"), &svg)?;
            }
        }
        // Success against energy per chunk, every method with a counted energy.
        let priced: Vec<&Entry> = entries
            .iter()
            .filter(|e| e.task == task && e.ec.is_some_and(f64::is_finite))
            .collect();
        if !priced.is_empty() {
            let pairs: Vec<(f64, f64)> = priced
                .iter()
                .map(|e| (e.sr, e.ec.unwrap_or(f64::NAN)))
                .collect();
            let points: Vec<plot::ParetoPoint> = priced
                .iter()
                .zip(plot::pareto_flags(&pairs))
                .map(|(e, pareto)| plot::ParetoPoint {
                    energy: e.ec.unwrap_or(f64::NAN),
                    success: e.sr,
                    ci95: e.ci,
                    pareto,
                })
                .collect();
            let labels: Vec<String> = priced.iter().map(|e| display(&e.method)).collect();
            let svg = plot::pareto_svg_labelled(
                &format!("{task}: success against energy per chunk, every method"),
                "counted energy per chunk, µJ (fp32_45nm, as in Table II)",
                &points,
                &labels,
            );
            write(format!("pareto_{task}.svg"), &svg)?;
        }
        if let Some((m, path)) = trajectory {
            let data = sim::Dataset::read(&path, None)?;
            if let Some(ep) = data.episodes.first() {
                write(format!("trajectory_{task}.svg"), &plot::episode_svg(ep))?;
                trajectories.push((task.clone(), m));
            }
        }
    }
    let comparisons = comparisons(&entries);
    Ok(Report {
        entries,
        table2: t2,
        table3: t3,
        significance: sig,
        comparisons,
        files,
        trajectories,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fixture_report_writes_the_tables_it_returns() {
        let runs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/report-runs");
        let out = std::env::temp_dir().join(format!("lsdppo-report-out-{}", std::process::id()));
        let r = write_report(&runs, &out, false).expect("report");
        assert_eq!(r.entries.len(), 7);
        let names: Vec<String> = r
            .files
            .iter()
            .map(|p| {
                p.file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        assert_eq!(
            names[..4],
            ["table2.md", "table2.csv", "table3.md", "table3.csv"]
        );
        let md3 = std::fs::read_to_string(out.join("table3.md")).expect("table3.md");
        assert_eq!(md3, r.table3.markdown);
        // One success-against-energy plot per task, a label for each priced method.
        for task in tasks_of(&r.entries) {
            let svg = std::fs::read_to_string(out.join(format!("pareto_{task}.svg")))
                .expect("pareto plot");
            let texts = plot::texts(&svg);
            for e in r.entries.iter().filter(|e| e.task == task) {
                assert_eq!(
                    texts.contains(&display(&e.method).as_str()),
                    e.ec.is_some(),
                    "{task}/{}: {texts:?}",
                    e.method
                );
            }
            assert!(texts.contains(&"Pareto front"), "{texts:?}");
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}
