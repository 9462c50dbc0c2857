//! The spiking diffusion policy network of docs/METHOD.md §1 with its
//! forward and backward passes over a batch; its serde configuration is in `config`
//! (re-exported here).
//!
//! One denoising call: e_k = TimeMLP(sin_emb(k)), e_s = CondMLP(s), c = LN(W_in [x, e_k,
//! e_s] + b); the encoding LIF turns c (the same current at every SNN timestep, direct
//! coding) into spikes h; each of the M blocks computes S1 = LIF(LN(W1 h + b1)), S2 =
//! LIF(LN(W2 S1 + b2)), h ← h + S2; z̄ = mean_τ h; ε̂ = W_out z̄ + b. With SDLI the
//! state entering the condition MLP at timestep τ is s ⊙ gate_τ(s), so the condition MLP
//! and input projection run per timestep. Layers run over time-stacked matrices (timestep
//! τ in columns τ·B..), which is the same computation as a timestep-outer loop because
//! only the neurons carry state across timesteps. The parameter order is infer-core's
//! layer order, so export is a walk over the tensors. Not for the diffusion loss or
//! sampling (see `diffusion`).

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::layers::lif::{Lif, LifCache, SpikeFn};
use crate::layers::norm::{LayerNorm, NormCache};
use crate::layers::{Linear, Mat, ParamSet, mish, mish_backward};

mod config;
#[cfg(test)]
mod tests;

pub(crate) use config::SdpV1;
pub use config::{NetKind, SdliConfig, SdpConfig};

/// The network: the layer wiring over a [`ParamSet`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sdp {
    /// Configuration.
    pub config: SdpConfig,
    /// Weighted layers in infer-core order: time.fc1, time.fc2, cond.fc1, cond.fc2,
    /// input_proj, block fc1/fc2 …, decoder.
    pub linears: Vec<Linear>,
    /// LayerNorm after input_proj and after every block layer (index = layer − 4).
    pub norms: Vec<LayerNorm>,
    /// The forward spike function (Heaviside except in gradient checks).
    pub spike: SpikeFn,
}

impl SdpCache {
    /// The decoder's input: the temporal mean of the residual spike stream (hidden × B).
    pub fn features(&self) -> &Mat {
        &self.zbar
    }

    /// The pre-reset membranes of every LIF layer in infer-core's order (the encoding
    /// LIF, then each block's fc1 and fc2), time-stacked (hidden × T·B); empty for an ANN.
    pub fn lif_membranes(&self) -> Vec<&Mat> {
        let Some(snn) = &self.snn else {
            return Vec::new();
        };
        let mut out = vec![snn.lif_in.membranes()];
        for (a, b) in snn.lif1.iter().zip(&snn.lif2) {
            out.push(a.membranes());
            out.push(b.membranes());
        }
        out
    }
}

/// Everything the backward pass needs from one forward pass.
#[derive(Debug, Clone)]
pub struct SdpCache {
    b: usize,
    /// Condition columns per sample column: 1, or T with SDLI (time-stacked).
    reps: usize,
    /// The distinct denoising steps of the batch (the time MLP runs once per step).
    steps: Distinct,
    /// The distinct states of the batch (the condition MLP runs once per state).
    states: Distinct,
    temb: Mat,
    th: Mat,
    thm: Mat,
    cond_in: Mat,
    ch: Mat,
    chm: Mat,
    z: Mat,
    snn: Option<SnnCache>,
    ann_pre: Vec<Mat>,
    ann_in: Vec<Mat>,
    zbar: Mat,
    /// Spikes emitted per layer (encoding, then block fc1/fc2 LIFs), for statistics.
    pub spikes: Vec<f32>,
}

/// The distinct values among a batch's columns: the first column of each (in order of
/// first appearance) and, per column, which distinct value it holds. The time MLP and the
/// condition MLP run once per distinct step and state: a column's output depends only on
/// its own inputs, so the results are the same as running every column; the gradients
/// of the columns that share a value are summed in column order before the MLP's
/// backward pass.
#[derive(Debug, Clone)]
struct Distinct {
    first: Vec<usize>,
    of: Vec<usize>,
}

impl Distinct {
    /// Groups columns `0..n` by `key`.
    fn by<K: std::hash::Hash + Eq>(n: usize, key: impl Fn(usize) -> K) -> Self {
        let mut seen = std::collections::HashMap::with_capacity(n);
        let mut first = Vec::new();
        let of = (0..n)
            .map(|c| {
                *seen.entry(key(c)).or_insert_with(|| {
                    first.push(c);
                    first.len() - 1
                })
            })
            .collect();
        Self { first, of }
    }

    fn len(&self) -> usize {
        self.first.len()
    }
}

/// The spiking body's part of an [`SdpCache`].
#[derive(Debug, Clone)]
struct SnnCache {
    ln_in: NormCache,
    lif_in: LifCache,
    block_h: Vec<Mat>,
    block_s1: Vec<Mat>,
    ln1: Vec<NormCache>,
    ln2: Vec<NormCache>,
    lif1: Vec<LifCache>,
    lif2: Vec<LifCache>,
}

/// Repeats the columns of `m` (n × b) `t` times into n × t·b.
fn repeat_time(m: &Mat, t: usize) -> Mat {
    let len = m.len();
    let mut out = Mat::zeros(m.nrows(), t * m.ncols());
    for block in out.as_mut_slice().chunks_exact_mut(len.max(1)) {
        block.copy_from_slice(m.as_slice());
    }
    out
}

/// Sums the t time blocks of an n × t·b matrix into n × b.
fn sum_time(m: &Mat, t: usize) -> Mat {
    let b = m.ncols() / t.max(1);
    let mut out = Mat::zeros(m.nrows(), b);
    let len = out.len();
    for block in m.as_slice().chunks_exact(len.max(1)).take(t) {
        for (o, v) in out.as_mut_slice().iter_mut().zip(block) {
            *o += v;
        }
    }
    out
}

/// The sum of all entries of a spike matrix, in 16 partial sums (exact: the entries are
/// small integers).
fn total(m: &Mat) -> f32 {
    let mut acc = [0.0f32; 16];
    for ch in m.as_slice().chunks(16) {
        for (a, v) in acc.iter_mut().zip(ch) {
            *a += v;
        }
    }
    acc.iter().sum()
}

/// Copies column `from` of `src` into column `to` of `dst` at row `row` (same row count
/// as `src`).
fn put_column(dst: &mut [f32], dst_rows: usize, to: usize, row: usize, src: &Mat, from: usize) {
    let n = src.nrows();
    let at = to * dst_rows + row;
    dst[at..at + n].copy_from_slice(&src.as_slice()[from * n..(from + 1) * n]);
}

/// Adds rows `row..row + n` of column `from` of `src` (n = `dst.nrows()`) into column `to`
/// of `dst`.
fn add_column(dst: &mut Mat, to: usize, src: &Mat, from: usize, row: usize) {
    let n = dst.nrows();
    let at = from * src.nrows() + row;
    let s = &src.as_slice()[at..at + n];
    for (o, v) in dst.as_mut_slice()[to * n..(to + 1) * n].iter_mut().zip(s) {
        *o += v;
    }
}

/// The SDLI gate of one state column at 1-based timestep `tau1` with strength `psi`.
pub fn sdli_gate(c: &SdliConfig, psi: f32, s: &[f32], tau1: f32, out: &mut [f32]) {
    let lo = s.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = s.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let range = hi - lo + c.eta;
    for (o, &v) in out.iter_mut().zip(s) {
        let sbar = (v - lo) / range;
        let delay = c.t_min + (c.t_max - c.t_min) * (1.0 - sbar);
        let arg = if c.inverted {
            (delay - tau1) / c.kappa
        } else {
            (tau1 - delay) / c.kappa
        };
        let sig = 1.0 / (1.0 + (-arg).exp());
        *o = v * ((1.0 - psi) + psi * sig);
    }
}

impl Sdp {
    /// A freshly initialised network (PyTorch-default uniform init) from `seed`.
    pub fn new(config: SdpConfig, ps: &mut ParamSet, seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let c = &config;
        let z_in = c.chunk_len() + c.time_out + c.cond_out;
        let mut linears = vec![
            Linear::new(ps, "time.fc1", c.time_dim, c.time_hidden, &mut rng),
            Linear::new(ps, "time.fc2", c.time_hidden, c.time_out, &mut rng),
            Linear::new(ps, "cond.fc1", c.obs_dim, c.cond_hidden, &mut rng),
            Linear::new(ps, "cond.fc2", c.cond_hidden, c.cond_out, &mut rng),
        ];
        let mut norms = Vec::new();
        if c.kind == NetKind::Ann {
            for m in 0..c.blocks {
                let fan_in = if m == 0 { z_in } else { c.hidden };
                let name = format!("body.fc{}", m + 1);
                linears.push(Linear::new(ps, &name, fan_in, c.hidden, &mut rng));
            }
        } else {
            linears.push(Linear::new(ps, "input_proj", z_in, c.hidden, &mut rng));
            norms.push(LayerNorm::new(ps, "input_proj.norm", c.hidden, c.ln_eps));
        }
        for m in 0..c.blocks * usize::from(c.kind == NetKind::Snn) {
            for j in 1..=2 {
                let name = format!("block{m}.fc{j}");
                linears.push(Linear::new(ps, &name, c.hidden, c.hidden, &mut rng));
                norms.push(LayerNorm::new(
                    ps,
                    &format!("{name}.norm"),
                    c.hidden,
                    c.ln_eps,
                ));
            }
        }
        linears.push(Linear::new(
            ps,
            "decoder",
            c.hidden,
            c.chunk_len(),
            &mut rng,
        ));
        Self {
            config,
            linears,
            norms,
            spike: SpikeFn::Heaviside,
        }
    }

    /// Whether a neuron with pre-reset membrane `u` fires: the forward's spike rule
    /// (Heaviside: u − u_thr ≥ 0).
    pub fn fires(&self, u: f32) -> bool {
        self.lif().spike(u) >= 1.0
    }

    fn lif(&self) -> Lif {
        Lif {
            beta: self.config.lif_beta,
            threshold: self.config.lif_threshold,
            surrogate: self.config.surrogate,
            spike: self.spike,
        }
    }

    /// ε̂ for noisy chunks `x` (chunk × B) at steps `t` (B) given normalised states `s`
    /// (obs × B); `psi` is the SDLI strength (ignored without SDLI).
    pub fn forward(
        &self,
        ps: &ParamSet,
        x: &Mat,
        t: &[usize],
        s: &Mat,
        psi: f32,
    ) -> (Mat, SdpCache) {
        let c = &self.config;
        let (b, tt) = (x.ncols(), c.snn_t);
        let reps = if c.sdli.is_some() { tt } else { 1 };
        // The time MLP once per distinct step.
        let steps = Distinct::by(b, |col| t[col]);
        let temb = Mat::from_fn(c.time_dim, steps.len(), |j, u| {
            infer_core::schedule::time_embedding(t[steps.first[u]], c.time_dim, j) as f32
        });
        let th = self.linears[0].forward(ps, &temb);
        let thm = mish(&th);
        let ek = self.linears[1].forward(ps, &thm);
        // The condition MLP once per distinct state (and SDLI timestep).
        let states = Distinct::by(b, |col| {
            s.column(col)
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<u32>>()
        });
        let nu = states.len();
        let cond_in = match c.sdli {
            Some(cfg) => {
                let mut g = Mat::zeros(c.obs_dim, tt * nu);
                let mut col = vec![0.0; c.obs_dim];
                for (u, &j) in states.first.iter().enumerate() {
                    let sj: Vec<f32> = s.column(j).iter().copied().collect();
                    for tau in 0..tt {
                        sdli_gate(&cfg, psi, &sj, (tau + 1) as f32, &mut col);
                        g.column_mut(tau * nu + u).copy_from_slice(&col);
                    }
                }
                g
            }
            None => Mat::from_fn(c.obs_dim, nu, |i, u| s[(i, states.first[u])]),
        };
        let ch = self.linears[2].forward(ps, &cond_in);
        let chm = mish(&ch);
        let es = self.linears[3].forward(ps, &chm);
        // z = [x, e_k, e_s] per (timestep block, column).
        let (a, to) = (c.chunk_len(), c.time_out);
        let zr = a + to + c.cond_out;
        let mut z = Mat::zeros(zr, reps * b);
        let zs = z.as_mut_slice();
        for tau in 0..reps {
            for j in 0..b {
                let oc = tau * b + j;
                put_column(zs, zr, oc, 0, x, j);
                put_column(zs, zr, oc, a, &ek, steps.of[j]);
                put_column(zs, zr, oc, a + to, &es, tau * nu + states.of[j]);
            }
        }
        let (snn, ann_pre, ann_in, zbar, spikes) = if c.kind == NetKind::Ann {
            let mut h = z.clone();
            let mut ann_pre = Vec::with_capacity(c.blocks);
            let mut ann_in = Vec::with_capacity(c.blocks);
            for m in 0..c.blocks {
                let pre = self.linears[4 + m].forward(ps, &h);
                ann_in.push(std::mem::replace(&mut h, mish(&pre)));
                ann_pre.push(pre);
            }
            (None, ann_pre, ann_in, h, Vec::new())
        } else {
            let (snn, zbar, spikes) = self.spiking_body(ps, &z, reps);
            (Some(snn), Vec::new(), Vec::new(), zbar, spikes)
        };
        let eps = self.decoder().forward(ps, &zbar);
        let cache = SdpCache {
            b,
            reps,
            steps,
            states,
            temb,
            th,
            thm,
            cond_in,
            ch,
            chm,
            z,
            snn,
            ann_pre,
            ann_in,
            zbar,
            spikes,
        };
        (eps, cache)
    }

    /// The spiking body on the input-projection input `z` (time-stacked when `reps` > 1):
    /// its cache, the decoder input z̄ = mean_τ h and the spikes per LIF layer.
    fn spiking_body(&self, ps: &ParamSet, z: &Mat, reps: usize) -> (SnnCache, Mat, Vec<f32>) {
        let tt = self.config.snn_t;
        let lif = self.lif();
        // Each LayerNorm normalises its layer's output in place; the LIF applies the gain
        // and shift as it reads it.
        let pre = self.linears[4].forward(ps, z);
        let ln_in = self.norms[0].normalize(pre);
        let (g, sh) = self.norms[0].affine(ps);
        let (mut h, lif_in) =
            lif.forward_affine(LayerNorm::normalized(&ln_in), g, sh, tt, reps > 1);
        let mut spikes = vec![total(&h)];
        let mut cache_h = Vec::new();
        let mut cache_s1 = Vec::new();
        let (mut ln1, mut ln2, mut lif1, mut lif2) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for m in 0..self.config.blocks {
            let (norm1, norm2) = (&self.norms[1 + 2 * m], &self.norms[2 + 2 * m]);
            let p1 = self.linears[5 + 2 * m].forward_with(ps, &h, true);
            let n1 = norm1.normalize(p1);
            let (g, sh) = norm1.affine(ps);
            let (s1, l1) = lif.forward_affine(LayerNorm::normalized(&n1), g, sh, tt, true);
            let p2 = self.linears[6 + 2 * m].forward_with(ps, &s1, true);
            let n2 = norm2.normalize(p2);
            let (g, sh) = norm2.affine(ps);
            let (s2, l2) = lif.forward_affine(LayerNorm::normalized(&n2), g, sh, tt, true);
            spikes.push(total(&s1));
            spikes.push(total(&s2));
            let h_next = &h + &s2;
            cache_h.push(h);
            cache_s1.push(s1);
            ln1.push(n1);
            ln2.push(n2);
            lif1.push(l1);
            lif2.push(l2);
            h = h_next;
        }
        let zbar = sum_time(&h, tt) / tt as f32;
        let cache = SnnCache {
            ln_in,
            lif_in,
            block_h: cache_h,
            block_s1: cache_s1,
            ln1,
            ln2,
            lif1,
            lif2,
        };
        (cache, zbar, spikes)
    }

    /// The decoder, the last weighted layer (spike rates, or the last Mish layer of the
    /// ANN, → ε̂).
    pub fn decoder(&self) -> &Linear {
        &self.linears[self.linears.len() - 1]
    }

    /// Accumulates the parameter gradients of a forward pass given dL/dε̂.
    pub fn backward(&self, ps: &ParamSet, grads: &mut [Mat], cache: &SdpCache, deps: &Mat) {
        self.backward_rate(ps, grads, cache, deps, 0.0);
    }

    /// The mean firing rate of a forward pass: spikes per neuron and timestep of its
    /// columns, averaged over the LIF layers (each has `hidden` neurons over T steps);
    /// 0 for the ANN. What [`Sdp::backward_rate`] penalises.
    pub fn mean_spike_rate(&self, cache: &SdpCache) -> f32 {
        if cache.spikes.is_empty() {
            return 0.0;
        }
        let per_layer = (self.config.hidden * self.config.snn_t * cache.b).max(1) as f32;
        cache.spikes.iter().sum::<f32>() / (per_layer * cache.spikes.len() as f32)
    }

    /// [`Sdp::backward`] of the loss plus `rate` × the mean firing rate of the spiking body
    /// (spikes per neuron and timestep of this forward pass's columns, averaged over its
    /// 1 + 2·blocks LIF layers). Each spike's gradient gains rate / (layers · its layer's
    /// neurons · T · columns), which the surrogate carries to the membrane like any other;
    /// the residual stream adds no term of its own (its spikes are the layers'). `rate` 0 is
    /// exactly [`Sdp::backward`]; the ANN has no spikes and ignores it.
    pub fn backward_rate(
        &self,
        ps: &ParamSet,
        grads: &mut [Mat],
        cache: &SdpCache,
        deps: &Mat,
        rate: f32,
    ) {
        let c = &self.config;
        // The penalty's gradient on every spike of a layer whose spike matrix is `m`.
        let layers = (1 + 2 * c.blocks) as f32;
        let pen = |m: &mut Mat| {
            if rate != 0.0 {
                let g = rate / (layers * m.len().max(1) as f32);
                m.as_mut_slice().iter_mut().for_each(|v| *v += g);
            }
        };
        let tt = c.snn_t;
        let dtop = self.decoder().backward(ps, grads, &cache.zbar, deps);
        let reps = cache.reps;
        let dz = match &cache.snn {
            None => {
                let mut dh = dtop;
                for m in (0..c.blocks).rev() {
                    let dpre = mish_backward(&cache.ann_pre[m], &dh);
                    dh = self.linears[4 + m].backward(ps, grads, &cache.ann_in[m], &dpre);
                }
                dh
            }
            Some(sc) => {
                let lif = self.lif();
                let dzbar = dtop / tt as f32;
                let mut dh = repeat_time(&dzbar, tt);
                for m in (0..c.blocks).rev() {
                    let da2 = if rate != 0.0 {
                        let mut ds2 = dh.clone();
                        pen(&mut ds2);
                        lif.backward_in_place(&sc.lif2[m], ds2, tt)
                    } else {
                        lif.backward(&sc.lif2[m], &dh, tt)
                    };
                    let dp2 = self.norms[2 + 2 * m].backward_in_place(ps, grads, &sc.ln2[m], da2);
                    let mut ds1 = self.linears[6 + 2 * m].backward_with(
                        ps,
                        grads,
                        &sc.block_s1[m],
                        &dp2,
                        true,
                    );
                    pen(&mut ds1);
                    let da1 = lif.backward_in_place(&sc.lif1[m], ds1, tt);
                    let dp1 = self.norms[1 + 2 * m].backward_in_place(ps, grads, &sc.ln1[m], da1);
                    let dh_in = self.linears[5 + 2 * m].backward_with(
                        ps,
                        grads,
                        &sc.block_h[m],
                        &dp1,
                        true,
                    );
                    dh += dh_in; // identity residual: h_next = h + S2
                }
                pen(&mut dh);
                let dcur = lif.backward_in_place(&sc.lif_in, dh, tt);
                let dcur = if reps > 1 { dcur } else { sum_time(&dcur, tt) };
                let dpre = self.norms[0].backward_in_place(ps, grads, &sc.ln_in, dcur);
                self.linears[4].backward(ps, grads, &cache.z, &dpre)
            }
        };
        // Gradients of the shared e_s and e_k columns, summed per distinct state / step in
        // column order.
        let (a, to, b) = (c.chunk_len(), c.time_out, cache.b);
        let nu = cache.states.len();
        let mut des = Mat::zeros(c.cond_out, cache.reps * nu);
        let mut dek = Mat::zeros(to, cache.steps.len());
        for oc in 0..dz.ncols() {
            let (tau, j) = (oc / b.max(1), oc % b.max(1));
            add_column(&mut des, tau * nu + cache.states.of[j], &dz, oc, a + to);
            add_column(&mut dek, cache.steps.of[j], &dz, oc, a);
        }
        let dchm = self.linears[3].backward(ps, grads, &cache.chm, &des);
        let dch = mish_backward(&cache.ch, &dchm);
        self.linears[2].backward(ps, grads, &cache.cond_in, &dch);
        let dthm = self.linears[1].backward(ps, grads, &cache.thm, &dek);
        let dth = mish_backward(&cache.th, &dthm);
        self.linears[0].backward(ps, grads, &cache.temb, &dth);
    }
}
