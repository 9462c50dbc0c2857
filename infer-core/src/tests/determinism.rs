//! Determinism: the same seed gives the same bits and counts on both paths, another seed
//! another chunk, and the fixed path's first chunk of one synthetic model matches a golden
//! CRC on every platform and build. Not for agreement between the paths (see
//! `fixed_vs_f32`).

use std::vec::Vec;

use super::fixtures::{
    assert_same_f32_run, obs_of, run, small_spec, synthetic_blob, three_specs, to_fixed,
};
use crate::*;

#[test]
fn same_seed_same_bits_and_counts() {
    for spec in three_specs() {
        let blob = synthetic_blob(&spec, 8);
        let model = Model::from_bytes(&blob).expect("valid");
        let obs = obs_of(&spec, 3);
        assert_same_f32_run(
            &run::<f32>(&model, &obs, 77, NoiseMode::Ddpm),
            &run::<f32>(&model, &obs, 77, NoiseMode::Ddpm),
        );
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
    let blob = synthetic_blob(&spec, 2024);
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
    // The paper accounting of the same chunk is what the kernels executed before the
    // per-chunk caching (the golden counts of 2026-12-13).
    assert_eq!((r.counts.paper_acs, r.counts.paper_macs), (11_904, 13_344));
}
/// (CRC-32 of the chunk's bits, ACs, MACs), recorded 2026-12-13 on x86_64. The MACs went
/// from 17,376 to 13,344 when the SDLI input projection was split into its static part
/// (once per step) and its e_s part (per timestep); the bits did not change. On
/// 2026-12-15 the condition MLP and the e_s columns moved to once per chunk and τ, and the
/// decoder to accumulations over spike counts (its H × A MACs per step became 1,890 ACs
/// per chunk): MACs 13,344 → 5,040, ACs 11,904 → 13,794. The bits did not change: the
/// decoder now divides its exact integer sum by T once instead of rounding z̄ to Q16.16,
/// and on this model that rounding never reached an output bit. Format 2 (Q8.24 values,
/// per-row weight scales, exp-based Mish and sigmoid, LayerNorm from wide sums) changed
/// the bits (CRC 2,177,351,269 → 4,097,591,594) and not the counts: no spike of this
/// chunk moved.
const GOLDEN: (u32, u64, u64) = (4_097_591_594, 13_794, 5_040);
