//! The fine-tuned weight set: a blob carrying the same weights twice runs bit-identically
//! to the plain blob, with K' = K every step uses the fine-tuned set, and with K' < K both
//! sets act. Not for the blob layout of the second set (see `blob` and `format::layout`).

use super::fixtures::{blob_of, obs_of, run, small_spec, to_fixed};
use crate::synthetic::SyntheticSource;
use crate::*;

/// Reads layer tensors of the fine-tuned set (indices ≥ MAX_LAYERS) from `ft` and
/// everything else from `base`.
struct TwoSets<'a> {
    base: &'a dyn TensorSource,
    ft: &'a dyn TensorSource,
}

impl<'a> TwoSets<'a> {
    fn new(base: &'a dyn TensorSource, ft: &'a dyn TensorSource) -> Self {
        Self { base, ft }
    }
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
    let same = blob_of(&with_ft, &TwoSets::new(&base, &base));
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
    let (f1, f0) = (
        run::<f32>(&m1, &obs, 3, NoiseMode::Ddpm),
        run::<f32>(&m0, &obs, 3, NoiseMode::Ddpm),
    );
    assert!(
        f1.out
            .iter()
            .zip(&f0.out)
            .all(|(a, b)| a.to_bits() == b.to_bits())
    );
    // Each weight set fills its own e_s cache, so the two-set blob runs the condition MLP
    // once per set: twice the plain blob's, and the same paper accounting.
    let (c1, c0) = (f1.counts, f0.counts);
    assert_eq!(c1.layers[2].calls, 2 * c0.layers[2].calls);
    assert_eq!((c1.paper_macs, c1.paper_acs), (c0.paper_macs, c0.paper_acs));
    assert_eq!(c1.layers[0], c0.layers[0]);
    assert_eq!(c1.layers[5..], c0.layers[5..]);
    // With K' = K every step uses the fine-tuned set: equal to a plain blob of those weights.
    let mut all_ft = with_ft;
    all_ft.k_finetune = all_ft.k_steps;
    let mixed = blob_of(&all_ft, &TwoSets::new(&base, &other));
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
    let half = blob_of(&with_ft, &TwoSets::new(&base, &other));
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
