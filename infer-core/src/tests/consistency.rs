//! Blobs that pass the checksum but describe two different networks, or hold values the
//! fixed path cannot represent: every such edit is rejected when the blob is loaded,
//! naming the check. Each case is a blob an earlier validator accepted (reserved header
//! bytes 117–120 set, normalisation bounds of ±3·10³⁸ whose span overflows f32, tables
//! and weights edited in one copy only). And the f32 path returns an error rather than
//! non-finite actions. Not for single-byte corruption in general (see `blob`).

use std::vec;
use std::vec::Vec;

use super::fixtures::{obs_of, small_spec, synthetic_blob};
use crate::synthetic::SyntheticSource;
use crate::*;

/// Sets the CRC so a deliberately edited blob reaches the deeper checks.
fn reseal(b: &mut [u8]) {
    let n = b.len();
    let crc = crc::crc32(&b[..n - 4]);
    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
}

/// Byte offset of a tensor view inside its blob.
fn offset(blob: &[u8], view: &[u8]) -> usize {
    view.as_ptr() as usize - blob.as_ptr() as usize
}

/// `blob` with `bytes` written at `at`, resealed, and the error loading it gives.
fn edited(blob: &[u8], at: usize, bytes: &[u8]) -> Option<ModelError> {
    let mut b = blob.to_vec();
    b[at..at + bytes.len()].copy_from_slice(bytes);
    reseal(&mut b);
    Model::from_bytes(&b).err()
}

fn f32_at(blob: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([blob[at], blob[at + 1], blob[at + 2], blob[at + 3]])
}

#[test]
fn reserved_header_bytes_117_to_120_must_be_zero() {
    let blob = synthetic_blob(&small_spec(false), 4);
    for at in 117..121 {
        assert_eq!(
            edited(&blob, at, &[1]),
            Some(ModelError::BadHeader("reserved header bytes are not zero")),
            "byte {at}"
        );
    }
}

#[test]
fn normalisation_bounds_beyond_the_fixed_range_are_rejected() {
    let blob = synthetic_blob(&small_spec(false), 4);
    let model = Model::from_bytes(&blob).expect("valid");
    let t = model.tables;
    let want = Some(ModelError::BadValue(
        "normalization bound beyond ±32767 (the fixed path's range)",
    ));
    for (lo, hi) in [(t.obs_min, t.obs_max), (t.act_min, t.act_max)] {
        // Ordered and finite, yet max − min overflows f32: the earlier validator's hole.
        let mut b = blob.clone();
        b[offset(&blob, lo)..][..4].copy_from_slice(&(-3e38f32).to_le_bytes());
        b[offset(&blob, hi)..][..4].copy_from_slice(&3e38f32.to_le_bytes());
        reseal(&mut b);
        assert_eq!(Model::from_bytes(&b).err(), want);
    }
}

#[test]
fn a_table_edited_in_one_copy_only_is_rejected() {
    let blob = synthetic_blob(&small_spec(true), 5);
    let model = Model::from_bytes(&blob).expect("valid");
    let t = model.tables;
    let norm = Some(ModelError::BadValue(
        "fixed-point normalization table disagrees with its f32 copy",
    ));
    let sched = Some(ModelError::BadValue(
        "sampler or time-embedding table disagrees with the header's schedule",
    ));
    for (view, want) in [
        (t.obs_min, norm),
        (t.obs_max, norm),
        (t.act_min, norm),
        (t.act_max, norm),
        (t.sched, sched),
        (t.temb, sched),
    ] {
        let at = offset(&blob, view);
        let nudged = f32_at(&blob, at) + 0.01;
        assert_eq!(edited(&blob, at, &nudged.to_le_bytes()), want);
    }
    for view in [
        t.obs_min_q,
        t.obs_offset_q,
        t.act_scale_q,
        t.sched_q,
        t.temb_q,
    ] {
        let at = offset(&blob, view);
        let q = i32::from_le_bytes([blob[at], blob[at + 1], blob[at + 2], blob[at + 3]]);
        assert!(edited(&blob, at, &(q - 1).to_le_bytes()).is_some());
    }
}

/// Narrow observation ranges whose minima are off the Q16.16 grid: the fixed path's
/// normalised state is (x − min)·scale − 1 within two units of Q8.24 and the scale's own
/// rounding. Without the offset of format 3 the Q16.16 rounding of the minimum (up to
/// 2⁻¹⁷ raw) would reach 2⁻¹⁷·scale ≈ 1.5·10⁻³ here; with it, the error is ~10⁻⁷.
#[test]
fn observation_normalisation_takes_back_the_rounding_of_the_minimum() {
    use crate::backend::{Backend, Fixed};
    use crate::writer::{SourceTensor, TensorSource};
    struct Narrow(SyntheticSource);
    impl TensorSource for Narrow {
        fn get(&self, t: SourceTensor, i: usize) -> f32 {
            match t {
                SourceTensor::ObsMin => 0.123_456_7 + 0.031_25 * i as f32,
                SourceTensor::ObsMax => 0.133_456_7 + 0.031_25 * i as f32,
                _ => self.0.get(t, i),
            }
        }
    }
    let spec = small_spec(false);
    let src = Narrow(SyntheticSource::new(spec, 3));
    let blob = super::fixtures::blob_of(&spec, &src);
    let model = Model::from_bytes(&blob).expect("valid");
    let n = usize::from(spec.obs_dim);
    let mut worst = 0.0f64;
    for step in 0..64 {
        let raw: Vec<I16F16> = (0..n)
            .map(|i| {
                let lo = f64::from(src.get(SourceTensor::ObsMin, i));
                I16F16::from_num(lo + 0.01 * f64::from(step) / 63.0)
            })
            .collect();
        let mut out = vec![I8F24::ZERO; n];
        Fixed::normalize_obs(&model, &raw, &mut out);
        for (i, (x, v)) in raw.iter().zip(&out).enumerate() {
            let (lo, hi) = (
                f64::from(src.get(SourceTensor::ObsMin, i)),
                f64::from(src.get(SourceTensor::ObsMax, i)),
            );
            let want = (x.to_num::<f64>() - lo) * 2.0 / (hi - lo + 1e-6) - 1.0;
            worst = worst.max((v.to_num::<f64>() - want).abs());
        }
    }
    // Two roundings to Q8.24 (2⁻²⁵ each) and the scale's 31 significant bits.
    assert!(
        worst < 2.0f64.powi(-23),
        "worst normalisation error {worst:e}"
    );
}

#[test]
fn a_layer_edited_in_one_copy_only_is_rejected() {
    for bits in [8u8, 16, 32] {
        let mut spec = small_spec(false);
        spec.weight_bits = bits;
        let blob = synthetic_blob(&spec, 6);
        let model = Model::from_bytes(&blob).expect("valid");
        let layer = *model.layer(5).expect("layer");
        let w = offset(&blob, layer.w_f32);
        let q = offset(&blob, layer.w_q);
        // One quantized weight off by one step.
        let q_edit: Vec<u8> = if bits == 8 {
            vec![blob[q].wrapping_add(1)]
        } else {
            (i16::from_le_bytes([blob[q], blob[q + 1]]) + 1)
                .to_le_bytes()
                .to_vec()
        };
        assert_eq!(
            edited(&blob, q, &q_edit),
            Some(ModelError::BadValue(
                "quantized weight disagrees with its f32 copy"
            )),
            "{bits}-bit"
        );
        // A 32-bit blob: one residual-plane entry off by one step.
        if bits == 32 {
            assert_eq!(layer.w_lo.len(), layer.w_q.len());
            let r = offset(&blob, layer.w_lo);
            let r_edit = (i16::from_le_bytes([blob[r], blob[r + 1]]) + 1).to_le_bytes();
            assert_eq!(
                edited(&blob, r, &r_edit),
                Some(ModelError::BadValue(
                    "quantized weight disagrees with its f32 copy"
                ))
            );
        } else {
            assert!(layer.w_lo.is_empty());
        }
        // The f32 weight moved by a few quantization steps, the quantized copy not.
        // Element 0 belongs to output 0 (in either layout): its row's step.
        let step = 4.0 / (1u32 << layer.w_frac[0]) as f32;
        let moved = f32_at(&blob, w) + step;
        assert!(
            edited(&blob, w, &moved.to_le_bytes()).is_some(),
            "{bits}-bit"
        );
        // An f32 weight the fixed path cannot hold.
        assert_eq!(
            edited(&blob, w, &1e6f32.to_le_bytes()),
            Some(ModelError::BadValue(
                "f32 weight beyond ±32767 (the fixed path's range)"
            ))
        );
        // The bias in Q8.24 one step off its f32 copy.
        let b = offset(&blob, layer.b_q);
        let bq = i32::from_le_bytes([blob[b], blob[b + 1], blob[b + 2], blob[b + 3]]);
        assert_eq!(
            edited(&blob, b, &(bq + 1).to_le_bytes()),
            Some(ModelError::BadValue(
                "Q8.24 bias or LayerNorm parameter disagrees with its f32 copy"
            ))
        );
    }
}

#[test]
fn an_f32_run_that_overflows_is_an_error_not_non_finite_actions() {
    let spec = small_spec(false);
    let blob = synthetic_blob(&spec, 7);
    let mut model = Model::from_bytes(&blob).expect("valid");
    let obs = obs_of(&spec, 3);
    let opts = ActOptions {
        seed: 1,
        noise: NoiseMode::MeanPath,
    };
    let size = model.workspace_size();
    let (mut values, mut spikes) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
    let mut out = vec![0.0f32; spec.chunk_len()];
    let mut go = |model: &Model<'_>| {
        let mut ws = Workspace::new(&mut values, &mut spikes);
        act(
            model,
            &obs,
            opts,
            &mut ws,
            &mut OpCounts::default(),
            &mut out,
        )
    };
    go(&model).expect("a valid model gives a finite chunk");
    // Validation now refuses action bounds of ±3·10³⁸ (their span overflows f32); the run
    // guards the output as well, shown here on a model whose bounds are swapped in
    // behind validation's back.
    let n = spec.action_dim as usize;
    let lo: Vec<u8> = (0..n).flat_map(|_| (-3e38f32).to_le_bytes()).collect();
    let hi: Vec<u8> = (0..n).flat_map(|_| 3e38f32.to_le_bytes()).collect();
    model.tables.act_min = &lo;
    model.tables.act_max = &hi;
    assert!(
        matches!(go(&model), Err(ActError::NonFiniteAction(_))),
        "an overflowing f32 run must not return Ok"
    );
}

/// The writer refuses what the reader would refuse: a weight or normalisation bound the
/// fixed path cannot hold (an exported checkpoint with such a weight used to give a blob
/// infer-core then rejected).
#[test]
fn the_writer_refuses_values_beyond_the_fixed_range() {
    struct Big(SyntheticSource, SourceTensor);
    impl TensorSource for Big {
        fn get(&self, t: SourceTensor, i: usize) -> f32 {
            if t == self.1 && i == 0 {
                1e6
            } else {
                self.0.get(t, i)
            }
        }
    }
    let spec = small_spec(false);
    for t in [
        SourceTensor::Weight(5),
        SourceTensor::ObsMax,
        SourceTensor::ActMin,
    ] {
        let mut b = vec![0u8; blob_len(&spec).expect("len")];
        let e = write_blob(&spec, &Big(SyntheticSource::new(spec, 1), t), &mut b).unwrap_err();
        assert!(matches!(e, WriteError::OutOfRange(_)), "{t:?}: {e:?}");
    }
}
