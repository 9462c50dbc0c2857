//! The op counters against what ran: ACs equal the input spike counts times the fan-out
//! in every synaptic layer, MACs equal calls times fan-in × fan-out in every dense layer,
//! the per-step and per-timestep splits sum to the totals, adding counts sums every field,
//! and a network that never spikes counts no AC on either path. Not for energy figures
//! (those are a read-out of these counts, see `counts::EnergyModel`).

use super::fixtures::{blob_of, obs_of, run, small_spec, synthetic_blob, to_fixed};
use crate::synthetic::SyntheticSource;
use crate::*;

#[test]
fn acs_are_spike_counts_times_fan_out_per_layer() {
    let spec = small_spec(false);
    let blob = synthetic_blob(&spec, 8);
    let model = Model::from_bytes(&blob).expect("valid");
    let obs = obs_of(&spec, 3);
    for counts in [
        run::<f32>(&model, &obs, 1, NoiseMode::Ddpm).counts,
        run::<I16F16>(&model, &to_fixed(&obs), 1, NoiseMode::Ddpm).counts,
    ] {
        let mut total = 0;
        for l in 0..spec.layer_count() {
            let (geom, c) = (spec.layer(l), counts.layers[l]);
            if geom.synaptic {
                assert_eq!(
                    c.acs,
                    c.spikes_in * geom.fan_out as u64,
                    "{}",
                    spec.layer_name(l)
                );
                assert_eq!(c.macs, 0);
                total += c.acs;
            } else {
                assert_eq!(c.acs, 0);
                assert_eq!(
                    c.macs,
                    c.calls * (geom.fan_in * geom.fan_out) as u64,
                    "{}",
                    spec.layer_name(l)
                );
            }
        }
        assert!(total > 0, "the synthetic model spikes");
        assert_eq!(counts.step_acs.iter().sum::<u64>(), total);
        assert_eq!(counts.timestep_acs.iter().sum::<u64>(), total);
        assert_eq!(counts.step_macs.iter().sum::<u64>(), counts.macs());
        assert_eq!(counts.denoise_steps, u64::from(spec.k_steps));
        // Adding counts sums every field: twice one chunk is one chunk doubled.
        let mut twice = counts;
        twice.add(&counts);
        assert_eq!(
            (twice.macs(), twice.acs(), twice.chunks),
            (2 * counts.macs(), 2 * counts.acs(), 2)
        );
        assert_eq!(twice.step_acs.iter().sum::<u64>(), 2 * total);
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
