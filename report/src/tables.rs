//! The paper's results tables as text: Table II (SR, EC and AR of every method) and
//! Table III (the SDP / SDPPO / L-SDPPO ablation), each as Markdown (methods as rows, tasks
//! and their average as columns) and as CSV (one row per task and method).
//!
//! What it is for: formatting [`Entry`] rows. What it is not for: reading run folders
//! (see [`crate::runs`]) or writing files (see [`crate::folder`]).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::runs::{ABLATION, Entry, display, methods_of, tasks_of};
use crate::stats::{ZTest, one_sided_two_proportion, successes};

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
    let mut s = String::from(
        "task,method,episodes,sr,sr_ci_lo,sr_ci_hi,ec_uj,ar,ec_paper_uj,ec_paper_all_steps_uj\n",
    );
    for e in entries.iter().filter(|e| methods.contains(&e.method)) {
        let _ = writeln!(
            s,
            "{},{},{},{:.4},{:.4},{:.4},{},{:.3},{},{}",
            e.task,
            display(&e.method),
            e.episodes,
            e.sr,
            e.ci[0],
            e.ci[1],
            e.ec.map_or(String::new(), |x| format!("{x:.4}")),
            e.ar,
            e.ec_paper.map_or(String::new(), |x| format!("{x:.3}")),
            e.ec_paper_all_steps
                .map_or(String::new(), |x| format!("{x:.3}")),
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

/// One results table in both forms.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Table {
    /// Markdown: a title and one sub-table per quantity.
    pub markdown: String,
    /// CSV: a header and one row per (task, method).
    pub csv: String,
}

/// Table II (every method): Markdown and CSV.
pub fn table2(entries: &[Entry]) -> Table {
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
            "EC at the paper's widths (µJ per chunk, seeded random weights, 45 nm; executed)",
            &tasks,
            &methods,
            &map,
            &|e| opt(e.ec_paper, 1),
            &|r| opt(average(r, |e| e.ec_paper), 1),
        );
        md += &md_grid(
            "EC at the paper's widths, paper accounting (every layer at every denoising step)",
            &tasks,
            &methods,
            &map,
            &|e| opt(e.ec_paper_all_steps, 1),
            &|r| opt(average(r, |e| e.ec_paper_all_steps), 1),
        );
    }
    Table {
        markdown: md,
        csv: csv(entries, &methods),
    }
}

/// Table III (SDP, SDPPO, L-SDPPO): Markdown and CSV.
pub fn table3(entries: &[Entry]) -> Table {
    let (tasks, map) = (tasks_of(entries), lookup(entries));
    let methods = methods_of(entries, Some(&ABLATION));
    let mut md = String::from(
        "### Table III — ablation: success rate (Wilson 95 % interval) and energy per chunk\n\n",
    );
    md += &sr_and_ec(&tasks, &methods, &map);
    Table {
        markdown: md,
        csv: csv(entries, &methods),
    }
}

/// The comparisons of the significance table, (new, base): each fine-tuned policy against
/// the pretrained one it started from, L-SDPPO against SDPPO (does SDLI add to DPPO) and
/// against DPPO (the paper's Table II claim).
pub const COMPARISONS: [(&str, &str); 16] = [
    ("sdppo", "sdp"),
    ("l-sdppo", "sdp"),
    ("sdppo-best", "sdp"),
    ("l-sdppo-best", "sdp"),
    ("sdppo-sel", "sdp"),
    ("l-sdppo-sel", "sdp"),
    ("sdppo-ema", "sdp"),
    ("l-sdppo-ema", "sdp"),
    ("sdppo-ema-best", "sdp"),
    ("l-sdppo-ema-best", "sdp"),
    ("sdppo-ema-sel", "sdp"),
    ("l-sdppo-ema-sel", "sdp"),
    ("l-sdppo", "sdppo"),
    ("l-sdppo-ema", "l-sdppo"),
    ("dppo", "dp"),
    ("l-sdppo", "dppo"),
];

/// One row of the significance table: a comparison on one task, or pooled over the tasks
/// that have both methods (`task` = "pooled").
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Task name, or "pooled".
    pub task: String,
    /// Method folder of the policy claimed better.
    pub new: String,
    /// Method folder of the policy it is compared with.
    pub base: String,
    /// (successes, episodes) of `new`.
    pub new_counts: (u64, u64),
    /// (successes, episodes) of `base`.
    pub base_counts: (u64, u64),
    /// The test; `None` where it is undefined (both all successes or all failures).
    pub test: Option<ZTest>,
}

/// Every comparison of [`COMPARISONS`] that the entries allow, per task in task order and
/// pooled over the tasks (when more than one task has both methods).
pub fn comparisons(entries: &[Entry]) -> Vec<Comparison> {
    let (tasks, map) = (tasks_of(entries), lookup(entries));
    let counts = |e: &Entry| (successes(e.sr, e.episodes), e.episodes);
    let row = |task: &str, new: &str, base: &str, n: (u64, u64), b: (u64, u64)| Comparison {
        task: task.to_string(),
        new: new.to_string(),
        base: base.to_string(),
        new_counts: n,
        base_counts: b,
        test: one_sided_two_proportion(b.0, b.1, n.0, n.1),
    };
    let mut rows = Vec::new();
    for (new, base) in COMPARISONS {
        let (mut pooled_n, mut pooled_b, mut tasks_both) = ((0, 0), (0, 0), 0);
        for t in &tasks {
            let (Some(en), Some(eb)) = (map.get(&(t.as_str(), new)), map.get(&(t.as_str(), base)))
            else {
                continue;
            };
            let (n, b) = (counts(en), counts(eb));
            (pooled_n.0, pooled_n.1) = (pooled_n.0 + n.0, pooled_n.1 + n.1);
            (pooled_b.0, pooled_b.1) = (pooled_b.0 + b.0, pooled_b.1 + b.1);
            tasks_both += 1;
            rows.push(row(t, new, base, n, b));
        }
        if tasks_both > 1 {
            rows.push(row("pooled", new, base, pooled_n, pooled_b));
        }
    }
    rows
}

fn p_cell(p: f64) -> String {
    if p >= 0.001 {
        format!("{p:.3}")
    } else {
        format!("{p:.1e}")
    }
}

/// The significance table: Markdown and CSV, one row per [`comparisons`] row.
pub fn significance(entries: &[Entry]) -> Table {
    let rows = comparisons(entries);
    let mut md = String::from(
        "### Significance — one-sided two-proportion z-test (pooled variance) of \"the first \
         policy succeeds more often than the second\"; no correction for multiple comparisons\n\n",
    );
    let mut csv = String::from("task,new,base,k_new,n_new,k_base,n_base,delta_sr,z,p\n");
    if rows.is_empty() {
        md += "No task has both methods of any comparison.\n\n";
    } else {
        md += "| Task | Comparison | Successes | Δ SR | z | p |\n|---|---|---|---|---|---|\n";
    }
    for r in &rows {
        let ((kn, nn), (kb, nb)) = (r.new_counts, r.base_counts);
        let delta = kn as f64 / nn as f64 - kb as f64 / nb as f64;
        let (z, p) = r.test.map_or(("—".into(), "—".into()), |t| {
            (format!("{:.2}", t.z), p_cell(t.p))
        });
        let _ = writeln!(
            md,
            "| {} | {} > {} | {kn}/{nn} vs {kb}/{nb} | {delta:+.2} | {z} | {p} |",
            r.task,
            display(&r.new),
            display(&r.base)
        );
        let (zc, pc) = r.test.map_or((String::new(), String::new()), |t| {
            (format!("{:.4}", t.z), format!("{:.6}", t.p))
        });
        let _ = writeln!(
            csv,
            "{},{},{},{kn},{nn},{kb},{nb},{delta:.4},{zc},{pc}",
            r.task,
            display(&r.new),
            display(&r.base)
        );
    }
    md.push('\n');
    Table { markdown: md, csv }
}

/// Training seeds side by side: one column per run folder (`sets`: a label and its
/// entries, each folder a fine-tuning run of another training seed on the same test
/// episodes), per task and method the success with its 95 % interval and the one-sided p
/// against the same folder's first base of [`COMPARISONS`] (SDP for the SDP family, DP for
/// DPPO), and the mean success over the folders that have the method. The episodes are
/// not pooled: the seeds are different policies, and a pooled test would hide the spread
/// between them.
pub fn seeds_table(sets: &[(String, Vec<Entry>)]) -> Table {
    let all: Vec<Entry> = sets.iter().flat_map(|(_, e)| e.iter().cloned()).collect();
    let maps: Vec<Lookup<'_>> = sets.iter().map(|(_, e)| lookup(e)).collect();
    let base_of = |m: &str| COMPARISONS.iter().find(|(n, _)| *n == m).map(|(_, b)| *b);
    let mut md = String::from(
        "### Training seeds — one column per run folder; success [95 % interval] (one-sided \
         two-proportion p against the same folder's SDP, or DP for DPPO), and the mean over \
         the folders\n\n| Task | Method |",
    );
    let mut csv = String::from("task,method,folder,k,n,sr,p_vs_base\n");
    for (label, _) in sets {
        let _ = write!(md, " {label} |");
    }
    md += " mean |\n|---|---|";
    md += &"---|".repeat(sets.len() + 1);
    md.push('\n');
    for task in tasks_of(&all) {
        for m in methods_of(&all, None) {
            let cells: Vec<Option<(String, f64)>> = sets
                .iter()
                .zip(&maps)
                .map(|((label, _), map)| {
                    let e = map.get(&(task.as_str(), m.as_str()))?;
                    let k = successes(e.sr, e.episodes);
                    let p = base_of(&m)
                        .and_then(|b| map.get(&(task.as_str(), b)))
                        .and_then(|b| {
                            one_sided_two_proportion(
                                successes(b.sr, b.episodes),
                                b.episodes,
                                k,
                                e.episodes,
                            )
                        })
                        .map(|t| t.p);
                    let _ = writeln!(
                        csv,
                        "{task},{},{label},{k},{},{:.4},{}",
                        display(&m),
                        e.episodes,
                        e.sr,
                        p.map_or(String::new(), |p| format!("{p:.6}"))
                    );
                    let p = p.map_or(String::new(), |p| format!(" (p {})", p_cell(p)));
                    Some((
                        format!("{:.3} [{:.3}, {:.3}]{p}", e.sr, e.ci[0], e.ci[1]),
                        e.sr,
                    ))
                })
                .collect();
            let have: Vec<f64> = cells.iter().flatten().map(|c| c.1).collect();
            if have.is_empty() {
                continue;
            }
            let _ = write!(md, "| {task} | {} |", display(&m));
            for c in &cells {
                let _ = write!(md, " {} |", c.as_ref().map_or("—", |c| c.0.as_str()));
            }
            let mean = have.iter().sum::<f64>() / have.len() as f64;
            let _ = writeln!(md, " {mean:.3} ({} of {}) |", have.len(), sets.len());
        }
    }
    md.push('\n');
    Table { markdown: md, csv }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::collect;
    use std::path::{Path, PathBuf};

    fn fixture() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/report-runs")
    }

    #[test]
    fn seeds_sit_side_by_side_with_their_own_tests() {
        let entry = |task: &str, method: &str, sr: f64| Entry {
            task: task.into(),
            method: method.into(),
            episodes: 200,
            sr,
            ci: [sr - 0.05, sr + 0.05],
            ec: None,
            ar: 0.0,
            ec_paper: None,
            ec_paper_all_steps: None,
        };
        let a = vec![entry("cap", "sdp", 0.665), entry("cap", "sdppo", 0.745)];
        let b = vec![entry("cap", "sdp", 0.665), entry("cap", "sdppo", 0.665)];
        let t = seeds_table(&[("seed 0".into(), a), ("seed 1".into(), b)]);
        // 133/200 vs 149/200: p = 0.040 (the cap row of docs/RESULTS.md); equal counts: 0.5.
        assert!(t.markdown.contains("| cap | SDPPO | 0.745 [0.695, 0.795] (p 0.040) | 0.665 [0.615, 0.715] (p 0.500) | 0.705 (2 of 2) |"), "{}", t.markdown);
        assert!(t.markdown.contains(
            "| cap | SDP | 0.665 [0.615, 0.715] | 0.665 [0.615, 0.715] | 0.665 (2 of 2) |"
        ));
        assert!(
            t.csv.contains("cap,SDPPO,seed 1,133,200,0.6650,0.500000"),
            "{}",
            t.csv
        );
    }

    #[test]
    fn the_fixture_gives_the_expected_tables() {
        let entries = collect(&fixture()).expect("fixture reads");
        assert_eq!(entries.len(), 7);
        let Table {
            markdown: md3,
            csv: csv3,
        } = table3(&entries);
        let Table {
            markdown: md2,
            csv: csv2,
        } = table2(&entries);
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
        let md3 = table3(&entries).markdown;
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
        let md2 = table2(&entries).markdown;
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
    fn significance_rows_follow_the_fixture_counts() {
        let entries = collect(&fixture()).expect("fixture reads");
        let rows = comparisons(&entries);
        // The fixture: stow SDP 49/100, SDPPO 61/100; hatch SDP 100/100, SDPPO 98/100,
        // L-SDPPO 100/100. Python's math.erfc gives p = 0.04404 for stow.
        let stow = rows
            .iter()
            .find(|r| r.task == "stow" && r.new == "sdppo" && r.base == "sdp")
            .expect("stow row");
        assert_eq!((stow.new_counts, stow.base_counts), ((61, 100), (49, 100)));
        let p = stow.test.expect("defined").p;
        assert!((p - 0.044_040_755_831_095_18).abs() < 1e-9, "{p}");
        let hatch_l = rows
            .iter()
            .find(|r| r.task == "hatch" && r.new == "l-sdppo" && r.base == "sdp")
            .expect("hatch L-SDPPO row");
        assert_eq!(
            hatch_l.test, None,
            "100/100 against 100/100 has no variation"
        );
        let pooled = rows
            .iter()
            .find(|r| r.task == "pooled" && r.new == "sdppo")
            .expect("pooled row");
        assert_eq!(
            (pooled.new_counts, pooled.base_counts),
            ((159, 200), (149, 200))
        );
        // L-SDPPO ran on hatch only: no pooled row, and no DPPO rows at all.
        assert!(
            !rows
                .iter()
                .any(|r| r.task == "pooled" && r.new == "l-sdppo")
        );
        assert!(!rows.iter().any(|r| r.new == "dppo" || r.base == "dppo"));
        let md = significance(&entries).markdown;
        assert!(
            md.contains("| stow | SDPPO > SDP | 61/100 vs 49/100 | +0.12 | 1.71 | 0.044 |"),
            "{md}"
        );
        assert!(
            md.contains("| hatch | L-SDPPO > SDP | 100/100 vs 100/100 | +0.00 | — | — |"),
            "{md}"
        );
    }
}
