//! Energy budgets of `lsdppo energy`: `--budget-uj X [--preset p]`, `--budget-acs N` and
//! `--budget-macs N` compare one chunk's executed counts with limits and make the command
//! fail with the measured and allowed figures side by side, so a build whose kernels do
//! more work than a committed budget allows fails CI. Not for measuring (that is
//! `infer_cmds::energy_report`).

use anyhow::{Result, bail};
use infer_core::EnergyModel;
use serde_json::{Value, json};

/// The limits given on the command line.
#[derive(Debug, Clone, Default)]
pub struct Limits {
    /// µJ per chunk under `preset`, executed accounting.
    pub uj: Option<f64>,
    /// Energy preset that prices `uj`.
    pub preset: String,
    /// Accumulates per chunk.
    pub acs: Option<u64>,
    /// Multiply-accumulates per chunk.
    pub macs: Option<u64>,
}

/// One compared figure: what the chunk executed and what the budget allows.
#[derive(Debug, Clone, PartialEq)]
struct Line {
    what: &'static str,
    measured: f64,
    allowed: f64,
}

/// The outcome of comparing a report with the limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    preset: String,
    lines: Vec<Line>,
}

impl Limits {
    /// Whether any limit was given.
    pub fn any(&self) -> bool {
        self.uj.is_some() || self.acs.is_some() || self.macs.is_some()
    }

    /// Checks the limits themselves: a finite, non-negative µJ budget and a known preset.
    pub fn validate(&self) -> Result<()> {
        if let Some(uj) = self.uj
            && !(uj.is_finite() && uj >= 0.0)
        {
            bail!("--budget-uj must be a finite number ≥ 0 (got {uj})");
        }
        if !EnergyModel::PRESETS.iter().any(|p| p.name == self.preset) {
            let names: Vec<&str> = EnergyModel::PRESETS.iter().map(|p| p.name).collect();
            bail!(
                "unknown energy preset {:?} (known: {})",
                self.preset,
                names.join(", ")
            );
        }
        Ok(())
    }

    /// Compares the executed figures of an `lsdppo energy` JSON object with the limits
    /// (checked beforehand with [`Limits::validate`]).
    pub fn check(&self, report: &Value) -> Result<Verdict> {
        let number = |v: &Value, what: &str| {
            v.as_f64()
                .ok_or_else(|| anyhow::anyhow!("the energy report has no number for {what}"))
        };
        let mut lines = Vec::new();
        if let Some(uj) = self.uj {
            let measured = number(&report["energy_uj"][&self.preset], "energy_uj")?;
            lines.push(Line {
                what: "µJ per chunk",
                measured,
                allowed: uj,
            });
        }
        for (limit, key, what) in [
            (self.acs, "acs", "ACs per chunk"),
            (self.macs, "macs", "MACs per chunk"),
        ] {
            if let Some(n) = limit {
                lines.push(Line {
                    what,
                    measured: number(&report[key], key)?,
                    allowed: n as f64,
                });
            }
        }
        Ok(Verdict {
            preset: self.preset.clone(),
            lines,
        })
    }
}

impl Verdict {
    /// Whether every figure is within its budget.
    pub fn within(&self) -> bool {
        self.lines.iter().all(|l| l.measured <= l.allowed)
    }

    /// The figures as text, one line each, the exceeded ones marked.
    pub fn text(&self) -> String {
        let mut s = format!("budget (executed accounting, preset {}):\n", self.preset);
        for l in &self.lines {
            let mark = if l.measured <= l.allowed {
                "ok"
            } else {
                "EXCEEDED"
            };
            s += &format!(
                "  {:<15} measured {:>14} budget {:>14}  {mark}\n",
                l.what,
                fmt(l.measured),
                fmt(l.allowed)
            );
        }
        s
    }

    /// The `"budget"` object of the JSON line.
    pub fn json(&self) -> Value {
        let lines: Vec<Value> = self
            .lines
            .iter()
            .map(|l| json!({"what": l.what, "measured": l.measured, "budget": l.allowed}))
            .collect();
        json!({"preset": self.preset, "within": self.within(), "lines": lines})
    }

    /// The error of a failed check: every exceeded figure, measured against allowed.
    pub fn failure(&self) -> String {
        let over: Vec<String> = self
            .lines
            .iter()
            .filter(|l| l.measured > l.allowed)
            .map(|l| {
                format!(
                    "{} {} > budget {} ({:+.2} %)",
                    l.what,
                    fmt(l.measured),
                    fmt(l.allowed),
                    100.0 * (l.measured / l.allowed.max(f64::MIN_POSITIVE) - 1.0)
                )
            })
            .collect();
        format!(
            "energy budget exceeded (executed accounting, preset {}): {}",
            self.preset,
            over.join("; ")
        )
    }
}

/// Integers without a fraction, energies with three decimals.
fn fmt(v: f64) -> String {
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> Value {
        json!({"macs": 5040, "acs": 13794, "energy_uj": {"fp32_45nm": 0.25}})
    }

    fn limits(uj: Option<f64>, acs: Option<u64>, macs: Option<u64>) -> Limits {
        Limits {
            uj,
            preset: "fp32_45nm".into(),
            acs,
            macs,
        }
    }

    #[test]
    fn a_chunk_within_its_budget_passes_and_one_over_fails_naming_the_figure() {
        let ok = limits(Some(0.25), Some(13794), Some(5040))
            .check(&report())
            .expect("check");
        assert!(ok.within(), "{}", ok.text());
        let over = limits(Some(0.2), Some(13794), Some(5000))
            .check(&report())
            .expect("check");
        assert!(!over.within());
        let msg = over.failure();
        assert!(msg.contains("µJ per chunk 0.250 > budget 0.200"), "{msg}");
        assert!(msg.contains("MACs per chunk 5040 > budget 5000"), "{msg}");
        assert!(!msg.contains("ACs per chunk 13794"), "{msg}");
        assert_eq!(over.json()["within"], json!(false));
    }

    #[test]
    fn bad_limits_are_refused_by_name() {
        let mut l = limits(Some(f64::NAN), None, None);
        assert!(
            l.validate()
                .unwrap_err()
                .to_string()
                .contains("--budget-uj")
        );
        l.uj = Some(1.0);
        l.preset = "tpu".into();
        let e = l.validate().unwrap_err().to_string();
        assert!(
            e.contains("unknown energy preset") && e.contains("fp32_45nm"),
            "{e}"
        );
    }
}
