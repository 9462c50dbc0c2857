//! The two numeric paths behind one `Backend` trait: what the network and the sampler need
//! from a number type (dense and spike-driven layers, LIF, time embedding, observation
//! normalisation, SDLI gate, spike-count decoder, one sampler step, un-normalisation) implemented
//! once in IEEE f32 ([`F32`], the reference) and once in integer fixed point ([`Fixed`],
//! the flight path). Not for the order of layers or steps (see `forward`) or for the
//! arithmetic inside one layer (see `kernels`).

use fixed::types::{I8F24, I16F16};

use crate::counts::LayerCounts;
use crate::decoder;
use crate::error::ActError;
use crate::fixed_math::{FRAC, ONE, rescale, sat32, shr_round};
use crate::format::{Model, SCHED_COLS};
use crate::kernels::{self, Cols, f32s, i32s};
use crate::rng::SplitMix64;

/// One numeric path: the type of observations and actions at the API (`Io`), the element
/// type of everything inside the chain (`V`), and the kernels on them.
pub(crate) trait Backend {
    type Io: Copy + Default;
    type V: Copy + Default;
    fn available(m: &Model<'_>) -> bool;
    fn check_obs(obs: &[Self::Io]) -> Result<(), ActError>;
    /// The finished action chunk is usable: on the f32 path every entry is finite (an
    /// observation far outside the normalisation range can still overflow f32 inside the
    /// network); the fixed path saturates and is always finite.
    fn check_out(out: &[Self::Io]) -> Result<(), ActError>;
    fn dense(m: &Model<'_>, l: usize, x: &[Self::V], out: &mut [Self::V], c: &mut LayerCounts);
    /// The spike-driven layer `l` for several SNN timesteps at once: `s` holds one vector
    /// of fan-in counts per timestep and `out` one of fan-out values, τ-major; `acs[τ]`
    /// grows by the ACs of timestep τ (one entry per timestep). `lo` is scratch for the
    /// residual plane's sums of a 32-bit blob (as long as `out`; empty otherwise).
    #[allow(clippy::too_many_arguments)]
    fn synaptic(
        m: &Model<'_>,
        l: usize,
        s: &[u8],
        out: &mut [Self::V],
        lo: &mut [Self::V],
        c: &mut LayerCounts,
        acs: &mut [u64],
    );
    /// The static columns of a split product into `stat` (2·fan_out values of room).
    fn dense_static(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[Self::V],
        stat: &mut [Self::V],
        c: &mut LayerCounts,
    );
    /// Two parts of a split product of layer `l` (each as `dense_static` left it) added
    /// into `out`, rounded once, then the layer's Mish or LayerNorm.
    fn combine(
        m: &Model<'_>,
        l: usize,
        a: &[Self::V],
        b: &[Self::V],
        out: &mut [Self::V],
        c: &mut LayerCounts,
    );
    fn lif(m: &Model<'_>, u: &mut [Self::V], input: &[Self::V], s: &mut [u8], c: &mut LayerCounts);
    fn time_embedding(m: &Model<'_>, t: usize, out: &mut [Self::V]);
    fn normalize_obs(m: &Model<'_>, raw: &[Self::Io], out: &mut [Self::V]);
    fn sdli(m: &Model<'_>, tau1: usize, s: &[Self::V], out: &mut [Self::V]);
    /// The SNN decoder of layer `l` on the spike counts `hsum` summed over `t` timesteps.
    fn spike_decoder(
        m: &Model<'_>,
        l: usize,
        t: usize,
        hsum: &[u8],
        out: &mut [Self::V],
        c: &mut LayerCounts,
    );
    fn noise(z_q16: i32) -> Self::V;
    fn step(
        m: &Model<'_>,
        t: usize,
        x: &mut [Self::V],
        eps: &[Self::V],
        z: Option<&mut SplitMix64>,
    ) -> u64;
    fn finish(m: &Model<'_>, x: &[Self::V], out: &mut [Self::Io]);
}

/// The reference path: IEEE f32 arithmetic (libm for transcendental functions).
pub(crate) struct F32;
/// The flight path: integer arithmetic on Q8.24 (`I8F24`) values, i8/i16 weights with
/// per-row scales; observations in and actions out in Q16.16 (`I16F16`).
pub(crate) struct Fixed;

impl Backend for F32 {
    type Io = f32;
    type V = f32;
    fn available(m: &Model<'_>) -> bool {
        m.spec().has_f32
    }
    fn check_obs(obs: &[f32]) -> Result<(), ActError> {
        match obs.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(ActError::NonFiniteObs(i)),
            None => Ok(()),
        }
    }
    fn check_out(out: &[f32]) -> Result<(), ActError> {
        match out.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(ActError::NonFiniteAction(i)),
            None => Ok(()),
        }
    }
    fn dense(m: &Model<'_>, l: usize, x: &[f32], out: &mut [f32], c: &mut LayerCounts) {
        kernels::dense_f32(m.layer_view(l), m.spec().ln_eps, x, out, c);
    }
    fn synaptic(
        m: &Model<'_>,
        l: usize,
        s: &[u8],
        out: &mut [f32],
        _lo: &mut [f32],
        c: &mut LayerCounts,
        acs: &mut [u64],
    ) {
        kernels::synaptic_f32(m.layer_view(l), m.spec().ln_eps, s, out, c, acs);
    }
    fn dense_static(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[f32],
        stat: &mut [f32],
        c: &mut LayerCounts,
    ) {
        kernels::dense_part_f32(m.layer_view(l), cols, x, stat, c);
    }
    fn combine(
        m: &Model<'_>,
        l: usize,
        a: &[f32],
        b: &[f32],
        out: &mut [f32],
        c: &mut LayerCounts,
    ) {
        for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
            *o = x + y;
        }
        kernels::finish_f32(m.layer_view(l), m.spec().ln_eps, out, c);
    }
    fn lif(m: &Model<'_>, u: &mut [f32], input: &[f32], s: &mut [u8], c: &mut LayerCounts) {
        kernels::lif_f32(m.spec().lif_beta, m.spec().lif_threshold, u, input, s, c);
    }
    fn time_embedding(m: &Model<'_>, t: usize, out: &mut [f32]) {
        let d = out.len();
        for (o, v) in out.iter_mut().zip(f32s(m.tables.temb).skip(t * d)) {
            *o = v;
        }
    }
    fn normalize_obs(m: &Model<'_>, raw: &[f32], out: &mut [f32]) {
        let t = &m.tables;
        for (((o, &x), lo), hi) in out
            .iter_mut()
            .zip(raw)
            .zip(f32s(t.obs_min))
            .zip(f32s(t.obs_max))
        {
            *o = (x - lo) / (hi - lo + 1e-6) * 2.0 - 1.0;
        }
    }
    fn sdli(m: &Model<'_>, tau1: usize, s: &[f32], out: &mut [f32]) {
        if let Some(p) = m.spec().sdli {
            kernels::sdli_f32(&p, tau1 as f32, s, out);
        }
    }
    fn spike_decoder(
        m: &Model<'_>,
        l: usize,
        t: usize,
        hsum: &[u8],
        out: &mut [f32],
        c: &mut LayerCounts,
    ) {
        decoder::spike_decoder_f32(m.layer_view(l), t, hsum, out, c);
    }
    fn noise(z_q16: i32) -> f32 {
        z_q16 as f32 / 65536.0
    }
    fn step(
        m: &Model<'_>,
        t: usize,
        x: &mut [f32],
        eps: &[f32],
        mut z: Option<&mut SplitMix64>,
    ) -> u64 {
        let mut row = [0.0f32; SCHED_COLS];
        for (r, v) in row
            .iter_mut()
            .zip(f32s(m.tables.sched).skip(t * SCHED_COLS))
        {
            *r = v;
        }
        let [c0, c1, m0, m1, sd] = row;
        for (x, &e) in x.iter_mut().zip(eps) {
            let x0 = (c0 * *x - c1 * e).clamp(-1.0, 1.0);
            let mut v = m0 * x0 + m1 * *x;
            if let Some(rng) = z.as_deref_mut() {
                v += sd * Self::noise(rng.gaussian_q16());
            }
            *x = v;
        }
        x.len() as u64 * 5
    }
    fn finish(m: &Model<'_>, x: &[f32], out: &mut [f32]) {
        let t = &m.tables;
        let ad = m.spec().action_dim as usize;
        for (i, (o, &v)) in out.iter_mut().zip(x).enumerate() {
            let j = i % ad;
            let (lo, hi) = (
                f32s(t.act_min).nth(j).unwrap_or(0.0),
                f32s(t.act_max).nth(j).unwrap_or(0.0),
            );
            *o = (v.clamp(-1.0, 1.0) + 1.0) / 2.0 * (hi - lo + 1e-6) + lo;
        }
    }
}

impl Backend for Fixed {
    type Io = I16F16;
    type V = I8F24;
    fn available(_: &Model<'_>) -> bool {
        true
    }
    fn check_obs(_: &[I16F16]) -> Result<(), ActError> {
        Ok(())
    }
    fn check_out(_: &[I16F16]) -> Result<(), ActError> {
        Ok(())
    }
    fn dense(m: &Model<'_>, l: usize, x: &[I8F24], out: &mut [I8F24], c: &mut LayerCounts) {
        kernels::dense_q(
            m.layer_view(l),
            m.spec().weight_bits == 8,
            m.fixed.ln_eps,
            x,
            out,
            c,
        );
    }
    fn synaptic(
        m: &Model<'_>,
        l: usize,
        s: &[u8],
        out: &mut [I8F24],
        lo: &mut [I8F24],
        c: &mut LayerCounts,
        acs: &mut [u64],
    ) {
        kernels::synaptic_q(
            m.layer_view(l),
            m.spec().weight_bits == 8,
            m.fixed.ln_eps,
            s,
            out,
            lo,
            c,
            acs,
        );
    }
    fn dense_static(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[I8F24],
        stat: &mut [I8F24],
        c: &mut LayerCounts,
    ) {
        kernels::dense_static_q(m.layer_view(l), m.spec().weight_bits == 8, cols, x, stat, c);
    }
    fn combine(
        m: &Model<'_>,
        l: usize,
        a: &[I8F24],
        b: &[I8F24],
        out: &mut [I8F24],
        c: &mut LayerCounts,
    ) {
        kernels::combine_q(m.layer_view(l), m.fixed.ln_eps, a, b, out, c);
    }
    fn lif(m: &Model<'_>, u: &mut [I8F24], input: &[I8F24], s: &mut [u8], c: &mut LayerCounts) {
        kernels::lif_q(m.fixed.beta, m.fixed.threshold, u, input, s, c);
    }
    fn time_embedding(m: &Model<'_>, t: usize, out: &mut [I8F24]) {
        let d = out.len();
        for (o, v) in out.iter_mut().zip(i32s(m.tables.temb_q).skip(t * d)) {
            *o = I8F24::from_bits(v);
        }
    }
    fn normalize_obs(m: &Model<'_>, raw: &[I16F16], out: &mut [I8F24]) {
        let t = &m.tables;
        for (((((o, x), lo), scale), &frac), off) in out
            .iter_mut()
            .zip(raw)
            .zip(i32s(t.obs_min_q))
            .zip(i32s(t.obs_scale_q))
            .zip(t.obs_scale_frac)
            .zip(i32s(t.obs_offset_q))
        {
            // |x − lo| < 2^32 (both Q16.16) and 0 < scale < 2^31: the product is below 2^63.
            // The offset takes back the Q16.16 rounding of lo (in normalised units), so the
            // result is (x − lo)·scale up to the two Q8.24 roundings.
            let d = i64::from(x.to_bits()) - i64::from(lo);
            let v = rescale(d * i64::from(scale), 16 + u32::from(frac), FRAC);
            let v = v.saturating_sub(i64::from(ONE) + i64::from(off));
            *o = I8F24::from_bits(sat32(v));
        }
    }
    fn sdli(m: &Model<'_>, tau1: usize, s: &[I8F24], out: &mut [I8F24]) {
        if let Some(p) = m.spec().sdli {
            kernels::sdli_q(&m.fixed.sdli, p.inverted, tau1 as i32, s, out);
        }
    }
    fn spike_decoder(
        m: &Model<'_>,
        l: usize,
        t: usize,
        hsum: &[u8],
        out: &mut [I8F24],
        c: &mut LayerCounts,
    ) {
        let bits8 = m.spec().weight_bits == 8;
        decoder::spike_decoder_q(m.layer_view(l), bits8, t, hsum, out, c);
    }
    fn noise(z_q16: i32) -> I8F24 {
        // The draws are clipped to ±3: ±3·2^24 fits.
        I8F24::from_bits(z_q16.saturating_mul(1 << (FRAC - 16)))
    }
    fn step(
        m: &Model<'_>,
        t: usize,
        x: &mut [I8F24],
        eps: &[I8F24],
        mut z: Option<&mut SplitMix64>,
    ) -> u64 {
        let mut row = [0i32; SCHED_COLS];
        for (r, v) in row
            .iter_mut()
            .zip(i32s(m.tables.sched_q).skip(t * SCHED_COLS))
        {
            *r = v;
        }
        let [c0, c1, m0, m1, sd] = row.map(i64::from);
        // Coefficients carry `f` fractional bits (≤ 30) in an i32, values are Q8.24 in an
        // i32: each product is below 2^62, a sum of two below 2^63.
        let f = m.tables.sched_frac;
        let one = i64::from(ONE);
        for (x, e) in x.iter_mut().zip(eps) {
            let (xv, ev) = (i64::from(x.to_bits()), i64::from(e.to_bits()));
            let x0 = shr_round(c0 * xv - c1 * ev, f).clamp(-one, one);
            let mut v = m0 * x0 + m1 * xv;
            if let Some(rng) = z.as_deref_mut() {
                v += sd * i64::from(Self::noise(rng.gaussian_q16()).to_bits());
            }
            *x = I8F24::from_bits(sat32(shr_round(v, f)));
        }
        x.len() as u64 * 5
    }
    fn finish(m: &Model<'_>, x: &[I8F24], out: &mut [I16F16]) {
        let t = &m.tables;
        let ad = m.spec().action_dim as usize;
        for (i, (o, v)) in out.iter_mut().zip(x).enumerate() {
            let j = i % ad;
            let lo = i32s(t.act_min_q).nth(j).unwrap_or(0);
            let half = i32s(t.act_scale_q).nth(j).unwrap_or(0);
            let xc = v.to_bits().clamp(-ONE, ONE);
            // (x + 1) ≤ 2^25 in Q8.24 times the Q16.16 half-range: below 2^56, back to Q16.16.
            let scaled = shr_round((i64::from(xc) + i64::from(ONE)) * i64::from(half), FRAC);
            *o = I16F16::from_bits(sat32(scaled + i64::from(lo)));
        }
    }
}
