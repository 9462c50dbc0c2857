//! The spike-driven kernels run all SNN timesteps of a layer at once (layer-major) and add
//! the active rows in groups; these tests hold them to plain loops (one timestep, one row
//! at a time, each output summed in input order), bit for bit, on both paths and for i8
//! and i16 weights, with multi-level spike counts (the residual stream's) and with their
//! counters.

use std::vec;
use std::vec::Vec;

use super::fixtures::synthetic_blob;
use crate::backend::{Backend, F32, Fixed};
use crate::rng::SplitMix64;
use crate::*;

/// Seeded spike counts in 0..=`max` for `t` timesteps of `n` inputs, about a third zero.
fn counts(t: usize, n: usize, max: u64, seed: u64) -> Vec<u8> {
    let mut r = SplitMix64::new(seed);
    (0..t * n)
        .map(|_| {
            let v = r.next_u64();
            if v.is_multiple_of(3) {
                0
            } else {
                ((v >> 8) % (max + 1)) as u8
            }
        })
        .collect()
}

/// All timesteps in one call against the plain loop per timestep: the same outputs (bits),
/// the same layer counters, ACs per timestep = spikes × fan-out.
fn same_as_per_timestep<B: Plain>(m: &Model<'_>, layer: usize, t: usize, seed: u64)
where
    B::V: PartialEq + core::fmt::Debug,
{
    let geom = m.spec().layer(layer);
    let (fi, n) = (geom.fan_in, geom.fan_out);
    let spikes = counts(t, fi, 3, seed);
    let mut all = vec![B::V::default(); t * n];
    let mut c_all = LayerCounts::default();
    let mut acs_all = vec![0u64; t];
    let mut lo = vec![B::V::default(); if m.spec().weight_bits == 32 { t * n } else { 0 }];
    B::synaptic(
        m,
        layer,
        &spikes,
        &mut all,
        &mut lo,
        &mut c_all,
        &mut acs_all,
    );
    // A 32-bit blob's fixed path adds every active row of both weight planes.
    let planes = if m.spec().weight_bits == 32 && B::FIXED {
        2
    } else {
        1
    };
    let mut c_one = LayerCounts::default();
    for tau in 0..t {
        let s = &spikes[tau * fi..(tau + 1) * fi];
        let one = B::plain(m, layer, s, &mut c_one);
        assert_eq!(
            &all[tau * n..(tau + 1) * n],
            &one[..],
            "layer {layer}, τ {tau}"
        );
        let total: u64 = s.iter().map(|&v| u64::from(v)).sum();
        assert_eq!(
            acs_all[tau],
            planes * total * n as u64,
            "ACs of τ {tau} are spikes × fan-out (per weight plane)"
        );
    }
    assert_eq!(c_all, c_one);
}

/// The plain loop of one timestep: every active row added on its own, in input order.
trait Plain: Backend {
    /// The integer path (whose 32-bit blobs run two weight planes).
    const FIXED: bool;
    fn plain(m: &Model<'_>, layer: usize, s: &[u8], c: &mut LayerCounts) -> Vec<Self::V>;
}

/// The counters of one timestep as the kernels keep them.
fn count(s: &[u8], n: usize, c: &mut LayerCounts) {
    let total: u64 = s.iter().map(|&v| u64::from(v)).sum();
    c.acs += total * n as u64;
    c.spikes_in += total;
}

impl Plain for F32 {
    const FIXED: bool = false;
    fn plain(m: &Model<'_>, layer: usize, s: &[u8], c: &mut LayerCounts) -> Vec<f32> {
        let l = m.layer_view(layer);
        let n = l.geom.fan_out;
        let mut out = vec![0.0f32; n];
        for (&k, row) in s.iter().zip(l.w_f32.chunks_exact(4 * n)) {
            for _ in 0..k {
                for (o, w) in out.iter_mut().zip(row.chunks_exact(4)) {
                    *o += f32::from_le_bytes([w[0], w[1], w[2], w[3]]);
                }
            }
        }
        for (o, b) in out.iter_mut().zip(l.b_f32.chunks_exact(4)) {
            *o += f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        count(s, n, c);
        crate::kernels::finish_f32(l, m.spec().ln_eps, &mut out, c);
        out
    }
}

impl Plain for Fixed {
    const FIXED: bool = true;
    fn plain(m: &Model<'_>, layer: usize, s: &[u8], c: &mut LayerCounts) -> Vec<I8F24> {
        let l = m.layer_view(layer);
        let n = l.geom.fan_out;
        let size = if m.spec().weight_bits == 8 { 1 } else { 2 };
        let sums = |plane: &[u8], size: usize| {
            let mut acc = vec![0i32; n];
            for (&k, row) in s.iter().zip(plane.chunks_exact(size * n)) {
                for _ in 0..k {
                    for (a, w) in acc.iter_mut().zip(row.chunks_exact(size)) {
                        *a += match w {
                            [b] => i32::from(*b as i8),
                            [lo, hi] => i32::from(i16::from_le_bytes([*lo, *hi])),
                            _ => unreachable!(),
                        };
                    }
                }
            }
            acc.into_iter()
                .map(I8F24::from_bits)
                .collect::<Vec<I8F24>>()
        };
        let mut out = sums(l.w_q, size);
        count(s, n, c);
        if l.w_lo.is_empty() {
            crate::kernels::finish_synaptic_q(l, m.fixed.ln_eps, &mut out, c);
        } else {
            let lo = sums(l.w_lo, 2);
            crate::kernels::finish_synaptic_planes(l, m.fixed.ln_eps, &mut out, &lo, c);
            let total: u64 = s.iter().map(|&v| u64::from(v)).sum();
            c.acs += total * n as u64;
        }
        out
    }
}

#[test]
fn all_timesteps_at_once_equal_one_timestep_at_a_time() {
    for bits in [8u8, 16, 32] {
        let mut spec = super::fixtures::small_spec(false);
        spec.weight_bits = bits;
        spec.has_f32 = true;
        let blob = synthetic_blob(&spec, 21);
        let m = Model::from_bytes(&blob).expect("valid blob");
        // The block layers (5 … 8 for two blocks); 1, 3 and 16 timesteps.
        for layer in 5..9 {
            for (t, seed) in [(1usize, 1u64), (3, 2), (crate::spec::MAX_T, 3)] {
                same_as_per_timestep::<Fixed>(&m, layer, t, seed + 10 * layer as u64);
                same_as_per_timestep::<F32>(&m, layer, t, seed + 10 * layer as u64);
            }
        }
    }
}
