//! The two numeric paths behind one `Backend` trait: what the network and the sampler need
//! from a number type (dense and spike-driven layers, LIF, time embedding, observation
//! normalisation, SDLI gate, spike-count decoder, one sampler step, un-normalisation) implemented
//! once in IEEE f32 ([`F32`], the reference) and once in integer fixed point ([`Fixed`],
//! the flight path). Not for the order of layers or steps (see `forward`) or for the
//! arithmetic inside one layer (see `kernels`).

use fixed::types::I16F16;

use crate::counts::LayerCounts;
use crate::decoder;
use crate::error::ActError;
use crate::fixed_math::{ONE, mul_q16, sat32};
use crate::format::{Model, SCHED_COLS};
use crate::kernels::{self, Cols, f32s, i32s};
use crate::rng::SplitMix64;

/// One numeric path: the element type and the kernels on it.
pub(crate) trait Backend {
    type V: Copy + Default;
    fn available(m: &Model<'_>) -> bool;
    fn check_obs(obs: &[Self::V]) -> Result<(), ActError>;
    /// The finished action chunk is usable: on the f32 path every entry is finite (an
    /// observation far outside the normalisation range can still overflow f32 inside the
    /// network); the fixed path saturates and is always finite.
    fn check_out(out: &[Self::V]) -> Result<(), ActError>;
    fn dense(m: &Model<'_>, l: usize, x: &[Self::V], out: &mut [Self::V], c: &mut LayerCounts);
    fn synaptic(m: &Model<'_>, l: usize, s: &[u8], out: &mut [Self::V], c: &mut LayerCounts);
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
    /// into `out`, rounded once (no Mish/LayerNorm yet).
    fn combine(m: &Model<'_>, l: usize, a: &[Self::V], b: &[Self::V], out: &mut [Self::V]);
    fn post(m: &Model<'_>, l: usize, out: &mut [Self::V], c: &mut LayerCounts);
    fn lif(m: &Model<'_>, u: &mut [Self::V], input: &[Self::V], s: &mut [u8], c: &mut LayerCounts);
    fn time_embedding(m: &Model<'_>, t: usize, out: &mut [Self::V]);
    fn normalize_obs(m: &Model<'_>, raw: &[Self::V], out: &mut [Self::V]);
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
    fn finish(m: &Model<'_>, x: &[Self::V], out: &mut [Self::V]);
}

/// The reference path: IEEE f32 arithmetic (libm for transcendental functions).
pub(crate) struct F32;
/// The flight path: integer arithmetic on `I16F16` values, i8/i16 weights.
pub(crate) struct Fixed;

impl Backend for F32 {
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
    fn synaptic(m: &Model<'_>, l: usize, s: &[u8], out: &mut [f32], c: &mut LayerCounts) {
        kernels::synaptic_f32(m.layer_view(l), m.spec().ln_eps, s, out, c);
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
    fn combine(_: &Model<'_>, _: usize, a: &[f32], b: &[f32], out: &mut [f32]) {
        for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
            *o = x + y;
        }
    }
    fn post(m: &Model<'_>, l: usize, out: &mut [f32], c: &mut LayerCounts) {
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
    type V = I16F16;
    fn available(_: &Model<'_>) -> bool {
        true
    }
    fn check_obs(_: &[I16F16]) -> Result<(), ActError> {
        Ok(())
    }
    fn check_out(_: &[I16F16]) -> Result<(), ActError> {
        Ok(())
    }
    fn dense(m: &Model<'_>, l: usize, x: &[I16F16], out: &mut [I16F16], c: &mut LayerCounts) {
        kernels::dense_q(
            m.layer_view(l),
            m.spec().weight_bits == 8,
            m.fixed.ln_eps_q32,
            x,
            out,
            c,
        );
    }
    fn synaptic(m: &Model<'_>, l: usize, s: &[u8], out: &mut [I16F16], c: &mut LayerCounts) {
        kernels::synaptic_q(
            m.layer_view(l),
            m.spec().weight_bits == 8,
            m.fixed.ln_eps_q32,
            s,
            out,
            c,
        );
    }
    fn dense_static(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[I16F16],
        stat: &mut [I16F16],
        c: &mut LayerCounts,
    ) {
        kernels::dense_static_q(m.layer_view(l), m.spec().weight_bits == 8, cols, x, stat, c);
    }
    fn combine(m: &Model<'_>, l: usize, a: &[I16F16], b: &[I16F16], out: &mut [I16F16]) {
        kernels::combine_q(m.layer_view(l), a, b, out);
    }
    fn post(m: &Model<'_>, l: usize, out: &mut [I16F16], c: &mut LayerCounts) {
        kernels::finish_q(m.layer_view(l), m.fixed.ln_eps_q32, out, c);
    }
    fn lif(m: &Model<'_>, u: &mut [I16F16], input: &[I16F16], s: &mut [u8], c: &mut LayerCounts) {
        kernels::lif_q(m.fixed.beta, m.fixed.threshold, u, input, s, c);
    }
    fn time_embedding(m: &Model<'_>, t: usize, out: &mut [I16F16]) {
        let d = out.len();
        for (o, v) in out.iter_mut().zip(i32s(m.tables.temb_q).skip(t * d)) {
            *o = I16F16::from_bits(v);
        }
    }
    fn normalize_obs(m: &Model<'_>, raw: &[I16F16], out: &mut [I16F16]) {
        let t = &m.tables;
        for (((o, x), lo), scale) in out
            .iter_mut()
            .zip(raw)
            .zip(i32s(t.obs_min_q))
            .zip(i32s(t.obs_scale_q))
        {
            let d = sat32(i64::from(x.to_bits()) - i64::from(lo));
            *o = I16F16::from_bits(sat32(mul_q16(d, scale) - i64::from(ONE)));
        }
    }
    fn sdli(m: &Model<'_>, tau1: usize, s: &[I16F16], out: &mut [I16F16]) {
        if let Some(p) = m.spec().sdli {
            kernels::sdli_q(&m.fixed.sdli, p.inverted, tau1 as i32, s, out);
        }
    }
    fn spike_decoder(
        m: &Model<'_>,
        l: usize,
        t: usize,
        hsum: &[u8],
        out: &mut [I16F16],
        c: &mut LayerCounts,
    ) {
        let bits8 = m.spec().weight_bits == 8;
        decoder::spike_decoder_q(m.layer_view(l), bits8, t, hsum, out, c);
    }
    fn noise(z_q16: i32) -> I16F16 {
        I16F16::from_bits(z_q16)
    }
    fn step(
        m: &Model<'_>,
        t: usize,
        x: &mut [I16F16],
        eps: &[I16F16],
        mut z: Option<&mut SplitMix64>,
    ) -> u64 {
        let mut row = [0i32; SCHED_COLS];
        for (r, v) in row
            .iter_mut()
            .zip(i32s(m.tables.sched_q).skip(t * SCHED_COLS))
        {
            *r = v;
        }
        let [c0, c1, m0, m1, sd] = row;
        for (x, e) in x.iter_mut().zip(eps) {
            // Coefficients are validated to |c| ≤ 4096 (2^28 raw): every product < 2^59.
            let x0 = sat32(mul_q16(c0, x.to_bits()) - mul_q16(c1, e.to_bits())).clamp(-ONE, ONE);
            let mut v = mul_q16(m0, x0) + mul_q16(m1, x.to_bits());
            if let Some(rng) = z.as_deref_mut() {
                v += mul_q16(sd, rng.gaussian_q16());
            }
            *x = I16F16::from_bits(sat32(v));
        }
        x.len() as u64 * 5
    }
    fn finish(m: &Model<'_>, x: &[I16F16], out: &mut [I16F16]) {
        let t = &m.tables;
        let ad = m.spec().action_dim as usize;
        for (i, (o, v)) in out.iter_mut().zip(x).enumerate() {
            let j = i % ad;
            let lo = i32s(t.act_min_q).nth(j).unwrap_or(0);
            let half = i32s(t.act_scale_q).nth(j).unwrap_or(0);
            let xc = v.to_bits().clamp(-ONE, ONE);
            *o = I16F16::from_bits(sat32(mul_q16(xc + ONE, half) + i64::from(lo)));
        }
    }
}
