//! `lsdppo crosscheck`: runs infer-core's f32 and fixed-point paths on the same inputs of a
//! blob (or of a seeded synthetic model of a named shape) and reports their spike
//! agreement per LIF layer, the executed ACs of each path, the first diverging spike and
//! the action errors. A thin command over `train::crosscheck`, which holds the comparison;
//! not for energy (`lsdppo energy`) or timing (`lsdppo bench infer`).

use std::fmt::Write as _;

use anyhow::{Context, Result, bail};
use clap::Args;
use infer_core::NoiseMode;
use train::crosscheck::{CallDump, Options, Reference, Report, crosscheck_against};

use crate::infer_cmds::ModelSource;

/// Arguments of `lsdppo crosscheck`.
#[derive(Debug, Args)]
pub struct CrosscheckArgs {
    /// The model: a blob file (exported with f32 weights, the default) or a synthetic one.
    #[command(flatten)]
    pub source: ModelSource,
    /// Action chunks to run (chunk c uses observation and sampler seed `seed + c`).
    #[arg(long, default_value_t = 200)]
    pub chunks: usize,
    /// Seed of the synthetic weights and base seed of the observations and the sampler.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sample with DDPM noise instead of the mean path.
    #[arg(long)]
    pub ddpm: bool,
    /// Put the f32 path's weights on the quantized weights' grid first (q · 2^−frac), so
    /// that the comparison measures the fixed-point arithmetic alone, without the weight
    /// rounding (a diagnostic; the model file is not changed).
    #[arg(long)]
    pub f32_on_weight_grid: bool,
    /// Re-quantize the model's f32 weights to these bits first (8, 16, or 32: two i16
    /// planes) instead of its own; the file is not changed.
    #[arg(long, value_parser = crate::train_cmds::parse_bits)]
    pub weight_bits: Option<u8>,
    /// Also hold infer-core's f32 path against the trainer's f32 forward on the weights of
    /// this safetensors file (the sidecar `lsdppo export` wrote beside the blob; it must
    /// describe the model file exactly). Reported under "f32_reference": spike parity on
    /// the teacher-forced calls and how far the two f32 chains drift apart.
    #[arg(
        long,
        value_name = "FILE.safetensors",
        requires = "model",
        conflicts_with = "f32_on_weight_grid"
    )]
    pub reference: Option<std::path::PathBuf>,
    /// Write every teacher-forced call (observations, x^t, both paths' spikes) to this
    /// safetensors file, for `python -m lsdppo_ref.spikes` to recompute in PyTorch (f32
    /// and f64). Written through a temporary file; an existing file is replaced only
    /// when the new one is complete.
    #[arg(long, value_name = "FILE.safetensors")]
    pub dump_calls: Option<std::path::PathBuf>,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// The table `lsdppo crosscheck` prints for people.
pub fn render(r: &Report) -> Result<String> {
    let mut t = String::new();
    writeln!(
        t,
        "{} chunks, {} denoiser calls; spikes: the fixed path fed the f32 path's x^t at every call; ACs: free-running chains",
        r.chunks, r.calls
    )?;
    writeln!(
        t,
        "{:<14} {:>12} {:>12} {:>10} {:>14} {:>14}",
        "LIF layer", "spikes f32", "spikes fixed", "agreement", "ACs f32", "ACs fixed"
    )?;
    for l in &r.layers {
        writeln!(
            t,
            "{:<14} {:>12} {:>12} {:>9.5}% {:>14} {:>14}",
            l.name,
            l.spikes_f32,
            l.spikes_fixed,
            100.0 * l.agreement,
            l.acs_f32,
            l.acs_fixed
        )?;
    }
    let pct = 100.0 * r.calls_with_spike_mismatch as f64 / r.calls.max(1) as f64;
    writeln!(
        t,
        "calls with a spike mismatch: {} of {} ({pct:.2}%)",
        r.calls_with_spike_mismatch, r.calls
    )?;
    match r.first_divergence {
        Some(d) => writeln!(
            t,
            "first divergence: step {}, τ {}, layer {}, neuron {}",
            d.step, d.tau, d.layer, d.neuron
        )?,
        None => writeln!(t, "first divergence: none (every spike agreed)")?,
    }
    writeln!(
        t,
        "executed ACs: f32 {}, fixed {}; action error (free-running chains, raw units): mean {:.6}, max {:.6}",
        r.acs_f32, r.acs_fixed, r.action_err_mean, r.action_err_max
    )?;
    if let Some(f) = &r.f32_reference {
        writeln!(
            t,
            "infer-core f32 against the {} f32 forward (same weights, same teacher-forced calls):",
            f.source
        )?;
        for l in &f.layers {
            writeln!(
                t,
                "  {:<14} spikes {:>12}, agreement {:>9.5}%",
                l.name,
                l.spikes_reference,
                100.0 * l.agreement
            )?;
        }
        let pct = 100.0 * f.calls_with_spike_mismatch as f64 / r.calls.max(1) as f64;
        writeln!(
            t,
            "  calls with a spike mismatch: {} of {} ({pct:.2}%); max |Δε̂| {:.3e}; action error (free-running): mean {:.6}, max {:.6}",
            f.calls_with_spike_mismatch,
            r.calls,
            f.eps_err_max,
            f.action_err_mean,
            f.action_err_max
        )?;
    }
    Ok(t)
}

/// Runs the cross-check the arguments describe.
pub fn crosscheck_report(args: &CrosscheckArgs) -> Result<Report> {
    let mut blob = args.source.blob(args.seed)?;
    // The model as given, before any re-quantization: what `--reference` must describe.
    let given = args.reference.as_ref().map(|_| blob.clone());
    if args.weight_bits.is_some() {
        args.source.parse(&blob)?;
        blob = train::variant::blob_variant(&blob, args.weight_bits, None)
            .map_err(|e| anyhow::anyhow!("--weight-bits: {e}"))?;
    }
    if args.f32_on_weight_grid {
        // Validate first, so a bad file gets the parser's error naming it.
        args.source.parse(&blob)?;
        infer_core::snap_f32_to_weight_grid(&mut blob)
            .map_err(|e| anyhow::anyhow!("--f32-on-weight-grid: {e}"))?;
    }
    let model = args.source.parse(&blob)?;
    let imported = match (&args.reference, &given) {
        (Some(path), Some(given)) => {
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            let imp = train::import::read_safetensors(&bytes)
                .with_context(|| format!("{}", path.display()))?;
            let rebuilt = imp
                .blob(imp.options)
                .with_context(|| format!("{}", path.display()))?;
            if rebuilt != *given {
                bail!(
                    "{} does not describe the model blob: the blob it makes differs (export both from the same checkpoint with the same options; a fine-tuned blob's second weight set is not in a safetensors file)",
                    path.display()
                );
            }
            Some(imp)
        }
        _ => None,
    };
    let reference = imported.as_ref().map(|imp| Reference {
        net: &imp.net,
        params: &imp.params,
        norm: &imp.norm,
    });
    let opts = Options {
        chunks: args.chunks,
        seed: args.seed,
        noise: if args.ddpm {
            NoiseMode::Ddpm
        } else {
            NoiseMode::MeanPath
        },
    };
    let mut dump = args.dump_calls.as_ref().map(|_| CallDump::default());
    let report = crosscheck_against(&model, opts, reference, dump.as_mut())?;
    if let (Some(path), Some(d)) = (&args.dump_calls, &dump) {
        let bytes = d.to_safetensors()?;
        train::export::write_atomic(path, &bytes)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(report)
}

/// `lsdppo crosscheck`.
pub fn run(args: &CrosscheckArgs) -> Result<()> {
    let report = crosscheck_report(args)?;
    print!("{}", render(&report)?);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::infer_cmds::{Kind, Preset};

    #[test]
    fn on_the_weight_grid_the_paths_agree_more_closely() {
        let args = |snap| CrosscheckArgs {
            source: ModelSource {
                model: None,
                random: Some(Preset::Cpu),
                obs_dim: 9,
                kind: Kind::Snn,
            },
            chunks: 3,
            seed: 4,
            ddpm: false,
            f32_on_weight_grid: snap,
            reference: None,
            dump_calls: None,
            weight_bits: None,
            json: false,
        };
        let plain = crosscheck_report(&args(false)).expect("crosscheck");
        let snapped = crosscheck_report(&args(true)).expect("crosscheck on the grid");
        assert!(snapped.calls_with_spike_mismatch <= plain.calls_with_spike_mismatch);
        assert!(
            snapped.action_err_mean < plain.action_err_mean,
            "{} vs {}",
            snapped.action_err_mean,
            plain.action_err_mean
        );
    }

    #[test]
    fn random_cpu_model_reports_every_lif_layer() {
        let args = CrosscheckArgs {
            source: ModelSource {
                model: None,
                random: Some(Preset::Cpu),
                obs_dim: 9,
                kind: Kind::Snn,
            },
            chunks: 2,
            seed: 4,
            ddpm: false,
            f32_on_weight_grid: false,
            reference: None,
            dump_calls: None,
            weight_bits: None,
            json: true,
        };
        let r = crosscheck_report(&args).expect("crosscheck");
        assert_eq!((r.chunks, r.calls), (2, 40));
        // CPU preset: the encoding LIF and two blocks of two layers.
        assert_eq!(r.layers.len(), 5);
        let text = render(&r).expect("render");
        assert!(text.contains("block1.fc2") && text.contains("first divergence"));
    }
}
