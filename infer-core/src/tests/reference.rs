//! The f32 path against an independent reference: a plain f64 implementation of the
//! network and sampler contract, read straight from the tensor source in PyTorch layout
//! (no blob, no kernel of this crate), which also recounts the MACs, ACs and spikes it
//! executes. Not for the fixed path (see `fixed_vs_f32`, which compares it to f32).

use std::vec;
use std::vec::Vec;

use super::fixtures::{blob_of, obs_of, run, three_specs};
use crate::rng::SplitMix64;
use crate::schedule;
use crate::synthetic::SyntheticSource;
use crate::*;

/// A plain f64 implementation of the contract, read straight from the tensor source in
/// PyTorch layout (no blob, no kernels of this crate). Returns the action chunk and the
/// (MACs, ACs, spikes) it executed.
struct Reference<'a> {
    spec: ModelSpec,
    src: &'a dyn TensorSource,
}

impl Reference<'_> {
    fn g(&self, t: SourceTensor, i: usize) -> f64 {
        f64::from(self.src.get(t, i))
    }

    fn linear(&self, l: usize, x: &[f64], macs: &mut u64) -> Vec<f64> {
        let geom = self.spec.layer(l);
        let mut y = vec![0.0; geom.fan_out];
        for (o, yo) in y.iter_mut().enumerate() {
            let mut acc = self.g(SourceTensor::Bias(l), o);
            for (i, xi) in x.iter().enumerate() {
                acc += self.g(SourceTensor::Weight(l), o * geom.fan_in + i) * xi;
            }
            *yo = acc;
        }
        *macs += (geom.fan_in * geom.fan_out) as u64;
        y
    }

    fn spiking_linear(&self, l: usize, s: &[u8], acs: &mut u64) -> Vec<f64> {
        let geom = self.spec.layer(l);
        let mut y: Vec<f64> = (0..geom.fan_out)
            .map(|o| self.g(SourceTensor::Bias(l), o))
            .collect();
        for (i, &c) in s.iter().enumerate() {
            for (o, yo) in y.iter_mut().enumerate() {
                *yo += f64::from(c) * self.g(SourceTensor::Weight(l), o * geom.fan_in + i);
            }
            *acs += u64::from(c) * geom.fan_out as u64;
        }
        y
    }

    fn ln(&self, l: usize, x: &mut [f64]) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let r = 1.0 / (var + f64::from(self.spec.ln_eps)).sqrt();
        for (i, v) in x.iter_mut().enumerate() {
            *v = (*v - mean) * r * self.g(SourceTensor::LnGain(l), i)
                + self.g(SourceTensor::LnShift(l), i);
        }
    }

    fn mish(x: &mut [f64]) {
        for v in x.iter_mut() {
            *v *= (v.exp().ln_1p()).tanh();
        }
    }

    fn lif(&self, u: &mut [f64], input: &[f64], spikes: &mut u64) -> Vec<u8> {
        let (beta, thr) = (
            f64::from(self.spec.lif_beta),
            f64::from(self.spec.lif_threshold),
        );
        u.iter_mut()
            .zip(input)
            .map(|(u, i)| {
                *u = beta * *u + i;
                let s = *u >= thr;
                if s {
                    *u -= thr;
                }
                *spikes += u64::from(s);
                u8::from(s)
            })
            .collect()
    }

    fn mlp2(&self, l: usize, x: &[f64], macs: &mut u64) -> Vec<f64> {
        let mut h = self.linear(l, x, macs);
        Self::mish(&mut h);
        self.linear(l + 1, &h, macs)
    }

    fn eps(&self, x: &[f64], t: usize, obs: &[f64], counts: &mut Counts) -> Vec<f64> {
        let s = &self.spec;
        let (macs, acs, spikes) = (&mut counts.0, &mut counts.1, &mut counts.2);
        let td = s.time_dim as usize;
        let temb: Vec<f64> = (0..td)
            .map(|j| f64::from(schedule::time_embedding(t, td, j) as f32))
            .collect();
        let ek = self.mlp2(0, &temb, macs);
        let zin = |es: &[f64]| [x, &ek, es].concat();
        let decoder = s.layer_count() - 1;
        if s.kind == ModelKind::Ann {
            let mut h = self.linear(4, &zin(&self.mlp2(2, obs, macs)), macs);
            Self::mish(&mut h);
            for l in 5..decoder {
                h = self.linear(l, &h, macs);
                Self::mish(&mut h);
            }
            return self.linear(decoder, &h, macs);
        }
        let h = s.hidden as usize;
        let current = |state: &[f64], macs: &mut u64| {
            let mut c = self.linear(4, &zin(&self.mlp2(2, state, macs)), macs);
            self.ln(4, &mut c);
            c
        };
        let fixed_current = if s.sdli.is_none() {
            Some(current(obs, macs))
        } else {
            None
        };
        let mut mem = vec![vec![0.0; h]; 1 + 2 * s.blocks as usize];
        let mut hsum = vec![0.0; h];
        for tau in 0..s.snn_t as usize {
            let cur = match (&fixed_current, s.sdli) {
                (Some(c), _) => c.clone(),
                (None, Some(p)) => {
                    let lo = obs.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = obs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let gated: Vec<f64> = obs
                        .iter()
                        .map(|&v| {
                            let sbar = (v - lo) / (hi - lo + f64::from(p.eta));
                            let delay =
                                f64::from(p.t_min) + f64::from(p.t_max - p.t_min) * (1.0 - sbar);
                            let arg = (tau as f64 + 1.0 - delay) / f64::from(p.kappa);
                            let arg = if p.inverted { -arg } else { arg };
                            v * ((1.0 - f64::from(p.psi)) + f64::from(p.psi) / (1.0 + (-arg).exp()))
                        })
                        .collect();
                    let c = current(&gated, macs);
                    // The x and e_k columns of the input projection run once per step;
                    // only the e_s columns run again at later timesteps.
                    if tau > 0 {
                        *macs -= (h * (s.chunk_len() + s.time_out as usize)) as u64;
                    }
                    c
                }
                (None, None) => unreachable!(),
            };
            let mut hs = self.lif(&mut mem[0], &cur, spikes);
            for b in 0..s.blocks as usize {
                let mut i1 = self.spiking_linear(5 + 2 * b, &hs, acs);
                self.ln(5 + 2 * b, &mut i1);
                let s1 = self.lif(&mut mem[1 + 2 * b], &i1, spikes);
                let mut i2 = self.spiking_linear(6 + 2 * b, &s1, acs);
                self.ln(6 + 2 * b, &mut i2);
                let s2 = self.lif(&mut mem[2 + 2 * b], &i2, spikes);
                for (a, b) in hs.iter_mut().zip(&s2) {
                    *a += b;
                }
            }
            for (a, &b) in hsum.iter_mut().zip(&hs) {
                *a += f64::from(b);
            }
        }
        counts.3 += hsum.iter().sum::<f64>() as u64;
        let zbar: Vec<f64> = hsum.iter().map(|v| v / f64::from(s.snn_t)).collect();
        self.linear(decoder, &zbar, &mut counts.0)
    }

    fn act(&self, obs_raw: &[f32], seed: u64, noise: NoiseMode) -> (Vec<f64>, Counts) {
        let s = &self.spec;
        let k = s.k_steps as usize;
        let obs: Vec<f64> = obs_raw
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let (lo, hi) = (
                    self.g(SourceTensor::ObsMin, i),
                    self.g(SourceTensor::ObsMax, i),
                );
                (f64::from(x) - lo) / (hi - lo + 1e-6) * 2.0 - 1.0
            })
            .collect();
        let mut rng = SplitMix64::new(seed);
        let mut x: Vec<f64> = (0..s.chunk_len())
            .map(|_| f64::from(rng.gaussian_q16()) / 65536.0)
            .collect();
        let mut counts = (0, 0, 0, 0);
        for t in (0..k).rev() {
            let e = self.eps(&x, t, &obs, &mut counts);
            let row =
                schedule::sampler_row(t, k, f64::from(s.std_floor)).map(|v| f64::from(v as f32));
            for (xi, ei) in x.iter_mut().zip(&e) {
                let x0 = (row[0] * *xi - row[1] * ei).clamp(-1.0, 1.0);
                *xi = row[2] * x0 + row[3] * *xi;
                if noise == NoiseMode::Ddpm && t > 0 {
                    *xi += row[4] * f64::from(rng.gaussian_q16()) / 65536.0;
                }
            }
        }
        let ad = s.action_dim as usize;
        let out = x
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let (lo, hi) = (
                    self.g(SourceTensor::ActMin, i % ad),
                    self.g(SourceTensor::ActMax, i % ad),
                );
                (v.clamp(-1.0, 1.0) + 1.0) / 2.0 * (hi - lo + 1e-6) + lo
            })
            .collect();
        (out, counts)
    }
}

/// What the reference counts: (MACs and ACs with every layer at every step, spikes
/// emitted, spike counts entering the SNN decoder).
type Counts = (u64, u64, u64, u64);

/// Named tolerance of the f32 path against the f64 reference (absolute, on actions of
/// scale 1): the 1e-5.
const F32_VS_REFERENCE: f64 = 1e-5;

#[test]
fn f32_path_matches_an_independent_reference() {
    let specs = three_specs();
    for (n, spec) in specs.iter().enumerate() {
        let src = SyntheticSource::new(*spec, 40 + n as u64);
        let blob = blob_of(spec, &src);
        let model = Model::from_bytes(&blob).expect("valid");
        let reference = Reference {
            spec: *spec,
            src: &src,
        };
        for seed in 0..4u64 {
            for noise in [NoiseMode::Ddpm, NoiseMode::MeanPath] {
                let obs = obs_of(spec, seed + 100);
                let got = run::<f32>(&model, &obs, seed, noise);
                let (want, (macs, acs, spikes, decoder_in)) = reference.act(&obs, seed, noise);
                for (i, (g, w)) in got.out.iter().zip(&want).enumerate() {
                    let err = (f64::from(*g) - w).abs();
                    assert!(
                        err <= F32_VS_REFERENCE,
                        "{:?} seed {seed} {noise:?} action {i}: {g} vs {w}",
                        spec.kind
                    );
                }
                // The counters agree with operations recounted from the reference's own
                // spikes: ACs = Σ input spike count × fan-out. The reference runs every
                // layer at every step, which is the paper accounting; the executed ACs add
                // the SNN decoder's, run over the summed spike counts.
                assert_eq!(got.counts.paper_macs, macs, "paper MACs");
                assert_eq!(got.counts.paper_acs, acs, "paper ACs");
                let decoder = spec.layer(spec.layer_count() - 1);
                let decoder_acs = decoder_in * decoder.fan_out as u64;
                assert_eq!(got.counts.acs(), acs + decoder_acs, "executed ACs");
                assert_eq!(got.counts.spikes(), spikes, "spikes");
            }
        }
    }
}
