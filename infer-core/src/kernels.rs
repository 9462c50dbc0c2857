//! Layer kernels of both numeric paths over a validated model's borrowed tensors: dense
//! (MAC) and spike-driven (AC) products with bias, LayerNorm, Mish, LIF, and the small
//! per-element maps (normalisation, sampler step, SDLI gate). Each kernel increments the
//! counters for the work it executes. Not for the order of layers (see `forward`).
//!
//! Slices passed in have the lengths the validated geometry implies; the kernels zip
//! them, so a shorter slice would only shorten the loop, never index out of bounds.

use fixed::types::I8F24;

use crate::counts::LayerCounts;
use crate::fixed_math::{
    FRAC, LnEps, LnStats, ONE, WIDE, mish_q, mul_q, rescale, sat32, shr_round, sigmoid_q,
};
use crate::format::LayerView;
use crate::spec::MAX_T;

#[inline]
fn f32_at(c: &[u8]) -> f32 {
    f32::from_le_bytes([c[0], c[1], c[2], c[3]])
}

#[inline]
fn i32_at(c: &[u8]) -> i32 {
    i32::from_le_bytes([c[0], c[1], c[2], c[3]])
}

/// Iterates the f32 values of a little-endian byte tensor.
pub(crate) fn f32s(b: &[u8]) -> impl Iterator<Item = f32> + '_ {
    b.chunks_exact(4).map(f32_at)
}

/// Iterates the i32 values of a little-endian byte tensor.
pub(crate) fn i32s(b: &[u8]) -> impl Iterator<Item = i32> + '_ {
    b.chunks_exact(4).map(i32_at)
}

// ---------------------------------------------------------------- f32 path

/// Mish in f32: x · tanh(softplus(x)), softplus taken as x above 20.
#[inline]
pub(crate) fn mish_f32(x: f32) -> f32 {
    let sp = if x > 20.0 {
        x
    } else {
        libm::log1pf(libm::expf(x))
    };
    x * libm::tanhf(sp)
}

/// `out = W x + b` (then Mish or LayerNorm as the layer says), dense, f32.
pub(crate) fn dense_f32(
    l: &LayerView<'_>,
    eps: f32,
    x: &[f32],
    out: &mut [f32],
    c: &mut LayerCounts,
) {
    dense_part_f32(l, Cols::all(l.geom.fan_in), x, out, c);
    finish_f32(l, eps, out, c);
}

/// Which input columns of a dense layer a partial product covers, and whether it adds
/// the bias. The SDLI path splits the input projection into its static part (x, e_k and
/// the bias, once per denoising step) and its state part (e_s, once per SNN timestep).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Cols {
    pub(crate) start: usize,
    pub(crate) len: usize,
    pub(crate) bias: bool,
}

impl Cols {
    /// Every one of `fan_in` columns, with the bias: the whole product.
    pub(crate) const fn all(fan_in: usize) -> Self {
        Self {
            start: 0,
            len: fan_in,
            bias: true,
        }
    }
}

/// `out = W[:, cols] x (+ b)`, f32, without the Mish/LayerNorm that follow the layer.
pub(crate) fn dense_part_f32(
    l: &LayerView<'_>,
    cols: Cols,
    x: &[f32],
    out: &mut [f32],
    c: &mut LayerCounts,
) {
    let n = l.geom.fan_in;
    let (c0, c1) = (4 * cols.start, 4 * (cols.start + cols.len));
    let rows = crate::simd::widest(
        #[inline(always)]
        || {
            let mut rows = 0;
            let z = out
                .iter_mut()
                .zip(l.w_f32.chunks_exact(4 * n))
                .zip(f32s(l.b_f32));
            for ((o, row), b) in z {
                let row = row.get(c0..c1).unwrap_or(&[]);
                let bias = if cols.bias { b } else { 0.0 };
                *o = dot8_f32(row, x) + bias;
                rows += 1;
            }
            rows
        },
    );
    c.macs += (rows * cols.len) as u64;
}

/// The dot product of a little-endian f32 row and `x` in eight partial sums (lane i takes
/// the terms i, i + 8, …), so it vectorises at any width without reassociating a sum, and
/// a fixed tree of the lanes plus the tail.
#[inline(always)]
fn dot8_f32(row: &[u8], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let mut wc = row.chunks_exact(32);
    let mut xc = x.chunks_exact(8);
    for (w8, x8) in (&mut wc).zip(&mut xc) {
        for ((a, w), xi) in acc.iter_mut().zip(w8.chunks_exact(4)).zip(x8) {
            *a += f32_at(w) * xi;
        }
    }
    let mut tail = 0.0f32;
    for (w, xi) in wc.remainder().chunks_exact(4).zip(xc.remainder()) {
        tail += f32_at(w) * xi;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// Adds the spike total of `spikes` times `per_spike` to the counters and returns the ACs
/// it added: a count c on an input adds that input's row c times, c · fan_out accumulates
/// per weight plane, so `per_spike` is fan_out times the planes.
#[inline(always)]
fn count_synaptic(spikes: &[u8], per_spike: usize, c: &mut LayerCounts) -> u64 {
    let total: u64 = spikes.iter().map(|&s| u64::from(s)).sum();
    let acs = total * per_spike as u64;
    c.acs += acs;
    c.spikes_in += total;
    acs
}

/// Active rows waiting to be added, per SNN timestep, as input indices (fan-in ≤ 2^12 fits
/// a u16; 144 bytes of stack with the lengths, where slices would take 512 on a 32-bit target): the
/// spike-driven products add them four at a time (four weight streams in flight, a quarter
/// of the accumulator loads and stores), and the layer-major order lets one loaded row
/// serve every timestep it is active in while it is still in the nearest cache.
struct Pending {
    rows: [[u16; 4]; MAX_T],
    len: [u8; MAX_T],
}

impl Pending {
    /// Queues input `j` for timestep `tau`; returns the four queued inputs when that makes
    /// four.
    #[inline(always)]
    fn push(&mut self, tau: usize, j: u16) -> Option<[u16; 4]> {
        let (Some(q), Some(n)) = (self.rows.get_mut(tau), self.len.get_mut(tau)) else {
            return None;
        };
        if let Some(slot) = q.get_mut(usize::from(*n)) {
            *slot = j;
        }
        *n += 1;
        if *n == 4 {
            *n = 0;
            Some(*q)
        } else {
            None
        }
    }

    /// The inputs still queued for timestep `tau`, in order.
    fn rest(&self, tau: usize) -> &[u16] {
        match (self.rows.get(tau), self.len.get(tau)) {
            (Some(q), Some(&n)) => q.get(..usize::from(n)).unwrap_or(&[]),
            _ => &[],
        }
    }
}

/// Visits the active rows of a spike-driven product over `t` timesteps in layer-major
/// order: for every block of 64 inputs (ascending), every timestep τ (ascending) and every
/// input j of the block (ascending), row j of `w` (`row_len` bytes each) is queued c
/// times, c = `spikes[τ·fan_in + j]`; `add(τ, rows)` adds a group of four rows to
/// timestep τ's output, and at the end the fewer that are left. Each output of each
/// timestep therefore receives its inputs in ascending order, as a one-timestep loop
/// would.
#[inline(always)]
fn for_active_rows<'a>(
    w: &'a [u8],
    row_len: usize,
    spikes: &[u8],
    fan_in: usize,
    t: usize,
    mut add: impl FnMut(usize, &[&'a [u8]]),
) {
    let row = |j: u16| {
        let at = usize::from(j) * row_len;
        w.get(at..at + row_len).unwrap_or(&[])
    };
    let mut pend = Pending {
        rows: [[0; 4]; MAX_T],
        len: [0; MAX_T],
    };
    // The stride of `spikes` is `fan_in`; the rows visited stop at the weights' end.
    let rows_n = fan_in
        .min(w.len() / row_len.max(1))
        .min(usize::from(u16::MAX));
    // Blocks of 64 inputs: per timestep a bit mask of the active ones (built without a
    // branch on the random spike data), then its set bits in ascending order. The rows of
    // one block serve every timestep while they are in the nearest cache.
    let mut base = 0;
    while base < rows_n {
        let len = (rows_n - base).min(64);
        for tau in 0..t {
            let at = tau * fan_in + base;
            let s = spikes.get(at..at + len).unwrap_or(&[]);
            let mut mask = 0u64;
            for (i, &c) in s.iter().enumerate() {
                mask |= u64::from(c != 0) << i;
            }
            while mask != 0 {
                let i = mask.trailing_zeros() as usize;
                mask &= mask - 1;
                let j = (base + i) as u16;
                for _ in 0..s.get(i).copied().unwrap_or(0) {
                    if let Some(four) = pend.push(tau, j) {
                        add(tau, &four.map(row));
                    }
                }
            }
        }
        base += len;
    }
    for tau in 0..t {
        let rest = pend.rest(tau);
        let mut rows: [&[u8]; 3] = [&[]; 3];
        for (r, &j) in rows.iter_mut().zip(rest) {
            *r = row(j);
        }
        add(tau, rows.get(..rest.len()).unwrap_or(&[]));
    }
}

/// Adds a group of active rows (`size`-byte entries) to `o`, one row after the other per
/// output: o ← add(…add(add(o, a), b)…), the order a one-row-at-a-time loop has, so the f32
/// path keeps its bits; four rows go through one pass over `o`.
#[inline(always)]
fn add_rows<E: Copy>(o: &mut [E], r: &[&[u8]], size: usize, add: impl Fn(E, &[u8]) -> E) {
    if let [a, b, c, d] = r {
        let z = a
            .chunks_exact(size)
            .zip(b.chunks_exact(size))
            .zip(c.chunks_exact(size).zip(d.chunks_exact(size)));
        for (o, ((a, b), (c, d))) in o.iter_mut().zip(z) {
            *o = add(add(add(add(*o, a), b), c), d);
        }
    } else {
        for row in r {
            for (o, w) in o.iter_mut().zip(row.chunks_exact(size)) {
                *o = add(*o, w);
            }
        }
    }
}

/// Timestep `tau`'s output of `n` values in `out`, empty past its end.
fn timestep<V>(out: &mut [V], tau: usize, n: usize) -> &mut [V] {
    out.get_mut(tau * n..(tau + 1) * n).unwrap_or(&mut [])
}

/// Counts the product of every timestep (`planes` weight planes, each adding every active
/// row) and runs `finish(τ, output, counters)` on its output; `acs[τ]` grows by the ACs of
/// timestep τ.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn finish_timesteps<V>(
    spikes: &[u8],
    fan_in: usize,
    out: &mut [V],
    fan_out: usize,
    planes: usize,
    c: &mut LayerCounts,
    acs: &mut [u64],
    mut finish: impl FnMut(usize, &mut [V], &mut LayerCounts),
) {
    let per_tau = spikes
        .chunks_exact(fan_in)
        .zip(out.chunks_exact_mut(fan_out));
    for (tau, ((s, o), a)) in per_tau.zip(acs.iter_mut()).enumerate() {
        *a += count_synaptic(s, fan_out * planes, c);
        finish(tau, o, c);
    }
}

/// `out_τ = Σ_j spikes_τ[j] · W[j, :] + b` (then LayerNorm) for every SNN timestep τ of
/// `spikes` (`t` vectors of fan-in counts, τ-major) into `out` (`t` vectors of fan-out),
/// spike-driven, f32. A spike count c adds the row c times: c · fan_out accumulates. Every
/// output's sum runs over the inputs in ascending order, then the bias is added, as a
/// plain loop per timestep would do it: the grouping changes no bit. `acs[τ]` grows by the
/// ACs of timestep τ.
pub(crate) fn synaptic_f32(
    l: &LayerView<'_>,
    eps: f32,
    spikes: &[u8],
    out: &mut [f32],
    c: &mut LayerCounts,
    acs: &mut [u64],
) {
    let (fi, n) = (l.geom.fan_in, l.geom.fan_out);
    let t = acs.len().min(out.len() / n.max(1)).min(MAX_T);
    out.fill(0.0);
    crate::simd::widest(
        #[inline(always)]
        || {
            for_active_rows(l.w_f32, 4 * n, spikes, fi, t, |tau, r| {
                add_rows(timestep(out, tau, n), r, 4, |o, w| o + f32_at(w));
            });
        },
    );
    finish_timesteps(spikes, fi, out, n, 1, c, acs, |_, o, c| {
        for (o, b) in o.iter_mut().zip(f32s(l.b_f32)) {
            *o += b;
        }
        finish_f32(l, eps, o, c);
    });
}

/// What follows every weighted layer on either path: the call is counted, then Mish
/// and/or LayerNorm run as the layer's geometry says, each counting the elements it
/// touches. The arithmetic is the path's own (`mish`, `layer_norm`).
fn finish<V: Copy>(
    l: &LayerView<'_>,
    out: &mut [V],
    c: &mut LayerCounts,
    mish: impl Fn(V) -> V,
    layer_norm: impl FnOnce(&mut [V]),
) {
    c.calls += 1;
    if l.geom.mish {
        for o in out.iter_mut() {
            *o = mish(*o);
        }
        c.activation_evals += out.len() as u64;
    }
    if l.geom.layer_norm {
        layer_norm(out);
        c.layernorm_elems += out.len() as u64;
    }
}

/// The Mish or LayerNorm after a dense or synaptic layer, f32 (called directly after a
/// product computed in parts).
pub(crate) fn finish_f32(l: &LayerView<'_>, eps: f32, out: &mut [f32], c: &mut LayerCounts) {
    finish(l, out, c, mish_f32, |x| {
        layer_norm_f32(l.ln_f32.0, l.ln_f32.1, eps, x)
    });
}

/// LayerNorm with population variance, in place.
pub(crate) fn layer_norm_f32(gain: &[u8], shift: &[u8], eps: f32, x: &mut [f32]) {
    let n = x.len().max(1) as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let r = 1.0 / libm::sqrtf(var + eps);
    for ((v, g), b) in x.iter_mut().zip(f32s(gain)).zip(f32s(shift)) {
        *v = (*v - mean) * r * g + b;
    }
}

/// One LIF update: u ← βu + I; spike where u ≥ threshold, soft reset by subtracting it.
pub(crate) fn lif_f32(
    beta: f32,
    thr: f32,
    u: &mut [f32],
    input: &[f32],
    spikes: &mut [u8],
    c: &mut LayerCounts,
) {
    let mut fired = 0u64;
    for ((u, i), s) in u.iter_mut().zip(input).zip(spikes.iter_mut()) {
        let v = beta * *u + i;
        let spike = v >= thr;
        *u = if spike { v - thr } else { v };
        *s = u8::from(spike);
        fired += u64::from(spike);
    }
    c.neuron_updates += u.len() as u64;
    c.spikes_out += fired;
}

// ---------------------------------------------------------------- fixed path

/// Reads quantized weights: i8 or i16 little-endian.
pub(crate) trait WeightBytes {
    const SIZE: usize;
    fn get(b: &[u8]) -> i32;
}
pub(crate) struct W8;
pub(crate) struct W16;
impl WeightBytes for W8 {
    const SIZE: usize = 1;
    #[inline]
    fn get(b: &[u8]) -> i32 {
        i32::from(b[0] as i8)
    }
}
impl WeightBytes for W16 {
    const SIZE: usize = 2;
    #[inline]
    fn get(b: &[u8]) -> i32 {
        i32::from(i16::from_le_bytes([b[0], b[1]]))
    }
}

/// Fractional bits of output row `o`'s accumulator once multiplied by [`row_mul`]: the
/// row's stored count (validated ≤ 24), plus 7 in an 8-bit blob, whose rows carry a
/// multiplier (so ≤ 31).
#[inline]
pub(crate) fn row_frac(l: &LayerView<'_>, o: usize) -> u32 {
    let f = u32::from(l.w_frac.get(o).copied().unwrap_or(0)).min(crate::format::MAX_WEIGHT_FRAC);
    if l.w_mul.is_empty() {
        f
    } else {
        f + crate::format::ROW_MUL_BITS
    }
}

/// The multiplier of output row `o` (1 without multipliers; validated 1 ..= 128): the raw
/// integer sum of a row times this is in units of 2^−[`row_frac`].
#[inline]
pub(crate) fn row_mul(l: &LayerView<'_>, o: usize) -> i64 {
    l.row_mul(o).map_or(1, i64::from)
}

/// The raw i64 accumulator of every output row of `W[:, cols] x (+ b·2^frac_o)`, in
/// Q(24 + frac_o), handed to `emit(row, acc)`.
fn dense_q_acc<W: WeightBytes>(
    l: &LayerView<'_>,
    cols: Cols,
    x: &[I8F24],
    c: &mut LayerCounts,
    mut emit: impl FnMut(usize, i64),
) {
    let n = l.geom.fan_in;
    let (c0, c1) = (W::SIZE * cols.start, W::SIZE * (cols.start + cols.len));
    // Compiled per SIMD level: the baseline x86-64 (SSE2) has no signed 32 × 32 → 64-bit
    // vector multiply, AVX2 has (four lanes).
    let rows = crate::simd::widest(
        #[inline(always)]
        || dense_q_rows::<W>(l, n, c0, c1, cols, x, &mut emit),
    );
    c.macs += (rows * cols.len * planes(l)) as u64;
    count_row_muls(l, rows, c);
}

/// One multiply per output row for the row multipliers of an 8-bit blob (counted as MACs,
/// the operation they are).
#[inline]
pub(crate) fn count_row_muls(l: &LayerView<'_>, rows: usize, c: &mut LayerCounts) {
    if !l.w_mul.is_empty() {
        c.macs += rows as u64;
    }
}

/// Weight planes a layer's products run over: 2 with the residual plane of a 32-bit blob.
#[inline]
pub(crate) fn planes(l: &LayerView<'_>) -> usize {
    if l.w_lo.is_empty() { 1 } else { 2 }
}

/// Σ x_j·w_j over one row of `W::SIZE`-byte weights, in i64 (exact).
#[inline(always)]
fn dot_q<W: WeightBytes>(row: &[u8], x: &[I8F24]) -> i64 {
    // Eight partial sums in independent lanes, so the loop vectorises.
    let mut lanes = [0i64; 8];
    let mut wc = row.chunks_exact(8 * W::SIZE);
    let mut xc = x.chunks_exact(8);
    for (w8, x8) in (&mut wc).zip(&mut xc) {
        for ((l, w), xi) in lanes.iter_mut().zip(w8.chunks_exact(W::SIZE)).zip(x8) {
            *l += i64::from(xi.to_bits()) * i64::from(W::get(w));
        }
    }
    let mut acc: i64 = lanes.iter().sum();
    for (w, xi) in wc.remainder().chunks_exact(W::SIZE).zip(xc.remainder()) {
        acc += i64::from(xi.to_bits()) * i64::from(W::get(w));
    }
    acc
}

/// The rows of [`dense_q_acc`]; returns how many ran.
#[inline(always)]
fn dense_q_rows<W: WeightBytes>(
    l: &LayerView<'_>,
    n: usize,
    c0: usize,
    c1: usize,
    cols: Cols,
    x: &[I8F24],
    emit: &mut impl FnMut(usize, i64),
) -> usize {
    let mut rows = 0;
    // The residual plane (32-bit blobs) is i16 in the layout of `w_q`.
    let lo_cols = (2 * (c0 / W::SIZE), 2 * (c1 / W::SIZE));
    for (o, (row, b)) in l.w_q.chunks_exact(W::SIZE * n).zip(i32s(l.b_q)).enumerate() {
        let row = row.get(c0..c1).unwrap_or(&[]);
        // |x| < 2^31, |w| < 2^15, fan-in ≤ 2^12: |acc| < 2^58, plus the bias < 2^55.
        // i8 weights: |acc| < 2^31 · 2^7 · 2^12 = 2^50, times the row multiplier ≤ 2^7.
        let mut acc = dot_q::<W>(row, x) * row_mul(l, o);
        if !l.w_lo.is_empty() {
            // The residual row is 2^15 finer: |Σ x·r| < 2^31 · 2^14 · 2^12 = 2^57, added
            // once rounded to the first plane's units.
            let at = o * 2 * n;
            let lo = l.w_lo.get(at + lo_cols.0..at + lo_cols.1).unwrap_or(&[]);
            acc += shr_round(dot_q::<W16>(lo, x), 15);
        }
        if cols.bias {
            acc += i64::from(b) << row_frac(l, o);
        }
        emit(o, acc);
        rows += 1;
    }
    rows
}

/// Splits an i64 into two words (low, high) for storage in the workspace.
fn store_i64(raw: &mut [I8F24], o: usize, v: i64) {
    if let Some(pair) = raw.get_mut(2 * o..2 * o + 2) {
        pair[0] = I8F24::from_bits(v as i32);
        pair[1] = I8F24::from_bits((v >> 32) as i32);
    }
}

fn load_i64(raw: &[I8F24], o: usize) -> i64 {
    match raw.get(2 * o..2 * o + 2) {
        Some(pair) => (i64::from(pair[1].to_bits()) << 32) | i64::from(pair[0].to_bits() as u32),
        None => 0,
    }
}

fn dense_q_impl<W: WeightBytes>(
    l: &LayerView<'_>,
    cols: Cols,
    x: &[I8F24],
    out: &mut [I8F24],
    c: &mut LayerCounts,
) {
    dense_q_acc::<W>(l, cols, x, c, |o, acc| {
        if let Some(v) = out.get_mut(o) {
            *v = I8F24::from_bits(sat32(shr_round(acc, row_frac(l, o))));
        }
    });
}

/// The static part of a split product: raw accumulators (two words per row) in `raw`.
pub(crate) fn dense_static_q(
    l: &LayerView<'_>,
    bits8: bool,
    cols: Cols,
    x: &[I8F24],
    raw: &mut [I8F24],
    c: &mut LayerCounts,
) {
    if bits8 {
        dense_q_acc::<W8>(l, cols, x, c, |o, acc| store_i64(raw, o, acc));
    } else {
        dense_q_acc::<W16>(l, cols, x, c, |o, acc| store_i64(raw, o, acc));
    }
}

/// The two parts of a split product added in their raw accumulators (integer addition
/// is associative, so this is exactly the unsplit sum), then what follows the layer: a
/// LayerNorm taken straight from the wide sums, or one rounding to Q8.24 and Mish.
pub(crate) fn combine_q(
    l: &LayerView<'_>,
    eps: LnEps,
    a: &[I8F24],
    b: &[I8F24],
    out: &mut [I8F24],
    c: &mut LayerCounts,
) {
    let sum = |o: usize| load_i64(a, o).saturating_add(load_i64(b, o));
    if l.geom.layer_norm {
        let wide = |o: usize| rescale(sum(o), FRAC + row_frac(l, o), WIDE);
        let n = out.len();
        layer_norm_q(l, eps, n, wide, out, c);
    } else {
        for (o, v) in out.iter_mut().enumerate() {
            *v = I8F24::from_bits(sat32(shr_round(sum(o), row_frac(l, o))));
        }
        finish_q(l, eps, out, c);
    }
}

/// `out = W x + b` (then Mish or LayerNorm), dense, integer-only.
pub(crate) fn dense_q(
    l: &LayerView<'_>,
    bits8: bool,
    eps: LnEps,
    x: &[I8F24],
    out: &mut [I8F24],
    c: &mut LayerCounts,
) {
    let cols = Cols::all(l.geom.fan_in);
    if bits8 {
        dense_q_impl::<W8>(l, cols, x, out, c);
    } else {
        dense_q_impl::<W16>(l, cols, x, out, c);
    }
    finish_q(l, eps, out, c);
}

/// The raw sums of a spike-driven product over the timesteps of `spikes` (see
/// [`synaptic_f32`] for the layout), wrapping i32 additions of `W::SIZE`-byte weights.
fn synaptic_q_impl<W: WeightBytes>(
    l: &LayerView<'_>,
    w: &[u8],
    spikes: &[u8],
    t: usize,
    out: &mut [I8F24],
) {
    let (fi, n) = (l.geom.fan_in, l.geom.fan_out);
    // Accumulate raw weights in i32: fan-in ≤ 2^12 inputs with counts ≤ 5 and |w| < 2^15
    // give |acc| < 6.8·10^8 < 2^30 (MAX_WIDTH, MAX_BLOCKS in `spec`). Integer addition is
    // associative, so the grouping of the rows cannot change a sum.
    out.fill(I8F24::ZERO);
    crate::simd::widest(
        #[inline(always)]
        || {
            for_active_rows(w, W::SIZE * n, spikes, fi, t, |tau, r| {
                add_rows(timestep(out, tau, n), r, W::SIZE, |o: I8F24, w| {
                    I8F24::from_bits(o.to_bits().wrapping_add(W::get(w)))
                });
            });
        },
    );
}

/// `out_τ = Σ_j spikes_τ[j] · W[j, :] + b` (then LayerNorm) for every SNN timestep τ of
/// `spikes`, spike-driven, integer-only (layout and counting as in [`synaptic_f32`]). The
/// raw integer sums stay in `out` until the LayerNorm reads them as wide values
/// (`acc · 2^(32 − frac_o) + b · 2^8`, exact) and overwrites each with its result.
#[allow(clippy::too_many_arguments)]
pub(crate) fn synaptic_q(
    l: &LayerView<'_>,
    bits8: bool,
    eps: LnEps,
    spikes: &[u8],
    out: &mut [I8F24],
    lo: &mut [I8F24],
    c: &mut LayerCounts,
    acs: &mut [u64],
) {
    let (fi, n) = (l.geom.fan_in, l.geom.fan_out);
    let t = acs.len().min(out.len() / n.max(1)).min(MAX_T);
    if bits8 {
        synaptic_q_impl::<W8>(l, l.w_q, spikes, t, out);
    } else {
        synaptic_q_impl::<W16>(l, l.w_q, spikes, t, out);
    }
    let planes = planes(l);
    if planes == 2 {
        // A 32-bit blob: the residual plane's sums beside the first plane's (`lo` holds
        // `t` vectors), combined in the wide LayerNorm input.
        synaptic_q_impl::<W16>(l, l.w_lo, spikes, t, lo);
    }
    crate::simd::widest(
        #[inline(always)]
        || {
            finish_timesteps(
                spikes,
                fi,
                out,
                n,
                planes,
                c,
                acs,
                #[inline(always)]
                |tau, o, c| {
                    if planes == 2 {
                        finish_synaptic_planes(l, eps, o, timestep(lo, tau, n), c);
                    } else {
                        finish_synaptic_q(l, eps, o, c);
                    }
                },
            )
        },
    );
}

/// What follows the raw sums of one timestep of a spike-driven product in `out`: the
/// bias and the LayerNorm read from the wide sums, or the bias, rounding and Mish.
#[inline(always)]
pub(crate) fn finish_synaptic_q(
    l: &LayerView<'_>,
    eps: LnEps,
    out: &mut [I8F24],
    c: &mut LayerCounts,
) {
    if l.geom.layer_norm {
        if !l.w_mul.is_empty() {
            // An 8-bit blob: |acc| < 2^22 times m ≤ 2^7, shifted left by 32 − (frac_o + 7)
            // ≥ 1: below 2^54.
            let wide = |o: usize, v: i32| {
                let b = l.b_q.get(4 * o..4 * o + 4).map_or(0, i32_at);
                ((i64::from(v) * row_mul(l, o)) << (WIDE - row_frac(l, o)))
                    + (i64::from(b) << (WIDE - FRAC))
            };
            let n = out.len();
            let stats = LnStats::of(n, |o| out.get(o).map_or(0, |v| wide(o, v.to_bits())), eps);
            apply_ln(l, &stats, out, wide);
            finish_counts(l, n, c);
            count_row_muls(l, n, c);
            return;
        }
        // The wide (Q32) value of each output from its raw sum, its fractional bits and its
        // bias, over zipped slices: |acc| < 2^30 shifted left by 32 − frac_o ≤ 32 is exact
        // and below 2^62 (what `rescale` gives, without its saturation test), the bias
        // below 2^39.
        let wide = |v: &I8F24, (&f, b): (&u8, &[u8])| {
            let sh = WIDE - u32::from(f).min(crate::format::MAX_WEIGHT_FRAC);
            (i64::from(v.to_bits()) << sh) + (i64::from(i32_at(b)) << (WIDE - FRAC))
        };
        let rows = || l.w_frac.iter().zip(l.b_q.chunks_exact(4));
        // Copy-free: the statistics read the sums, the last pass replaces them in order.
        let stats = LnStats::of_values(out.iter().zip(rows()).map(|(v, r)| wide(v, r)), eps);
        let lns = i32s(l.ln_q.0).zip(i32s(l.ln_q.1));
        for ((v, r), (g, b)) in out.iter_mut().zip(rows()).zip(lns) {
            *v = I8F24::from_bits(stats.apply(wide(v, r), g, b));
        }
        finish_counts(l, out.len(), c);
    } else {
        for (o, (v, b)) in out.iter_mut().zip(i32s(l.b_q)).enumerate() {
            let acc = i64::from(v.to_bits()) * row_mul(l, o);
            let q = rescale(acc, row_frac(l, o), FRAC);
            *v = I8F24::from_bits(sat32(q + i64::from(b)));
        }
        count_row_muls(l, out.len(), c);
        finish_q(l, eps, out, c);
    }
}

/// [`finish_synaptic_q`] for a 32-bit blob: output o's wide value is its first plane's sum
/// `hi · 2^(32 − frac_o)`, plus its residual plane's sum `lo · 2^(32 − frac_o − 15)`
/// (rounded to Q32), plus the bias.
#[inline(always)]
pub(crate) fn finish_synaptic_planes(
    l: &LayerView<'_>,
    eps: LnEps,
    out: &mut [I8F24],
    lo: &[I8F24],
    c: &mut LayerCounts,
) {
    let wide = |o: usize, v: i32| {
        let f = row_frac(l, o);
        let r = lo.get(o).map_or(0, |r| i64::from(r.to_bits()));
        let b = l.b_q.get(4 * o..4 * o + 4).map_or(0, i32_at);
        (i64::from(v) << (WIDE - f)) + rescale(r, f + 15, WIDE) + (i64::from(b) << (WIDE - FRAC))
    };
    if l.geom.layer_norm {
        let n = out.len();
        let stats = LnStats::of(n, |o| out.get(o).map_or(0, |v| wide(o, v.to_bits())), eps);
        apply_ln(l, &stats, out, wide);
        finish_counts(l, n, c);
    } else {
        for (o, v) in out.iter_mut().enumerate() {
            *v = I8F24::from_bits(sat32(rescale(wide(o, v.to_bits()), WIDE, FRAC)));
        }
        finish_q(l, eps, out, c);
    }
}

/// The last LayerNorm pass: each `out[o]` replaced by the normalised value of
/// `wide(o, out[o])` times the gain plus the shift.
#[inline(always)]
fn apply_ln(
    l: &LayerView<'_>,
    stats: &LnStats,
    out: &mut [I8F24],
    wide: impl Fn(usize, i32) -> i64,
) {
    for (o, ((v, g), b)) in out
        .iter_mut()
        .zip(i32s(l.ln_q.0))
        .zip(i32s(l.ln_q.1))
        .enumerate()
    {
        *v = I8F24::from_bits(stats.apply(wide(o, v.to_bits()), g, b));
    }
}

/// LayerNorm of the `n` wide values `wide(o)` into `out` (which `wide` does not read).
fn layer_norm_q(
    l: &LayerView<'_>,
    eps: LnEps,
    n: usize,
    wide: impl Fn(usize) -> i64,
    out: &mut [I8F24],
    c: &mut LayerCounts,
) {
    let stats = LnStats::of(n, &wide, eps);
    apply_ln(l, &stats, out, |o, _| wide(o));
    finish_counts(l, out.len(), c);
}

/// The counters of a layer whose LayerNorm ran from wide sums: the call, no Mish (a layer
/// has one or the other), the normalised elements.
fn finish_counts(l: &LayerView<'_>, n: usize, c: &mut LayerCounts) {
    c.calls += 1;
    if l.geom.layer_norm {
        c.layernorm_elems += n as u64;
    }
}

/// The Mish or LayerNorm after a dense or synaptic layer whose output is already rounded
/// to Q8.24 (a LayerNorm here normalises those values, widened exactly).
pub(crate) fn finish_q(l: &LayerView<'_>, eps: LnEps, out: &mut [I8F24], c: &mut LayerCounts) {
    let mish = |v: I8F24| I8F24::from_bits(mish_q(v.to_bits()));
    finish(l, out, c, mish, |x| {
        let n = x.len();
        let widen = |v: i32| i64::from(v) << (WIDE - FRAC);
        let stats = LnStats::of(n, |o| x.get(o).map_or(0, |v| widen(v.to_bits())), eps);
        for ((v, g), b) in x.iter_mut().zip(i32s(l.ln_q.0)).zip(i32s(l.ln_q.1)) {
            *v = I8F24::from_bits(stats.apply(widen(v.to_bits()), g, b));
        }
    });
}

/// One integer LIF update (the membrane saturates instead of wrapping).
pub(crate) fn lif_q(
    beta: i32,
    thr: i32,
    u: &mut [I8F24],
    input: &[I8F24],
    spikes: &mut [u8],
    c: &mut LayerCounts,
) {
    let fired = crate::simd::widest(
        #[inline(always)]
        || {
            let mut fired = 0u64;
            for ((u, i), s) in u.iter_mut().zip(input).zip(spikes.iter_mut()) {
                let v = sat32(mul_q(beta, u.to_bits()) + i64::from(i.to_bits()));
                let spike = v >= thr;
                *u = I8F24::from_bits(if spike { v - thr } else { v });
                *s = u8::from(spike);
                fired += u64::from(spike);
            }
            fired
        },
    );
    c.neuron_updates += u.len() as u64;
    c.spikes_out += fired;
}

/// The SDLI gate of paper Sec. III-B applied to the state `s` at SNN timestep `tau1`
/// (1-based), f32.
pub(crate) fn sdli_f32(p: &crate::spec::SdliParams, tau1: f32, s: &[f32], out: &mut [f32]) {
    let lo = s.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = s.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let range = hi - lo + p.eta;
    for (o, &v) in out.iter_mut().zip(s) {
        let sbar = (v - lo) / range;
        let delay = p.t_min + (p.t_max - p.t_min) * (1.0 - sbar);
        let arg = if p.inverted {
            (delay - tau1) / p.kappa
        } else {
            (tau1 - delay) / p.kappa
        };
        let sig = 1.0 / (1.0 + libm::expf(-arg));
        *o = v * ((1.0 - p.psi) + p.psi * sig);
    }
}

/// The SDLI gate, integer-only (same formula; the sigmoid from `fixed_math`).
pub(crate) fn sdli_q(
    p: &crate::format::SdliFixed,
    inverted: bool,
    tau1: i32,
    s: &[I8F24],
    out: &mut [I8F24],
) {
    let lo = s.iter().map(|v| v.to_bits()).min().unwrap_or(0);
    let hi = s.iter().map(|v| v.to_bits()).max().unwrap_or(0);
    let range = (i64::from(hi) - i64::from(lo) + i64::from(p.eta)).max(1);
    for (o, v) in out.iter_mut().zip(s) {
        // (v − lo) < 2^32, shifted by 24: below 2^56.
        let sbar = sat32(((i64::from(v.to_bits()) - i64::from(lo)) << FRAC) / range);
        let delay = sat32(i64::from(p.t_min) + mul_q(p.t_span, ONE - sbar));
        let diff = if inverted {
            i64::from(delay) - (i64::from(tau1) << FRAC)
        } else {
            (i64::from(tau1) << FRAC) - i64::from(delay)
        };
        let arg = sat32(mul_q(sat32(diff), p.inv_kappa));
        let gate = sat32(i64::from(ONE - p.psi) + mul_q(p.psi, sigmoid_q(arg)));
        *o = I8F24::from_bits(sat32(mul_q(v.to_bits(), gate)));
    }
}
