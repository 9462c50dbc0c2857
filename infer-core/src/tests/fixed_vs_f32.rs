//! The fixed path against the f32 path: action error (in normalised units) and per-layer
//! spike-count difference over random models and seeds, for i8, i16 and two-plane (32-bit)
//! weights, with and
//! without SDLI, on the DDPM sampler and the mean path, each against a stated bound with
//! the reasoning behind it. Not for the f32 path's own correctness (see `reference`).

use std::vec::Vec;

use super::fixtures::{blob_of, obs_of, run, small_spec, to_fixed};
use crate::synthetic::SyntheticSource;
use crate::*;

/// Largest action difference (in normalised units, i.e. relative to the half-range of
/// each action dimension) and worst per-layer relative spike-count difference between the
/// fixed and the f32 path, over `models` random models and 4 seeds each.
fn fixed_vs_f32(weight_bits: u8, sdli: bool, models: u64, noise: NoiseMode) -> (f64, f64, f64) {
    let mut worst_action = 0.0f64;
    let mut sum_action = 0.0f64;
    let mut n_action = 0usize;
    let mut worst_spikes = 0.0f64;
    for m in 0..models {
        let mut spec = small_spec(sdli);
        spec.hidden = 64;
        spec.cond_hidden = 32;
        spec.k_steps = 20;
        spec.weight_bits = weight_bits;
        let src = SyntheticSource::new(spec, 1000 + m);
        let blob = blob_of(&spec, &src);
        let model = Model::from_bytes(&blob).expect("valid");
        for seed in 0..4 {
            let obs = obs_of(&spec, seed * 31 + m);
            // Feed both paths the same (already representable) observation.
            let fo = to_fixed(&obs);
            let obs_q: Vec<f32> = fo.iter().map(|v| v.to_num::<f32>()).collect();
            let a = run::<f32>(&model, &obs_q, seed, noise);
            let b = run::<I16F16>(&model, &fo, seed, noise);
            for (i, (x, y)) in a.out.iter().zip(&b.out).enumerate() {
                let j = i % spec.action_dim as usize;
                let half =
                    f64::from(src.get(SourceTensor::ActMax, j) - src.get(SourceTensor::ActMin, j))
                        / 2.0;
                let e = (f64::from(*x) - y.to_num::<f64>()).abs() / half;
                worst_action = worst_action.max(e);
                sum_action += e;
                n_action += 1;
            }
            for l in 0..spec.layer_count() {
                let (p, q) = (
                    a.counts.layers[l].spikes_out as f64,
                    b.counts.layers[l].spikes_out as f64,
                );
                if p + q > 0.0 {
                    worst_spikes = worst_spikes.max((p - q).abs() / p.max(q));
                }
            }
        }
    }
    (worst_action, sum_action / n_action as f64, worst_spikes)
}

/// Stated bounds of the fixed path against the f32 path (action error in normalised
/// units; spike difference relative, per layer), measured on 6 random models × 4 seeds at
/// hidden 64, K = 20 (worst / mean / spikes; format 2, Q8.24 values and per-row weight
/// scales):
///
/// | weights | sampler | worst | mean | spikes |
/// |---|---|---|---|---|
/// | i16 | DDPM | 0.020 (SDLI 0.111) | 0.0003 (0.0027) | 0.007 (0.008) |
/// | i16 | mean path | 0.26 (0.018) | 0.0036 (0.0003) | 0.023 (0.004) |
/// | i8 | DDPM | 0.28 (0.37) | 0.036 (0.036) | 0.029 (0.046) |
/// | i8 | mean path | 1.81 (1.25) | 0.112 (0.102) | 0.099 (0.109) |
/// | 32 (two i16 planes) | DDPM | 2.1e-5 (2.2e-5) | 5.4e-6 (5.5e-6) | 0 (0) |
/// | 32 (two i16 planes) | mean path | 1.7e-5 (1.9e-5) | 5.4e-6 (5.0e-6) | 0 (0) |
///
/// (The 32-bit rows are format 3's, 2026-12-24: at 31 significant bits per row no spike
/// count differs in these 24 chunks and what is left is the Q16.16 rounding of the
/// actions at the API, 1.5·10⁻⁵ raw.)
///
/// (Format 1, Q16.16 values and table-driven Mish, measured 2026-12-13: i16 DDPM 0.038
/// (0.043) / 0.0013 (0.0032) / 0.009 (0.022); i16 mean path 0.26 (0.25) / 0.0037 (0.0078)
/// / 0.023 (0.024). The i16 DDPM SDLI worst case rose from 0.043 to 0.111 on one chunk
/// of one model while the means fell; its bound rose with it, and only for SDLI.)
///
/// Why they are what they are: weights carry a relative rounding error of up to
/// 2^−(frac+1) of their row (≈ 1.5e-5 for i16, ≈ 4e-3 for i8); activations 2^−25, Mish
/// and the sigmoid about one unit of the last place. With weights both paths hold
/// exactly, no spike differs (train's crosscheck tests), so the weights' rounding is what
/// remains. It is tiny except where a membrane sits within it of the threshold: that
/// neuron's spike flips, and an untrained random network passes the flip on. The DDPM noise re-randomises the chain each step, so differences stay local;
/// the deterministic mean path of a random network has near-ties between modes, so a rare
/// chunk ends in another mode (the worst case), while the mean stays small. The
/// assertions use the measured values with a margin of 1.5–2×.
struct Bound {
    mean: f64,
    worst: f64,
    spikes: f64,
}

fn bound(bits: u8, sdli: bool, noise: NoiseMode) -> Bound {
    match (bits, noise) {
        (32, _) => Bound {
            mean: 1e-5,
            worst: 4e-5,
            spikes: 0.002,
        },
        // Format 2 moved one chunk of one SDLI model (a spike flip at step 9, after which
        // the noisy chains differ) from 0.043 to 0.111; that cell alone got a wider worst
        // bound, and the one without SDLI (measured 0.020) a tighter one than format 1's
        // 0.08 for both.
        (16, NoiseMode::Ddpm) => Bound {
            mean: 0.006,
            worst: if sdli { 0.2 } else { 0.04 },
            spikes: 0.02,
        },
        (16, NoiseMode::MeanPath) => Bound {
            mean: 0.015,
            worst: 0.5,
            spikes: 0.04,
        },
        (_, NoiseMode::Ddpm) => Bound {
            mean: 0.07,
            worst: 0.6,
            spikes: 0.06,
        },
        (_, NoiseMode::MeanPath) => Bound {
            mean: 0.25,
            worst: 2.0,
            spikes: 0.2,
        },
    }
}

#[test]
fn fixed_path_agrees_with_f32_within_stated_bounds() {
    for bits in [32u8, 16, 8] {
        for sdli in [false, true] {
            for noise in [NoiseMode::Ddpm, NoiseMode::MeanPath] {
                let (worst, mean, spikes) = fixed_vs_f32(bits, sdli, 6, noise);
                let b = bound(bits, sdli, noise);
                let what = std::format!(
                    "i{bits} sdli {sdli} {noise:?}: worst {worst:.4} mean {mean:.4} spikes {spikes:.4}"
                );
                assert!(
                    mean <= b.mean && worst <= b.worst && spikes <= b.spikes,
                    "{what}"
                );
            }
        }
    }
}
