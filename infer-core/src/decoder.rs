//! The SNN's read-out executed as accumulations over spike counts, on both numeric paths.
//!
//! What it is for: the decoder `ε̂ = W_out z̄ + b` with `z̄ = hsum / T`, where `hsum` is the
//! per-neuron count of (multi-level) spikes on the last residual stream summed over the T
//! timesteps. Instead of forming `z̄` and multiplying it densely (H × A MACs per step), each
//! output row adds its weight `w[o][j]` once per unit of `hsum[j]` (zero counts cost
//! nothing) and divides the row's sum by T once at the end. The decoder weights keep their
//! dense `[out][in]` layout, so a row's weights are read contiguously. What it is not for:
//! the ANN's dense decoder (that is `kernels::dense_*`) or the block synapses.
//!
//! Counting: a count c on an input adds that input's weight to every one of the fan-out
//! rows c times, so the layer counts `c · fan_out` ACs and `c` input spikes, exactly as the
//! block synapses do.
//!
//! Fixed point: the row sum of raw weights is exact in i64 (|Σ| ≤ fan-in · T(M+1) · 2¹⁵ <
//! 2³⁴); `Σ · m_o · 2²⁴ / (T · 2^frac_o)` (frac_o: the row's fractional bits, with the
//! multiplier m_o and 7 more bits in an 8-bit blob, m_o = 1 otherwise) is rounded once
//! (half up, as `shr_round` rounds) and the Q8.24 bias added with saturation. This differs
//! from a dense product on `z̄` rounded to Q8.24 only by that rounding of `z̄`, which is
//! avoided.

use fixed::types::I8F24;

use crate::counts::LayerCounts;
use crate::fixed_math::{FRAC, sat32};
use crate::format::LayerView;
use crate::kernels::{W8, W16, WeightBytes, count_row_muls, f32s, i32s, planes, row_frac, row_mul};

/// Adds the input spike total to the counters of the decoder and counts its call.
/// The decoder's counters: every count adds its row once per weight plane (`planes`).
fn count(l: &LayerView<'_>, hsum: &[u8], planes: usize, c: &mut LayerCounts) {
    let total: u64 = hsum.iter().map(|&s| u64::from(s)).sum();
    c.acs += total * (l.geom.fan_out * planes) as u64;
    c.spikes_in += total;
    c.calls += 1;
}

/// `out[o] = (1/T) Σ_j hsum[j] · W[o][j] + b[o]`, f32, the sum taken as repeated adds.
pub(crate) fn spike_decoder_f32(
    l: &LayerView<'_>,
    t: usize,
    hsum: &[u8],
    out: &mut [f32],
    c: &mut LayerCounts,
) {
    let n = l.geom.fan_in;
    let inv_t = 1.0 / t.max(1) as f32;
    for ((o, row), b) in out
        .iter_mut()
        .zip(l.w_f32.chunks_exact(4 * n))
        .zip(f32s(l.b_f32))
    {
        let mut acc = 0.0f32;
        for (&s, w) in hsum.iter().zip(f32s(row)) {
            for _ in 0..s {
                acc += w;
            }
        }
        *o = acc * inv_t + b;
    }
    count(l, hsum, 1, c);
}

/// Σ_j hsum[j] · w_j over one row of `W::SIZE`-byte weights (each count adds its weight
/// that many times).
#[inline(always)]
fn row_sum<W: WeightBytes>(hsum: &[u8], row: &[u8]) -> i64 {
    let mut acc = 0i64;
    for (&s, w) in hsum.iter().zip(row.chunks_exact(W::SIZE)) {
        let w = i64::from(W::get(w));
        for _ in 0..s {
            acc += w;
        }
    }
    acc
}

fn spike_decoder_q_impl<W: WeightBytes>(
    l: &LayerView<'_>,
    t: usize,
    hsum: &[u8],
    out: &mut [I8F24],
) {
    let n = l.geom.fan_in;
    for (r, ((o, row), b)) in out
        .iter_mut()
        .zip(l.w_q.chunks_exact(W::SIZE * n))
        .zip(i32s(l.b_q))
        .enumerate()
    {
        // T ≤ 16 and frac ≤ 24 (31 with a row multiplier): the divisor is below 2^36.
        let den = (t.max(1) as i64) << row_frac(l, r);
        // i8 weights with a multiplier: |acc| < 2^23 · 2^7, so acc · 2^24 < 2^54.
        let acc = row_sum::<W>(hsum, row) * row_mul(l, r);
        let lo = l.w_lo.get(r * 2 * n..(r + 1) * 2 * n).unwrap_or(&[]);
        let q = if lo.is_empty() {
            // |acc| < 2^34, so acc · 2^24 < 2^58.
            ((acc << FRAC) + den / 2).div_euclid(den)
        } else {
            // Both planes in units of 2^−(frac + 15): |total| < 2^50, · 2^9 < 2^59.
            let total = (acc << 15) + row_sum::<W16>(hsum, lo);
            ((total << (FRAC - 15)) + den / 2).div_euclid(den)
        };
        *o = I8F24::from_bits(sat32(q + i64::from(b)));
    }
}

/// `out[o] = (1/T) Σ_j hsum[j] · W[o][j] + b[o]`, integer-only.
pub(crate) fn spike_decoder_q(
    l: &LayerView<'_>,
    bits8: bool,
    t: usize,
    hsum: &[u8],
    out: &mut [I8F24],
    c: &mut LayerCounts,
) {
    if bits8 {
        spike_decoder_q_impl::<W8>(l, t, hsum, out);
    } else {
        spike_decoder_q_impl::<W16>(l, t, hsum, out);
    }
    count(l, hsum, planes(l), c);
    count_row_muls(l, out.len(), c);
}
