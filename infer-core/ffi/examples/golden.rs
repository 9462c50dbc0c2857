//! The golden and budget tool of the C and Cortex-M checks (see `docs/EMBEDDING.md`):
//! writes a config's blob, the C reference header of its bits and counts, or the budget
//! table of the flight configs. Not a general blob exporter (trainers use `train::export`).
//!
//! ```text
//! cargo run -p infer-core-ffi --example golden -- blob NAME OUT.bin
//! cargo run -p infer-core-ffi --example golden -- header NAME OUT.h
//! cargo run -p infer-core-ffi --release --example golden -- budgets
//! ```
//! NAME is `golden` (the committed blob's spec) or a budget config (`cpu-i16`, ...).

use std::process::ExitCode;

use infer_core::{I16F16, Model, ModelSpec};
use lsdppo::golden;

fn main() -> ExitCode {
    match run(&std::env::args().skip(1).collect::<Vec<_>>()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("golden: {e}");
            ExitCode::FAILURE
        }
    }
}

fn spec_of(name: &str) -> Result<ModelSpec, String> {
    golden::config(name).ok_or_else(|| format!("unknown config {name:?}"))
}

fn run(args: &[String]) -> Result<(), String> {
    let strs: Vec<&str> = args.iter().map(String::as_str).collect();
    match strs.as_slice() {
        ["blob", name, out] => {
            let bytes = golden::blob(&spec_of(name)?).map_err(|e| e.to_string())?;
            std::fs::write(out, &bytes).map_err(|e| format!("{out}: {e}"))
        }
        ["header", name, out] => {
            let h = golden::reference_header(name, &spec_of(name)?)?;
            std::fs::write(out, h).map_err(|e| format!("{out}: {e}"))
        }
        ["budgets"] => budgets(),
        _ => Err("usage: golden blob NAME OUT | header NAME OUT | budgets".into()),
    }
}

/// Upper bound of the ACs of one chunk: every synaptic layer call sees the largest spike
/// count (M + 1) on every input.
fn ac_bound(spec: &ModelSpec) -> u64 {
    let per_call: u64 = (0..spec.layer_count())
        .map(|l| spec.layer(l))
        .filter(|g| g.synaptic)
        .map(|g| (g.fan_in * g.fan_out) as u64 * (u64::from(spec.blocks) + 1))
        .sum();
    // The SNN decoder adds each output row's weight once per unit of the summed spike
    // count, at most T · (M + 1) per input and step.
    let decoder = match spec.kind {
        infer_core::ModelKind::Snn => {
            let g = spec.layer(spec.layer_count() - 1);
            (g.fan_in * g.fan_out) as u64 * (u64::from(spec.blocks) + 1)
        }
        infer_core::ModelKind::Ann => 0,
    };
    (per_call + decoder) * u64::from(spec.k_steps) * u64::from(spec.snn_t)
}

fn budgets() -> Result<(), String> {
    println!(
        "| config | blob bytes | workspace bytes | MACs per chunk | ACs per chunk (synthetic weights) | AC bound |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for c in golden::budget_configs() {
        let bytes = golden::blob(&c.spec).map_err(|e| e.to_string())?;
        let model = Model::from_bytes(&bytes).map_err(|e| e.to_string())?;
        let obs: Vec<I16F16> = golden::observation(c.spec.obs_dim as usize);
        let r = golden::run::<I16F16>(&model, &obs).map_err(|e| e.to_string())?;
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            c.name,
            bytes.len(),
            model.workspace_size().bytes(),
            r.counts.macs(),
            r.counts.acs(),
            ac_bound(&c.spec)
        );
    }
    Ok(())
}
