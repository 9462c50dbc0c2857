//! `lsdppo crosscheck`: runs infer-core's f32 and fixed-point paths on the same inputs of a
//! blob (or of a seeded synthetic model of a named shape) and reports their spike
//! agreement per LIF layer, the executed ACs of each path, the first diverging spike and
//! the action errors. A thin command over `train::crosscheck`, which holds the comparison;
//! not for energy (`lsdppo energy`) or timing (`lsdppo bench infer`).

use std::fmt::Write as _;

use anyhow::Result;
use clap::Args;
use infer_core::NoiseMode;
use train::crosscheck::{Options, Report, crosscheck};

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
    Ok(t)
}

/// Runs the cross-check the arguments describe.
pub fn crosscheck_report(args: &CrosscheckArgs) -> Result<Report> {
    let mut blob = args.source.blob(args.seed)?;
    if args.f32_on_weight_grid {
        // Validate first, so a bad file gets the parser's error naming it.
        args.source.parse(&blob)?;
        infer_core::snap_f32_to_weight_grid(&mut blob)
            .map_err(|e| anyhow::anyhow!("--f32-on-weight-grid: {e}"))?;
    }
    let model = args.source.parse(&blob)?;
    let opts = Options {
        chunks: args.chunks,
        seed: args.seed,
        noise: if args.ddpm {
            NoiseMode::Ddpm
        } else {
            NoiseMode::MeanPath
        },
    };
    Ok(crosscheck(&model, opts)?)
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
