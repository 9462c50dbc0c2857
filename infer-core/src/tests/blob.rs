//! The blob format and its validation: round trip and reproducibility, borrowed weights,
//! every single-byte corruption and every truncation rejected, header edits behind a valid
//! checksum caught, random resealed corruptions never panicking, and bad `act` inputs
//! returned as errors. Not for what a valid blob computes (see the other test files).

use std::vec;

use super::fixtures::{blob_of, obs_of, run, small_spec, synthetic_blob, three_specs, to_fixed};
use crate::synthetic::SyntheticSource;
use crate::*;

#[test]
fn blob_round_trip_keeps_the_spec_and_is_reproducible() {
    for spec in three_specs() {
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
    let blob = synthetic_blob(&spec, 1);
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
    let blob = synthetic_blob(&spec, 9);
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
    let blob = synthetic_blob(&spec, 9);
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
    let blob = synthetic_blob(&spec, 2);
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
        let mut b = synthetic_blob(&spec, 5);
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
    let blob = synthetic_blob(&spec, 2);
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
    let blob = synthetic_blob(&fixed_only, 2);
    let model = Model::from_bytes(&blob).expect("valid");
    let mut ws = Workspace::new(&mut values, &mut spikes);
    assert_eq!(
        act(&model, &obs, opts, &mut ws, &mut counts, &mut out),
        Err(ActError::NoF32Weights)
    );
    assert!(blob.len() < synthetic_blob(&spec, 2).len());
}

#[test]
fn snapping_puts_the_f32_weights_on_the_quantized_grid_and_leaves_the_fixed_path() {
    let rd = |b: &[u8], i: usize| {
        f32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]])
    };
    for bits in [8u8, 16] {
        let mut spec = small_spec(false);
        spec.weight_bits = bits;
        let orig = synthetic_blob(&spec, 5);
        let mut snapped = orig.clone();
        snap_f32_to_weight_grid(&mut snapped).expect("a valid blob with f32 weights");
        let (a, b) = (
            Model::from_bytes(&orig).unwrap(),
            Model::from_bytes(&snapped).unwrap(),
        );
        let size = usize::from(bits / 8);
        let mut moved = 0;
        for l in 0..spec.layer_count() {
            let (va, vb) = (a.layer_view(l), b.layer_view(l));
            assert_eq!(va.w_q, vb.w_q, "layer {l}: quantized weights kept");
            assert_eq!(va.b_f32, vb.b_f32, "layer {l}: biases kept");
            let g = va.geom;
            for i in 0..va.w_f32.len() / 4 {
                let o = if g.synaptic {
                    i % g.fan_out
                } else {
                    i / g.fan_in
                };
                // An 8-bit row's grid step is m · 2^−(frac + 7), a 16-bit row's 2^−frac.
                let step = match va.row_mul(o) {
                    Some(m) => f64::from(m) / f64::from(1u32 << (va.w_frac[o] + 7)),
                    None => 1.0 / f64::from(1u32 << va.w_frac[o]),
                };
                let q = match size {
                    1 => f64::from(va.w_q[i] as i8),
                    _ => f64::from(i16::from_le_bytes([va.w_q[2 * i], va.w_q[2 * i + 1]])),
                };
                let (before, after) = (f64::from(rd(va.w_f32, i)), f64::from(rd(vb.w_f32, i)));
                assert_eq!(
                    after.to_bits(),
                    (q * step).to_bits(),
                    "layer {l}, element {i}: on the grid"
                );
                assert!(
                    (after - before).abs() <= 0.5 * step + 1e-12,
                    "layer {l}, element {i}: the nearest grid point"
                );
                moved += usize::from(after.to_bits() != before.to_bits());
            }
        }
        assert!(
            moved > 0,
            "the synthetic weights are not on the grid to begin with"
        );
        // The fixed path reads none of the f32 weights: the same chunk to the bit.
        let obs = to_fixed(&obs_of(&spec, 3));
        let (ra, rb) = (
            run(&a, &obs, 9, NoiseMode::MeanPath),
            run(&b, &obs, 9, NoiseMode::MeanPath),
        );
        assert_eq!(ra.out, rb.out);
    }
    // A flight blob has no f32 weights to snap.
    let mut spec = small_spec(false);
    spec.has_f32 = false;
    let mut flight = synthetic_blob(&spec, 5);
    assert!(snap_f32_to_weight_grid(&mut flight).is_err());
    // A 32-bit blob's two planes are finer than f32: refused, the bytes left as they were.
    let mut spec = small_spec(false);
    spec.weight_bits = 32;
    let wide = synthetic_blob(&spec, 5);
    let mut copy = wide.clone();
    assert!(snap_f32_to_weight_grid(&mut copy).is_err());
    assert_eq!(copy, wide);
}

#[test]
fn eight_bit_rows_use_the_whole_range_and_are_version_4() {
    let mut spec = small_spec(false);
    spec.weight_bits = 8;
    let blob = synthetic_blob(&spec, 4);
    assert_eq!(u16::from_le_bytes([blob[8], blob[9]]), 4);
    let m = Model::from_bytes(&blob).expect("valid");
    let (mut err_mul, mut err_pow2, mut rows) = (0.0f64, 0.0f64, 0);
    for l in 0..spec.layer_count() {
        let v = m.layer(l).expect("layer");
        let g = v.geom;
        assert_eq!(
            v.w_mul.len(),
            2 * g.fan_out,
            "layer {l}: one multiplier per row"
        );
        for o in 0..g.fan_out {
            let idx = |j: usize| {
                if g.synaptic {
                    j * g.fan_out + o
                } else {
                    o * g.fan_in + j
                }
            };
            let w = |j: usize| f64::from(crate::kernels::f32s(v.w_f32).nth(idx(j)).unwrap());
            let a = (0..g.fan_in).fold(0.0f64, |x, j| x.max(w(j).abs()));
            if a == 0.0 {
                continue;
            }
            let mul = f64::from(v.row_mul(o).expect("an 8-bit row's multiplier"));
            let f = i32::from(v.w_frac[o]);
            let qmax = (0..g.fan_in)
                .map(|j| (v.w_q[idx(j)] as i8).unsigned_abs())
                .max();
            assert!(
                qmax >= Some(125),
                "layer {l} row {o}: largest |q| {qmax:?} of 127"
            );
            for j in 0..g.fan_in {
                let q = f64::from(v.w_q[idx(j)] as i8);
                err_mul += (q * mul / f64::from(1u32 << (f + 7)) - w(j)).abs();
                // The power-of-two grid of format 3: round(w · 2^frac).
                let step = 1.0 / f64::from(1u32 << f);
                err_pow2 += ((w(j) / step).round() * step - w(j)).abs();
            }
            rows += 1;
        }
    }
    assert!(rows > 0);
    // The multiplier spends the half of the i8 range a power of two leaves unused: the
    // mean rounding error falls by about a third (uniform weights: 2^−0.5 … 1 of it).
    assert!(
        err_mul < 0.85 * err_pow2,
        "rounding error with multipliers {err_mul:.4e}, powers of two {err_pow2:.4e}"
    );
    // 16- and 32-bit blobs stay version 3 without multipliers.
    for bits in [16u8, 32] {
        let mut s = small_spec(false);
        s.weight_bits = bits;
        let b = synthetic_blob(&s, 4);
        assert_eq!(u16::from_le_bytes([b[8], b[9]]), 3, "{bits}-bit blob");
        let m = Model::from_bytes(&b).expect("valid");
        assert!((0..s.layer_count()).all(|l| m.layer(l).unwrap().w_mul.is_empty()));
    }
}

#[test]
fn a_version_or_row_multiplier_out_of_place_is_refused() {
    let mut spec = small_spec(false);
    spec.weight_bits = 8;
    spec.has_f32 = false;
    let blob = synthetic_blob(&spec, 6);
    // An 8-bit blob labelled version 3 (the layout without multipliers).
    let mut b = blob.clone();
    b[8..10].copy_from_slice(&3u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        Model::from_bytes(&b).err(),
        Some(ModelError::UnsupportedVersion(3))
    );
    // A 16-bit blob labelled version 4.
    let mut s16 = spec;
    s16.weight_bits = 16;
    let mut b = synthetic_blob(&s16, 6);
    b[8..10].copy_from_slice(&4u16.to_le_bytes());
    reseal(&mut b);
    assert_eq!(
        Model::from_bytes(&b).err(),
        Some(ModelError::UnsupportedVersion(4))
    );
    // Multipliers 0 and 129 in a flight blob (no f32 copy to check the rows against).
    let at = {
        let m = Model::from_bytes(&blob).expect("valid");
        m.layer(1).unwrap().w_mul.as_ptr() as usize - blob.as_ptr() as usize
    };
    for bad in [0u16, 129, u16::MAX] {
        let mut b = blob.clone();
        b[at..at + 2].copy_from_slice(&bad.to_le_bytes());
        reseal(&mut b);
        assert_eq!(
            Model::from_bytes(&b).err(),
            Some(ModelError::BadValue("row multiplier outside 1 ..= 128")),
            "multiplier {bad}"
        );
    }
}
