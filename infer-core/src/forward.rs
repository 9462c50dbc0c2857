//! The network and the sampler, written once over a `Backend` (f32 or integer fixed
//! point): the denoising step of the SDP contract (time MLP, condition MLP, input
//! projection, encoding LIF, spiking residual blocks, temporal mean, decoder) or of the
//! ANN diffusion MLP, and the DDPM reverse chain around it. Also the caller-owned
//! workspace, and what a chunk computes once instead of at every step: the condition MLP
//! and the e_s columns of the input projection (or first body layer) depend only on the
//! observation (and, with SDLI, on τ), so they run once per chunk and weight set (once per
//! τ with SDLI) into a cache of raw accumulators that each step adds to its own x and e_k
//! columns before rounding once. Not for what a number type does in each piece (see `backend`) or the
//! arithmetic of one layer (see `kernels`).

use crate::backend::Backend;
use crate::counts::OpCounts;
use crate::error::ActError;
use crate::format::Model;
use crate::kernels::Cols;
use crate::probe::Probe;
use crate::rng::SplitMix64;
use crate::spec::{MAX_LAYERS, MAX_T, ModelKind, ModelSpec};

/// Sizes of the caller-owned memory `act` needs, known from the model before running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorkspaceSize {
    /// Values (f32 or `I8F24`, 4 bytes each).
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
    /// Of it, the cache of the observation's part of the input projection takes
    /// `2·H` values per slot (one slot, or T with SDLI).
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
            // cur, stat (2·H) and the T current vectors of a layer run layer-major.
            + (3 + spec.snn_t as usize) * h
            + 2 * h * cache_slots(spec)
            + residual_len(spec)
            + membranes;
        Self {
            values,
            // T spike vectors of a layer's input and of its output, and the summed counts.
            spikes: (2 * spec.snn_t as usize + 1) * h,
        }
    }
}

/// Values for a layer's residual-plane sums (T vectors of H; 32-bit blobs only).
const fn residual_len(spec: &ModelSpec) -> usize {
    if spec.weight_bits == 32 {
        spec.snn_t as usize * spec.hidden as usize
    } else {
        0
    }
}

/// Slots of the e_s cache: the observation's contribution to the input projection is
/// the same at every step, and with SDLI differs only per SNN timestep.
const fn cache_slots(spec: &ModelSpec) -> usize {
    match spec.sdli {
        Some(_) => spec.snn_t as usize,
        None => 1,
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
    es: &'a mut [V],
    lo: &'a mut [V],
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
        tmp: take(&mut v, h * spec.snn_t as usize),
        es: take(&mut v, 2 * h * cache_slots(spec)),
        lo: take(&mut v, residual_len(spec)),
        mem: v,
        h: take(&mut b, h * spec.snn_t as usize),
        s: take(&mut b, h * spec.snn_t as usize),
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

/// Fills the e_s cache for weight set `set`: per slot, the condition MLP on the
/// normalised state (gated for SNN timestep τ with SDLI) and the e_s columns of layer 4 (the
/// input projection or first body layer), kept as raw accumulators without bias.
fn fill_state_cache<B: Backend>(
    m: &Model<'_>,
    set: usize,
    p: &mut Parts<'_, B::V>,
    c: &mut OpCounts,
) {
    let spec = m.spec();
    let es_at = spec.chunk_len() + spec.time_out as usize;
    let h = spec.layer(4).fan_out;
    let cols = Cols {
        start: es_at,
        len: spec.cond_out as usize,
        bias: false,
    };
    for (tau, slot) in p.es.chunks_exact_mut(2 * h).enumerate() {
        let state: &[B::V] = if spec.sdli.is_some() {
            B::sdli(m, tau + 1, p.obs, p.gated);
            c.sdli_gates += p.obs.len() as u64;
            p.gated
        } else {
            p.obs
        };
        B::dense(m, set + 2, state, p.ch, &mut c.layers[2]);
        let es = p.zin.get_mut(es_at..).unwrap_or(&mut []);
        B::dense(m, set + 3, p.ch, es, &mut c.layers[3]);
        B::dense_static(m, set + 4, cols, es, slot, &mut c.layers[4]);
    }
}

/// Layer 4's output for cache slot `slot`: the step's raw x/e_k part (in `p.stat`) plus
/// the cached e_s part, rounded once, then its LayerNorm or Mish, into `p.cur`.
fn layer4_out<B: Backend>(
    m: &Model<'_>,
    set: usize,
    slot: usize,
    p: &mut Parts<'_, B::V>,
    c: &mut OpCounts,
) {
    let h = m.spec().layer(4).fan_out;
    let es = p.es.chunks_exact(2 * h).nth(slot).unwrap_or(&[]);
    B::combine(m, set + 4, p.stat, es, p.cur, &mut c.layers[4]);
}

/// The weight set of denoising step `t`: the fine-tuned one (if any) runs the last K'
/// steps. Returned as the layer-index offset of the set.
fn weight_set(m: &Model<'_>, t: usize) -> usize {
    if m.spec().has_finetuned && t < usize::from(m.spec().k_finetune) {
        MAX_LAYERS
    } else {
        0
    }
}

/// One denoising step: ε̂ = network(x^t, t, s) into `p.eps`, with the e_s cache of the
/// step's weight set already filled.
fn denoise<B: Backend>(
    m: &Model<'_>,
    t: usize,
    p: &mut Parts<'_, B::V>,
    c: &mut OpCounts,
    probe: &mut dyn Probe<B::V>,
) {
    let set = weight_set(m, t);
    let spec = m.spec();
    let a = spec.chunk_len();
    let to = spec.time_out as usize;
    B::time_embedding(m, t, p.temb);
    B::dense(m, set, p.temb, p.th, &mut c.layers[0]);
    B::dense(m, set + 1, p.th, &mut p.zin[a..a + to], &mut c.layers[1]);
    p.zin[..a].copy_from_slice(p.x);
    // The x and e_k columns of layer 4 and its bias: once per step.
    let static_cols = a + to;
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
    let decoder = spec.layer_count() - 1;
    match spec.kind {
        ModelKind::Ann => {
            layer4_out::<B>(m, set, 0, p, c);
            for l in 5..decoder {
                B::dense(m, set + l, p.cur, p.tmp, &mut c.layers[l]);
                core::mem::swap(&mut p.cur, &mut p.tmp);
            }
            B::dense(m, set + decoder, p.cur, p.eps, &mut c.layers[decoder]);
        }
        ModelKind::Snn => {
            let h = spec.hidden as usize;
            let sdli = spec.sdli.is_some();
            if !sdli {
                layer4_out::<B>(m, set, 0, p, c);
            }
            p.mem.fill(B::V::default());
            p.hsum.fill(0);
            let t_snn = spec.snn_t as usize;
            // Layer-major: each layer runs all T timesteps before the next layer starts.
            // A layer's timestep τ needs only the previous layer's spikes at τ and its own
            // membranes after τ − 1, so this is the same computation as the timestep-major
            // loop, and each spike-driven product loads an active weight row once for all
            // the timesteps it is active in (see `kernels::synaptic_q`).
            for tau in 0..t_snn {
                if sdli {
                    // SDLI: the gated state differs per timestep (not per step).
                    layer4_out::<B>(m, set, tau, p, c);
                }
                let hv = p.h.get_mut(tau * h..(tau + 1) * h).unwrap_or(&mut []);
                let enc = p.mem.get_mut(..h).unwrap_or(&mut []);
                B::lif(m, enc, p.cur, hv, &mut c.layers[4]);
                probe.spikes(t, tau, 4, hv);
            }
            let mut blocks = p.mem.get_mut(h..).unwrap_or(&mut []);
            let mut acs = [0u64; MAX_T];
            let acs = acs.get_mut(..t_snn).unwrap_or(&mut []);
            for b in 0..spec.blocks as usize {
                let (l1, l2) = (5 + 2 * b, 6 + 2 * b);
                let (u1, rest) = core::mem::take(&mut blocks).split_at_mut(h);
                let (u2, rest) = rest.split_at_mut(h);
                blocks = rest;
                B::synaptic(m, set + l1, p.h, p.tmp, p.lo, &mut c.layers[l1], acs);
                let per_tau = p.tmp.chunks_exact(h).zip(p.s.chunks_exact_mut(h));
                for (tau, (i, sv)) in per_tau.enumerate() {
                    B::lif(m, u1, i, sv, &mut c.layers[l1]);
                    probe.spikes(t, tau, l1, sv);
                }
                B::synaptic(m, set + l2, p.s, p.tmp, p.lo, &mut c.layers[l2], acs);
                let per_tau = p.tmp.chunks_exact(h).zip(p.s.chunks_exact_mut(h));
                for (tau, (i, sv)) in per_tau.enumerate() {
                    B::lif(m, u2, i, sv, &mut c.layers[l2]);
                    probe.spikes(t, tau, l2, sv);
                }
                for (hv, &sv) in p.h.iter_mut().zip(p.s.iter()) {
                    *hv = hv.saturating_add(sv); // identity residual: multi-level spikes
                }
            }
            for hv in p.h.chunks_exact(h) {
                for (acc, &v) in p.hsum.iter_mut().zip(hv) {
                    *acc = acc.saturating_add(v);
                }
            }
            for (slot, &a) in c.timestep_acs.iter_mut().zip(acs.iter()) {
                *slot += a;
            }
            B::spike_decoder(
                m,
                set + decoder,
                t_snn,
                p.hsum,
                p.eps,
                &mut c.layers[decoder],
            );
        }
    }
}

/// The whole chain: normalise, draw x^K, K denoising steps, un-normalise into `out`.
pub(crate) fn run<B: Backend>(
    m: &Model<'_>,
    obs: &[B::Io],
    opts: ActOptions,
    ws: &mut Workspace<'_, B::V>,
    counts: &mut OpCounts,
    out: &mut [B::Io],
    probe: &mut dyn Probe<B::V>,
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
    let mut cached_set = None;
    let paper_step_macs = crate::counts::paper_step_macs(spec);
    let decoder = spec.layer_count() - 1;
    for t in (0..spec.k_steps as usize).rev() {
        let (macs, acs) = (counts.macs(), counts.acs());
        let set = weight_set(m, t);
        if cached_set != Some(set) {
            fill_state_cache::<B>(m, set, &mut p, counts);
            cached_set = Some(set);
        }
        let decoder_acs = counts.layers[decoder].acs;
        probe.before_step(t, p.x);
        denoise::<B>(m, t, &mut p, counts, probe);
        probe.eps(t, p.eps);
        // The paper accounting of this step: every dense layer in full, the block ACs
        // as executed (the SNN decoder's ACs are priced as its dense MACs instead).
        counts.paper_macs += paper_step_macs;
        counts.paper_acs += (counts.acs() - acs) - (counts.layers[decoder].acs - decoder_acs);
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
    B::check_out(out)
}
