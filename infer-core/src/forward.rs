//! The network and the sampler, written once over a `Backend` (f32 or integer fixed
//! point): the denoising step of the SDP contract (time MLP, condition MLP, input
//! projection, encoding LIF, spiking residual blocks, temporal mean, decoder) or of the
//! ANN diffusion MLP, and the DDPM reverse chain around it. Also the caller-owned
//! workspace. Not for the arithmetic of one layer (see `kernels`).

use fixed::types::I16F16;

use crate::counts::{LayerCounts, OpCounts};
use crate::error::ActError;
use crate::fixed_math::{ONE, mul_q16, sat32};
use crate::format::{Model, SCHED_COLS};
use crate::kernels::{self, Cols, f32s, i32s};
use crate::rng::SplitMix64;
use crate::spec::{MAX_LAYERS, ModelKind, ModelSpec};

/// Sizes of the caller-owned memory `act` needs, known from the model before running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorkspaceSize {
    /// Values (f32 or `I16F16`, 4 bytes each).
    pub values: usize,
    /// Spike-count bytes.
    pub spikes: usize,
}

impl WorkspaceSize {
    /// Bytes in all, at 4 bytes per value.
    pub const fn bytes(&self) -> usize {
        self.values * 4 + self.spikes
    }

    /// What `spec` needs (a `const fn`, so a static buffer can be sized at compile time).
    pub const fn of(spec: &ModelSpec) -> Self {
        let a = spec.chunk_len();
        let h = spec.hidden as usize;
        let obs = spec.obs_dim as usize;
        let membranes = match spec.kind {
            ModelKind::Snn => (1 + 2 * spec.blocks as usize) * h,
            ModelKind::Ann => h,
        };
        let values = 2 * a
            + spec.time_dim as usize
            + spec.time_hidden as usize
            + spec.z_in_len()
            + 2 * obs
            + spec.cond_hidden as usize
            + 5 * h
            + membranes;
        Self {
            values,
            spikes: 3 * h,
        }
    }
}

/// Caller-owned scratch memory for one `act` call at a time: `values` of the path's number
/// type and `spikes` bytes, at least [`Model::workspace_size`] long. Nothing allocates.
#[derive(Debug)]
pub struct Workspace<'w, V> {
    values: &'w mut [V],
    spikes: &'w mut [u8],
}

impl<'w, V> Workspace<'w, V> {
    /// Wraps two caller buffers (checked against the model when `act` runs).
    pub fn new(values: &'w mut [V], spikes: &'w mut [u8]) -> Self {
        Self { values, spikes }
    }
}

/// The workspace cut into named pieces for one model.
struct Parts<'a, V> {
    x: &'a mut [V],
    eps: &'a mut [V],
    temb: &'a mut [V],
    th: &'a mut [V],
    zin: &'a mut [V],
    obs: &'a mut [V],
    gated: &'a mut [V],
    ch: &'a mut [V],
    cur: &'a mut [V],
    stat: &'a mut [V],
    tmp: &'a mut [V],
    zbar: &'a mut [V],
    mem: &'a mut [V],
    h: &'a mut [u8],
    s: &'a mut [u8],
    hsum: &'a mut [u8],
}

fn take<'a, T>(rest: &mut &'a mut [T], n: usize) -> &'a mut [T] {
    let all = core::mem::take(rest);
    let (head, tail) = all.split_at_mut(n.min(all.len()));
    *rest = tail;
    head
}

fn carve<'a, V>(spec: &ModelSpec, ws: &'a mut Workspace<'_, V>) -> Option<Parts<'a, V>> {
    let need = WorkspaceSize::of(spec);
    if ws.values.len() < need.values || ws.spikes.len() < need.spikes {
        return None;
    }
    let h = spec.hidden as usize;
    let mut v: &mut [V] = &mut ws.values[..need.values];
    let mut b: &mut [u8] = &mut ws.spikes[..need.spikes];
    Some(Parts {
        x: take(&mut v, spec.chunk_len()),
        eps: take(&mut v, spec.chunk_len()),
        temb: take(&mut v, spec.time_dim as usize),
        th: take(&mut v, spec.time_hidden as usize),
        zin: take(&mut v, spec.z_in_len()),
        obs: take(&mut v, spec.obs_dim as usize),
        gated: take(&mut v, spec.obs_dim as usize),
        ch: take(&mut v, spec.cond_hidden as usize),
        cur: take(&mut v, h),
        stat: take(&mut v, 2 * h),
        tmp: take(&mut v, h),
        zbar: take(&mut v, h),
        mem: v,
        h: take(&mut b, h),
        s: take(&mut b, h),
        hsum: b,
    })
}

/// Whether sampling adds noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoiseMode {
    /// DDPM: fresh Gaussian noise (clipped to ±3) with the blob's per-step std.
    Ddpm,
    /// The mean path: every step takes the posterior mean μ, no noise after the initial
    /// draw — deterministic in the observation and seed, for flight use.
    MeanPath,
}

/// Options of one `act` call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActOptions {
    /// Seed of the initial noise and (DDPM) the per-step noise.
    pub seed: u64,
    /// DDPM or mean path.
    pub noise: NoiseMode,
}

/// One numeric path: the element type and the kernels on it.
pub(crate) trait Backend {
    type V: Copy + Default;
    fn available(m: &Model<'_>) -> bool;
    fn check_obs(obs: &[Self::V]) -> Result<(), ActError>;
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
    /// The varying columns, combined with `stat`, into `out` (no Mish/LayerNorm yet).
    fn dense_dynamic(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[Self::V],
        stat: &[Self::V],
        out: &mut [Self::V],
        c: &mut LayerCounts,
    );
    fn post(m: &Model<'_>, l: usize, out: &mut [Self::V], c: &mut LayerCounts);
    fn lif(m: &Model<'_>, u: &mut [Self::V], input: &[Self::V], s: &mut [u8], c: &mut LayerCounts);
    fn time_embedding(m: &Model<'_>, t: usize, out: &mut [Self::V]);
    fn normalize_obs(m: &Model<'_>, raw: &[Self::V], out: &mut [Self::V]);
    fn sdli(m: &Model<'_>, tau1: usize, s: &[Self::V], out: &mut [Self::V]);
    fn readout(t: usize, hsum: &[u8], out: &mut [Self::V]);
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
    fn dense_dynamic(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[f32],
        stat: &[f32],
        out: &mut [f32],
        c: &mut LayerCounts,
    ) {
        kernels::dense_part_f32(m.layer_view(l), cols, x, out, c);
        for (o, v) in out.iter_mut().zip(stat) {
            *o += v;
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
    fn readout(t: usize, hsum: &[u8], out: &mut [f32]) {
        for (o, &h) in out.iter_mut().zip(hsum) {
            *o = f32::from(h) / t as f32;
        }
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
    fn dense_dynamic(
        m: &Model<'_>,
        l: usize,
        cols: Cols,
        x: &[I16F16],
        stat: &[I16F16],
        out: &mut [I16F16],
        c: &mut LayerCounts,
    ) {
        kernels::dense_dynamic_q(
            m.layer_view(l),
            m.spec().weight_bits == 8,
            cols,
            x,
            stat,
            out,
            c,
        );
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
    fn readout(t: usize, hsum: &[u8], out: &mut [I16F16]) {
        let t = t.max(1) as i64;
        for (o, &h) in out.iter_mut().zip(hsum) {
            *o = I16F16::from_bits((((i64::from(h) << 16) + t / 2) / t) as i32);
        }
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

/// The condition MLP on `obs` into the e_s part of `zin`.
fn condition<B: Backend>(
    m: &Model<'_>,
    set: usize,
    obs: &[B::V],
    ch: &mut [B::V],
    zin: &mut [B::V],
    c: &mut OpCounts,
) {
    let es_at = m.spec().chunk_len() + m.spec().time_out as usize;
    B::dense(m, set + 2, obs, ch, &mut c.layers[2]);
    B::dense(m, set + 3, ch, &mut zin[es_at..], &mut c.layers[3]);
}

/// One denoising step: ε̂ = network(x^t, t, s) into `p.eps`.
fn denoise<B: Backend>(m: &Model<'_>, t: usize, p: &mut Parts<'_, B::V>, c: &mut OpCounts) {
    // The fine-tuned weight set (if any) runs the last K' steps.
    let set = if m.spec().has_finetuned && t < usize::from(m.spec().k_finetune) {
        MAX_LAYERS
    } else {
        0
    };
    let spec = m.spec();
    let a = spec.chunk_len();
    let to = spec.time_out as usize;
    B::time_embedding(m, t, p.temb);
    B::dense(m, set, p.temb, p.th, &mut c.layers[0]);
    B::dense(m, set + 1, p.th, &mut p.zin[a..a + to], &mut c.layers[1]);
    p.zin[..a].copy_from_slice(p.x);
    let decoder = spec.layer_count() - 1;
    match spec.kind {
        ModelKind::Ann => {
            condition::<B>(m, set, p.obs, p.ch, p.zin, c);
            B::dense(m, set + 4, p.zin, p.cur, &mut c.layers[4]);
            for l in 5..decoder {
                B::dense(m, set + l, p.cur, p.tmp, &mut c.layers[l]);
                core::mem::swap(&mut p.cur, &mut p.tmp);
            }
            B::dense(m, set + decoder, p.cur, p.eps, &mut c.layers[decoder]);
        }
        ModelKind::Snn => {
            let h = spec.hidden as usize;
            let sdli = spec.sdli.is_some();
            let static_cols = a + to;
            if sdli {
                // The x and e_k part of the input projection (and its bias) does not
                // depend on τ: computed once per step, the e_s part once per timestep.
                let cols = Cols {
                    start: 0,
                    len: static_cols,
                    bias: true,
                };
                B::dense_static(
                    m,
                    set + 4,
                    cols,
                    &p.zin[..static_cols],
                    p.stat,
                    &mut c.layers[4],
                );
            } else {
                condition::<B>(m, set, p.obs, p.ch, p.zin, c);
                B::dense(m, set + 4, p.zin, p.cur, &mut c.layers[4]);
            }
            p.mem.fill(B::V::default());
            p.hsum.fill(0);
            for tau in 0..spec.snn_t as usize {
                let acs_before = c.acs();
                if sdli {
                    // SDLI: the state reaching the network changes per timestep, so the
                    // condition MLP and the e_s columns of the input projection run again
                    // (and are counted).
                    B::sdli(m, tau + 1, p.obs, p.gated);
                    c.sdli_gates += p.obs.len() as u64;
                    condition::<B>(m, set, p.gated, p.ch, p.zin, c);
                    let cols = Cols {
                        start: static_cols,
                        len: spec.cond_out as usize,
                        bias: false,
                    };
                    B::dense_dynamic(
                        m,
                        set + 4,
                        cols,
                        &p.zin[static_cols..],
                        p.stat,
                        p.cur,
                        &mut c.layers[4],
                    );
                    B::post(m, set + 4, p.cur, &mut c.layers[4]);
                }
                let (enc, mut blocks) = p.mem.split_at_mut(h);
                B::lif(m, enc, p.cur, p.h, &mut c.layers[4]);
                for b in 0..spec.blocks as usize {
                    let (l1, l2) = (5 + 2 * b, 6 + 2 * b);
                    let (u1, rest) = core::mem::take(&mut blocks).split_at_mut(h);
                    let (u2, rest) = rest.split_at_mut(h);
                    blocks = rest;
                    B::synaptic(m, set + l1, p.h, p.tmp, &mut c.layers[l1]);
                    B::lif(m, u1, p.tmp, p.s, &mut c.layers[l1]);
                    B::synaptic(m, set + l2, p.s, p.tmp, &mut c.layers[l2]);
                    B::lif(m, u2, p.tmp, p.s, &mut c.layers[l2]);
                    for (hv, &sv) in p.h.iter_mut().zip(p.s.iter()) {
                        *hv = hv.saturating_add(sv); // identity residual: multi-level spikes
                    }
                }
                for (acc, &hv) in p.hsum.iter_mut().zip(p.h.iter()) {
                    *acc = acc.saturating_add(hv);
                }
                let acs_tau = c.acs() - acs_before;
                if let Some(slot) = c.timestep_acs.get_mut(tau) {
                    *slot += acs_tau;
                }
            }
            B::readout(spec.snn_t as usize, p.hsum, p.zbar);
            B::dense(m, set + decoder, p.zbar, p.eps, &mut c.layers[decoder]);
        }
    }
}

/// The whole chain: normalise, draw x^K, K denoising steps, un-normalise into `out`.
pub(crate) fn run<B: Backend>(
    m: &Model<'_>,
    obs: &[B::V],
    opts: ActOptions,
    ws: &mut Workspace<'_, B::V>,
    counts: &mut OpCounts,
    out: &mut [B::V],
) -> Result<(), ActError> {
    let spec = m.spec();
    if obs.len() != spec.obs_dim as usize {
        return Err(ActError::ObsLength {
            expected: spec.obs_dim as usize,
            got: obs.len(),
        });
    }
    if out.len() != spec.chunk_len() {
        return Err(ActError::OutLength {
            expected: spec.chunk_len(),
            got: out.len(),
        });
    }
    if !B::available(m) {
        return Err(ActError::NoF32Weights);
    }
    B::check_obs(obs)?;
    let mut p = carve(spec, ws).ok_or(ActError::WorkspaceTooSmall)?;
    B::normalize_obs(m, obs, p.obs);
    counts.normalize_ops += obs.len() as u64;
    let mut rng = SplitMix64::new(opts.seed);
    for x in p.x.iter_mut() {
        *x = B::noise(rng.gaussian_q16());
    }
    counts.noise_draws += p.x.len() as u64;
    for t in (0..spec.k_steps as usize).rev() {
        let (macs, acs) = (counts.macs(), counts.acs());
        denoise::<B>(m, t, &mut p, counts);
        let noisy = opts.noise == NoiseMode::Ddpm && t > 0;
        counts.sampler_ops += B::step(m, t, p.x, p.eps, noisy.then_some(&mut rng));
        if noisy {
            counts.noise_draws += p.x.len() as u64;
        }
        counts.step_macs[t] += counts.macs() - macs;
        counts.step_acs[t] += counts.acs() - acs;
        counts.denoise_steps += 1;
    }
    B::finish(m, p.x, out);
    counts.normalize_ops += out.len() as u64;
    counts.chunks += 1;
    Ok(())
}
