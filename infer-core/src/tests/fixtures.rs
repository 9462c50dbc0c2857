//! Shared fixtures of the crate tests: the small specs most tests use, blob writing,
//! seeded observations, one `act` call with its own workspace, and the bitwise comparison
//! of two f32 runs. Not for assertions about one area (those live in that area's file).

use std::vec;
use std::vec::Vec;

use crate::rng::SplitMix64;
use crate::synthetic::SyntheticSource;
use crate::*;

/// A small SNN spec used by most tests.
pub(super) fn small_spec(sdli: bool) -> ModelSpec {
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

/// The three model shapes the whole-chain tests cover: SNN, SNN with SDLI, and the ANN of
/// the same size.
pub(super) fn three_specs() -> [ModelSpec; 3] {
    [
        small_spec(false),
        small_spec(true),
        small_spec(false).ann_equivalent(),
    ]
}

/// The blob of `spec` with the tensors of `src` (checked to fill its stated length).
pub(super) fn blob_of(spec: &ModelSpec, src: &dyn TensorSource) -> Vec<u8> {
    let mut b = vec![0u8; blob_len(spec).expect("valid spec")];
    let n = write_blob(spec, src, &mut b).expect("write");
    assert_eq!(n, b.len());
    b
}

/// The blob of `spec` with the seeded synthetic weights of `seed`.
pub(super) fn synthetic_blob(spec: &ModelSpec, seed: u64) -> Vec<u8> {
    blob_of(spec, &SyntheticSource::new(*spec, seed))
}

/// A seeded observation with entries in [−1, 1).
pub(super) fn obs_of(spec: &ModelSpec, seed: u64) -> Vec<f32> {
    let mut r = SplitMix64::new(seed);
    (0..spec.obs_dim)
        .map(|_| (r.next_u64() >> 40) as f32 / (1u64 << 23) as f32 - 1.0)
        .collect()
}

/// The chunk and the counts of one `act` call.
pub(super) struct Run<V> {
    pub(super) out: Vec<V>,
    pub(super) counts: OpCounts,
}

/// One `act` call on a fresh workspace of the model's size.
pub(super) fn run<V: Numeric>(model: &Model<'_>, obs: &[V], seed: u64, noise: NoiseMode) -> Run<V> {
    let size = model.workspace_size();
    let mut values = vec![V::Work::default(); size.values];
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

/// `v` in Q16.16 (saturating).
pub(super) fn to_fixed(v: &[f32]) -> Vec<I16F16> {
    v.iter().map(|&x| I16F16::saturating_from_num(x)).collect()
}

/// Asserts that two runs of the f32 path gave bit-identical chunks and equal counts.
#[track_caller]
pub(super) fn assert_same_f32_run(a: &Run<f32>, b: &Run<f32>) {
    assert!(
        a.out
            .iter()
            .zip(&b.out)
            .all(|(x, y)| x.to_bits() == y.to_bits())
    );
    assert_eq!(a.counts, b.counts);
}
