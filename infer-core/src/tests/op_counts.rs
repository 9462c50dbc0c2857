//! The op counters against what ran: ACs equal the input spike counts times the fan-out
//! in every synaptic layer and the SNN decoder, MACs equal the layer shapes times the runs
//! the per-chunk caching leaves in every dense layer, the paper accounting every layer at
//! every step,
//! the per-step and per-timestep splits sum to the totals, adding counts sums every field,
//! and a network that never spikes counts no AC on either path. Not for energy figures
//! (those are a read-out of these counts, see `counts::EnergyModel`).

use super::fixtures::{blob_of, obs_of, run, small_spec, synthetic_blob, three_specs, to_fixed};
use crate::synthetic::SyntheticSource;
use crate::*;

/// The MACs one chunk executes in dense layer `l` of `spec` (one weight set): the time MLP
/// and the x/e_k columns of layer 4 at every step, the condition MLP and the e_s columns
/// once per chunk (once per SNN timestep with SDLI), the ANN body at every step.
fn executed_macs(spec: &ModelSpec, l: usize) -> u64 {
    let k = u64::from(spec.k_steps);
    let slots = if spec.sdli.is_some() {
        u64::from(spec.snn_t)
    } else {
        1
    };
    let g = spec.layer(l);
    let full = (g.fan_in * g.fan_out) as u64;
    let es = u64::from(spec.cond_out) * g.fan_out as u64;
    match l {
        2 | 3 => slots * full,
        4 => k * (full - es) + slots * es,
        _ => k * full,
    }
}

#[test]
fn acs_are_spike_counts_times_fan_out_per_layer() {
    for spec in three_specs() {
        let blob = synthetic_blob(&spec, 8);
        let model = Model::from_bytes(&blob).expect("valid");
        let obs = obs_of(&spec, 3);
        let snn = spec.kind == ModelKind::Snn;
        let decoder = spec.layer_count() - 1;
        for counts in [
            run::<f32>(&model, &obs, 1, NoiseMode::Ddpm).counts,
            run::<I16F16>(&model, &to_fixed(&obs), 1, NoiseMode::Ddpm).counts,
        ] {
            let mut total = 0;
            for l in 0..spec.layer_count() {
                let (geom, c) = (spec.layer(l), counts.layers[l]);
                let name = spec.layer_name(l);
                // The SNN decoder runs over spike counts too, with its dense layout.
                if geom.synaptic || (snn && l == decoder) {
                    assert_eq!(c.acs, c.spikes_in * geom.fan_out as u64, "{name}");
                    assert_eq!(c.macs, 0);
                    total += c.acs;
                } else {
                    assert_eq!(c.acs, 0);
                    assert_eq!(c.macs, executed_macs(&spec, l), "{name}");
                }
            }
            assert_eq!(total > 0, snn, "the synthetic SNN spikes");
            assert_eq!(counts.acs(), total);
            assert_eq!(counts.step_acs.iter().sum::<u64>(), total);
            // The decoder runs after the timesteps, on their summed counts.
            let decoder_acs = if snn { counts.layers[decoder].acs } else { 0 };
            assert_eq!(counts.timestep_acs.iter().sum::<u64>(), total - decoder_acs);
            assert_eq!(counts.step_macs.iter().sum::<u64>(), counts.macs());
            assert_eq!(counts.denoise_steps, u64::from(spec.k_steps));
            // The paper accounting: every dense layer at every step; the block ACs alone.
            let k = u64::from(spec.k_steps);
            assert_eq!(counts.paper_macs, k * counts::paper_step_macs(&spec));
            assert_eq!(counts.paper_acs, total - decoder_acs);
            assert!(counts.paper_macs > counts.macs());
            // Adding counts sums every field: twice one chunk is one chunk doubled.
            let mut twice = counts;
            twice.add(&counts);
            assert_eq!(
                (twice.macs(), twice.acs(), twice.chunks, twice.paper_macs),
                (
                    2 * counts.macs(),
                    2 * counts.acs(),
                    2,
                    2 * counts.paper_macs
                )
            );
            assert_eq!(twice.step_acs.iter().sum::<u64>(), 2 * total);
        }
    }
}

/// Forces every LayerNorm output far below threshold: no neuron ever spikes.
struct Silent(SyntheticSource);
impl TensorSource for Silent {
    fn get(&self, t: SourceTensor, i: usize) -> f32 {
        match t {
            SourceTensor::LnGain(_) => 0.0,
            SourceTensor::LnShift(_) => -50.0,
            _ => self.0.get(t, i),
        }
    }
}

#[test]
fn silent_network_counts_zero_acs_on_both_paths() {
    let spec = small_spec(false);
    let blob = blob_of(&spec, &Silent(SyntheticSource::new(spec, 8)));
    let model = Model::from_bytes(&blob).expect("valid");
    let obs = obs_of(&spec, 3);
    for counts in [
        run::<f32>(&model, &obs, 1, NoiseMode::Ddpm).counts,
        run::<I16F16>(&model, &to_fixed(&obs), 1, NoiseMode::Ddpm).counts,
    ] {
        assert_eq!(counts.acs(), 0);
        assert_eq!(counts.spikes(), 0);
        assert!(counts.macs() > 0);
        assert!(counts.neuron_updates() > 0);
    }
}
