//! Tests of the whole crate against independent references: blob round trip and
//! corruption, the f32 path against a plain f64 implementation written from the contract,
//! the fixed path against the f32 path, the op counters against recounted spikes, and
//! determinism.

use std::vec;
use std::vec::Vec;

use crate::rng::SplitMix64;
use crate::schedule;
use crate::synthetic::SyntheticSource;
use crate::*;

/// A small SNN spec used by most tests.
fn small_spec(sdli: bool) -> ModelSpec {
    let mut s = ModelSpec::cpu_default(11, 3);
    s.horizon = 2;
    s.hidden = 24;
    s.cond_hidden = 16;
    s.cond_out = 8;
    s.time_dim = 8;
    s.time_hidden = 16;
    s.time_out = 8;
    s.k_steps = 6;
    s.k_finetune = 3;
    s.blocks = 2;
    if sdli {
        s.sdli = Some(SdliParams::PAPER);
    }
    s
}

fn blob_of(spec: &ModelSpec, src: &dyn TensorSource) -> Vec<u8> {
    let mut b = vec![0u8; blob_len(spec).expect("valid spec")];
    let n = write_blob(spec, src, &mut b).expect("write");
    assert_eq!(n, b.len());
    b
}

fn obs_of(spec: &ModelSpec, seed: u64) -> Vec<f32> {
    let mut r = SplitMix64::new(seed);
    (0..spec.obs_dim)
        .map(|_| (r.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0)
        .collect()
}

struct Run<V> {
    out: Vec<V>,
    counts: OpCounts,
}

fn run<V: Numeric>(model: &Model<'_>, obs: &[V], seed: u64, noise: NoiseMode) -> Run<V> {
    let size = model.workspace_size();
    let mut values = vec![V::default(); size.values];
    let mut spikes = vec![0u8; size.spikes];
    let mut ws = Workspace::new(&mut values, &mut spikes);
    let mut counts = OpCounts::default();
    let mut out = vec![V::default(); model.spec().chunk_len()];
    act(
        model,
        obs,
        ActOptions { seed, noise },
        &mut ws,
        &mut counts,
        &mut out,
    )
    .expect("act");
    Run { out, counts }
}

fn to_fixed(v: &[f32]) -> Vec<I16F16> {
    v.iter().map(|&x| I16F16::saturating_from_num(x)).collect()
}

// ------------------------------------------------------------------ blob format

#[test]
fn blob_round_trip_keeps_the_spec_and_is_reproducible() {
    for spec in [
        small_spec(false),
        small_spec(true),
        small_spec(false).ann_equivalent(),
    ] {
        let src = SyntheticSource::new(spec, 3);
        let a = blob_of(&spec, &src);
        let b = blob_of(&spec, &src);
        assert_eq!(a, b, "writing twice gives the same bytes");
        let model = Model::from_bytes(&a).expect("valid blob");
        assert_eq!(*model.spec(), spec);
        assert_eq!(model.bytes().len(), a.len());
        // Trailing flash padding is ignored.
        let mut padded = a.clone();
        padded.extend_from_slice(&[0xFF; 37]);
        assert_eq!(*Model::from_bytes(&padded).expect("padded").spec(), spec);
    }
}

#[test]
fn weights_are_borrowed_not_copied() {
    let spec = small_spec(false);
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 1));
    let model = Model::from_bytes(&blob).expect("valid");
    let range = blob.as_ptr_range();
    let w = model.layer(5).expect("layer").w_q.as_ptr();
    assert!(range.contains(&w), "quantized weights point into the blob");
}

fn tiny_spec() -> ModelSpec {
    let mut s = small_spec(true);
    s.obs_dim = 3;
    s.action_dim = 2;
    s.horizon = 1;
    s.hidden = 4;
    s.cond_hidden = 3;
    s.cond_out = 2;
    s.time_dim = 4;
    s.time_hidden = 3;
    s.time_out = 2;
    s.k_steps = 2;
    s.k_finetune = 1;
    s.blocks = 1;
    s.weight_bits = 8;
    s
}

#[test]
fn every_single_byte_corruption_is_rejected() {
    let spec = tiny_spec();
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 9));
    assert!(Model::from_bytes(&blob).is_ok());
    let mut bad = blob.clone();
    for i in 0..blob.len() {
        for v in 0..=255u8 {
            if v == blob[i] {
                continue;
            }
            bad[i] = v;
            assert!(
                Model::from_bytes(&bad).is_err(),
                "byte {i} set to {v} was accepted"
            );
        }
        bad[i] = blob[i];
    }
}

#[test]
fn every_truncation_is_rejected() {
    let spec = small_spec(true);
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 9));
    for n in 0..blob.len() {
        assert!(
            Model::from_bytes(&blob[..n]).is_err(),
            "truncated to {n} bytes was accepted"
        );
    }
}

/// Sets the CRC so a deliberately edited blob reaches the deeper checks.
fn reseal(b: &mut [u8]) {
    let n = b.len();
    let crc = crc::crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
}

#[test]
fn header_edits_with_a_valid_checksum_are_caught_by_validation() {
    let spec = small_spec(false);
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 2));
    let cases: [(usize, &[u8], &str); 6] = [
        (16, &[9], "kind"),
        (18, &[12], "weight bits"),
        (20, &[12, 0], "obs_dim changes tensor lengths"),
        (26, &[0, 0], "K = 0"),
        (48, &1.5f32.to_le_bytes(), "beta > 1"),
        (84, &[1, 2, 3, 4], "fixed constants disagree"),
    ];
    for (at, bytes, what) in cases {
        let mut b = blob.clone();
        b[at..at + bytes.len()].copy_from_slice(bytes);
        reseal(&mut b);
        assert!(Model::from_bytes(&b).is_err(), "{what} accepted");
    }
    // A NaN weight in the f32 tensors.
    let model = Model::from_bytes(&blob).expect("valid");
    let off = model.layer(0).expect("layer").w_f32.as_ptr() as usize - blob.as_ptr() as usize;
    let mut b = blob.clone();
    b[off..off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        Model::from_bytes(&b).err(),
        Some(ModelError::BadValue("non-finite f32 weight"))
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]
    /// Random byte edits, resealed so they pass the CRC: validation either rejects the
    /// blob or accepts one that both paths then run without panicking.
    #[test]
    fn resealed_corruptions_never_panic(edits in proptest::collection::vec((0usize..100_000, proptest::prelude::any::<u8>()), 1..6)) {
        let spec = small_spec(true);
        let mut b = blob_of(&spec, &SyntheticSource::new(spec, 5));
        let n = b.len() - 4;
        for (at, v) in edits {
            b[at % n] = v;
        }
        reseal(&mut b);
        if let Ok(model) = Model::from_bytes(&b) {
            let obs = obs_of(model.spec(), 1);
            let r = run::<I16F16>(&model, &to_fixed(&obs), 4, NoiseMode::Ddpm);
            proptest::prop_assert_eq!(r.out.len(), model.spec().chunk_len());
            if model.spec().has_f32 {
                let _ = run::<f32>(&model, &obs, 4, NoiseMode::Ddpm);
            }
        }
    }
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let spec = small_spec(false);
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 2));
    let model = Model::from_bytes(&blob).expect("valid");
    let size = model.workspace_size();
    let mut values = vec![0.0f32; size.values];
    let mut spikes = vec![0u8; size.spikes];
    let mut counts = OpCounts::default();
    let mut out = vec![0.0f32; spec.chunk_len()];
    let opts = ActOptions {
        seed: 0,
        noise: NoiseMode::Ddpm,
    };
    let mut obs = obs_of(&spec, 0);
    let mut ws = Workspace::new(&mut values, &mut spikes);
    assert_eq!(
        act(&model, &obs[1..], opts, &mut ws, &mut counts, &mut out),
        Err(ActError::ObsLength {
            expected: 11,
            got: 10
        })
    );
    assert!(matches!(
        act(&model, &obs, opts, &mut ws, &mut counts, &mut out[1..]),
        Err(ActError::OutLength { .. })
    ));
    obs[4] = f32::NAN;
    assert_eq!(
        act(&model, &obs, opts, &mut ws, &mut counts, &mut out),
        Err(ActError::NonFiniteObs(4))
    );
    obs[4] = f32::INFINITY;
    assert_eq!(
        act(&model, &obs, opts, &mut ws, &mut counts, &mut out),
        Err(ActError::NonFiniteObs(4))
    );
    obs[4] = 0.0;
    let mut short = Workspace::new(&mut values[1..], &mut spikes);
    assert_eq!(
        act(&model, &obs, opts, &mut short, &mut counts, &mut out),
        Err(ActError::WorkspaceTooSmall)
    );
    assert_eq!(counts, OpCounts::default(), "refused calls count nothing");
    // A fixed-only blob refuses the f32 path.
    let mut fixed_only = spec;
    fixed_only.has_f32 = false;
    let blob = blob_of(&fixed_only, &SyntheticSource::new(fixed_only, 2));
    let model = Model::from_bytes(&blob).expect("valid");
    let mut ws = Workspace::new(&mut values, &mut spikes);
    assert_eq!(
        act(&model, &obs, opts, &mut ws, &mut counts, &mut out),
        Err(ActError::NoF32Weights)
    );
    assert!(blob.len() < blob_of(&spec, &SyntheticSource::new(spec, 2)).len());
}

// ------------------------------------------------------------------ reference path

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

    fn eps(&self, x: &[f64], t: usize, obs: &[f64], counts: &mut (u64, u64, u64)) -> Vec<f64> {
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
        let zbar: Vec<f64> = hsum.iter().map(|v| v / f64::from(s.snn_t)).collect();
        self.linear(decoder, &zbar, macs)
    }

    fn act(&self, obs_raw: &[f32], seed: u64, noise: NoiseMode) -> (Vec<f64>, (u64, u64, u64)) {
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
        let mut counts = (0, 0, 0);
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

/// Named tolerance of the f32 path against the f64 reference (absolute, on actions of
/// scale 1): the 1e-5.
const F32_VS_REFERENCE: f64 = 1e-5;

#[test]
fn f32_path_matches_an_independent_reference() {
    let specs = [
        small_spec(false),
        small_spec(true),
        small_spec(false).ann_equivalent(),
    ];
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
                let (want, (macs, acs, spikes)) = reference.act(&obs, seed, noise);
                for (i, (g, w)) in got.out.iter().zip(&want).enumerate() {
                    let err = (f64::from(*g) - w).abs();
                    assert!(
                        err <= F32_VS_REFERENCE,
                        "{:?} seed {seed} {noise:?} action {i}: {g} vs {w}",
                        spec.kind
                    );
                }
                // The counters agree with operations recounted from the reference's own
                // spikes: ACs = Σ input spike count × fan-out.
                assert_eq!(got.counts.macs(), macs, "MACs");
                assert_eq!(got.counts.acs(), acs, "ACs");
                assert_eq!(got.counts.spikes(), spikes, "spikes");
            }
        }
    }
}

#[test]
fn acs_are_spike_counts_times_fan_out_per_layer() {
    let spec = small_spec(false);
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 8));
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

#[test]
fn same_seed_same_bits_and_counts() {
    for spec in [
        small_spec(false),
        small_spec(true),
        small_spec(false).ann_equivalent(),
    ] {
        let blob = blob_of(&spec, &SyntheticSource::new(spec, 8));
        let model = Model::from_bytes(&blob).expect("valid");
        let obs = obs_of(&spec, 3);
        let (a, b) = (
            run::<f32>(&model, &obs, 77, NoiseMode::Ddpm),
            run::<f32>(&model, &obs, 77, NoiseMode::Ddpm),
        );
        assert!(
            a.out
                .iter()
                .zip(&b.out)
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert_eq!(a.counts, b.counts);
        let fo = to_fixed(&obs);
        let (a, b) = (
            run::<I16F16>(&model, &fo, 77, NoiseMode::Ddpm),
            run::<I16F16>(&model, &fo, 77, NoiseMode::Ddpm),
        );
        assert_eq!(a.out, b.out);
        assert_eq!(a.counts, b.counts);
        let c = run::<I16F16>(&model, &fo, 78, NoiseMode::Ddpm);
        assert_ne!(a.out, c.out, "another seed gives another chunk");
    }
}

/// Golden first chunk of the fixed path for one synthetic model, so the same seed gives
/// the same bits on every platform and build. Regenerate by printing `r.out` in this test
/// (only after an intended change of the arithmetic or the synthetic source).
#[test]
fn fixed_path_golden_chunk() {
    let spec = small_spec(true);
    let blob = blob_of(&spec, &SyntheticSource::new(spec, 2024));
    let model = Model::from_bytes(&blob).expect("valid");
    let r = run::<I16F16>(&model, &to_fixed(&obs_of(&spec, 5)), 11, NoiseMode::Ddpm);
    let bits: Vec<i32> = r.out.iter().map(|v| v.to_bits()).collect();
    let crc = crc::crc32(
        &bits
            .iter()
            .flat_map(|b| b.to_le_bytes())
            .collect::<Vec<u8>>(),
    );
    assert_eq!(
        (crc, r.counts.acs(), r.counts.macs()),
        GOLDEN,
        "bits {bits:?}"
    );
}
/// (CRC-32 of the chunk's bits, ACs, MACs), recorded 2026-12-13 on x86_64. The MACs went
/// from 17,376 to 13,344 when the SDLI input projection was split into its static part
/// (once per step) and its e_s part (per timestep); the bits did not change.
const GOLDEN: (u32, u64, u64) = (2_177_351_269, 11_904, 13_344);

// ------------------------------------------------------------------ fixed vs f32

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
/// hidden 64, K = 20 (worst / mean / spikes, 2026-12-13):
///
/// | weights | sampler | worst | mean | spikes |
/// |---|---|---|---|---|
/// | i16 | DDPM | 0.038 (SDLI 0.043) | 0.0013 (0.0032) | 0.009 (0.022) |
/// | i16 | mean path | 0.26 (0.25) | 0.0037 (0.0078) | 0.023 (0.024) |
/// | i8 | DDPM | 0.33 (0.27) | 0.042 (0.036) | 0.029 (0.036) |
/// | i8 | mean path | 1.91 (1.84) | 0.136 (0.142) | 0.110 (0.063) |
///
/// Why they are what they are: weights carry a relative rounding error of up to
/// 2^−(frac+1) (≈ 1.5e-5 for i16, ≈ 4e-3 for i8), activations 2^−17, the Mish and sigmoid
/// tables 1.2e-4 and 4e-5. Those errors are tiny except where a membrane sits within them
/// of the threshold: that neuron's spike flips, and an untrained random network passes the
/// flip on. The DDPM noise re-randomises the chain each step, so differences stay local;
/// the deterministic mean path of a random network has near-ties between modes, so a rare
/// chunk ends in another mode (the worst case), while the mean stays small. The
/// assertions use the measured values with a margin of 1.5–2×.
struct Bound {
    mean: f64,
    worst: f64,
    spikes: f64,
}

fn bound(bits: u8, noise: NoiseMode) -> Bound {
    match (bits, noise) {
        (16, NoiseMode::Ddpm) => Bound {
            mean: 0.006,
            worst: 0.08,
            spikes: 0.04,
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
    for bits in [16u8, 8] {
        for sdli in [false, true] {
            for noise in [NoiseMode::Ddpm, NoiseMode::MeanPath] {
                let (worst, mean, spikes) = fixed_vs_f32(bits, sdli, 6, noise);
                let b = bound(bits, noise);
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

// ------------------------------------------------------------------ fine-tuned weight set

/// Reads layer tensors of the fine-tuned set (indices ≥ MAX_LAYERS) from `ft` and
/// everything else from `base`.
struct TwoSets<'a> {
    base: &'a dyn TensorSource,
    ft: &'a dyn TensorSource,
}

impl TensorSource for TwoSets<'_> {
    fn get(&self, t: SourceTensor, i: usize) -> f32 {
        use crate::spec::MAX_LAYERS;
        let back = |l: usize| l - MAX_LAYERS;
        match t {
            SourceTensor::Weight(l) if l >= MAX_LAYERS => {
                self.ft.get(SourceTensor::Weight(back(l)), i)
            }
            SourceTensor::Bias(l) if l >= MAX_LAYERS => self.ft.get(SourceTensor::Bias(back(l)), i),
            SourceTensor::LnGain(l) if l >= MAX_LAYERS => {
                self.ft.get(SourceTensor::LnGain(back(l)), i)
            }
            SourceTensor::LnShift(l) if l >= MAX_LAYERS => {
                self.ft.get(SourceTensor::LnShift(back(l)), i)
            }
            _ => self.base.get(t, i),
        }
    }
}

#[test]
fn fine_tuned_set_runs_exactly_the_last_k_prime_steps() {
    let plain = small_spec(true);
    let base = SyntheticSource::new(plain, 1);
    let other = SyntheticSource::new(plain, 2);
    let obs = obs_of(&plain, 4);
    let fo = to_fixed(&obs);
    let mut with_ft = plain;
    with_ft.has_finetuned = true;
    // Same weights in both sets: bit-identical to the plain blob.
    let same = blob_of(
        &with_ft,
        &TwoSets {
            base: &base,
            ft: &base,
        },
    );
    let plain_blob = blob_of(&plain, &base);
    let (m1, m0) = (
        Model::from_bytes(&same).expect("ft blob"),
        Model::from_bytes(&plain_blob).expect("plain"),
    );
    assert!(m1.spec().has_finetuned && same.len() > plain_blob.len());
    assert_eq!(
        run::<I16F16>(&m1, &fo, 3, NoiseMode::Ddpm).out,
        run::<I16F16>(&m0, &fo, 3, NoiseMode::Ddpm).out
    );
    let (a, b) = (
        run::<f32>(&m1, &obs, 3, NoiseMode::Ddpm),
        run::<f32>(&m0, &obs, 3, NoiseMode::Ddpm),
    );
    assert!(
        a.out
            .iter()
            .zip(&b.out)
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
    assert_eq!(a.counts, b.counts);
    // With K' = K every step uses the fine-tuned set: equal to a plain blob of those weights.
    let mut all_ft = with_ft;
    all_ft.k_finetune = all_ft.k_steps;
    let mixed = blob_of(
        &all_ft,
        &TwoSets {
            base: &base,
            ft: &other,
        },
    );
    let mut plain_k = plain;
    plain_k.k_finetune = plain_k.k_steps;
    let other_blob = blob_of(&plain_k, &other_with_base_tables(&base, &other));
    let (mm, mo) = (
        Model::from_bytes(&mixed).expect("mixed"),
        Model::from_bytes(&other_blob).expect("other"),
    );
    assert_eq!(
        run::<I16F16>(&mm, &fo, 5, NoiseMode::Ddpm).out,
        run::<I16F16>(&mo, &fo, 5, NoiseMode::Ddpm).out
    );
    // With K' < K both sets act: the chunk differs from either set alone.
    let half = blob_of(
        &with_ft,
        &TwoSets {
            base: &base,
            ft: &other,
        },
    );
    let mh = Model::from_bytes(&half).expect("half");
    let h = run::<I16F16>(&mh, &fo, 5, NoiseMode::Ddpm).out;
    assert_ne!(h, run::<I16F16>(&m0, &fo, 5, NoiseMode::Ddpm).out);
}

/// `other`'s layers with `base`'s normalisation tables.
fn other_with_base_tables<'a>(
    base: &'a SyntheticSource,
    other: &'a SyntheticSource,
) -> impl TensorSource + 'a {
    struct S<'a>(&'a SyntheticSource, &'a SyntheticSource);
    impl TensorSource for S<'_> {
        fn get(&self, t: SourceTensor, i: usize) -> f32 {
            match t {
                SourceTensor::ObsMin
                | SourceTensor::ObsMax
                | SourceTensor::ActMin
                | SourceTensor::ActMax => self.0.get(t, i),
                _ => self.1.get(t, i),
            }
        }
    }
    S(base, other)
}
