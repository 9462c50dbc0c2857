//! Cross-check of infer-core's two numeric paths on one blob: the f32 reference and the
//! integer fixed-point path run on the same observations and seeds, and every denoiser call
//! of the fixed path is fed the f32 path's own x^t (quantized to Q16.16), so the spikes of
//! each LIF layer are compared call by call on the same input. The free-running fixed chain
//! gives the action errors and its executed ACs.
//!
//! What it is for: `lsdppo crosscheck` and tests that bound the disagreement of the paths
//! (the agreement floors of the fixed path). What it is not for: the paths themselves
//! (infer-core) or comparing against the trainer's float forward (`export`'s tests).

use infer_core::{
    ActOptions, I8F24, I16F16, Model, ModelKind, NoiseMode, Numeric, OpCounts, Probe, Workspace,
    act_probed,
};
use serde::Serialize;
use sim::record::Normalization;

use crate::diffusion::{Noise, Schedule, sample};
use crate::energy::{observation, quantize};
use crate::export::{normalize_obs, unnormalize_actions};
use crate::layers::{Mat, ParamSet};
use crate::sdp::{NetKind, Sdp};
use crate::{Error, Result};

/// The first spike that differed, in execution order: step K − 1 first; within a step the
/// layers in order, each layer's SNN timesteps in order (infer-core runs an SNN
/// layer-major).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Divergence {
    /// Denoising step index t (K − 1 … 0).
    pub step: usize,
    /// SNN timestep τ (0-based).
    pub tau: usize,
    /// Name of the weighted layer whose LIF neurons fired differently.
    pub layer: &'static str,
    /// Neuron index in that layer.
    pub neuron: usize,
}

/// Spike agreement of one LIF layer over every compared call.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LayerAgreement {
    /// Layer name (`input_proj` for the encoding LIF, `block0.fc1`, …).
    pub name: &'static str,
    /// Spikes of the f32 path.
    pub spikes_f32: u64,
    /// Spikes of the fixed path on the same inputs.
    pub spikes_fixed: u64,
    /// Fraction of neuron updates whose spike was the same on both paths.
    pub agreement: f64,
    /// ACs the layer's product executed on the f32 path (free-running chains; not in the
    /// JSON, whose shape the issue fixes).
    #[serde(skip)]
    pub acs_f32: u64,
    /// The same on the fixed path.
    #[serde(skip)]
    pub acs_fixed: u64,
}

/// What `lsdppo crosscheck --json` prints (its keys are the JSON keys).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Chunks run.
    pub chunks: usize,
    /// Denoiser calls compared (chunks × K).
    pub calls: usize,
    /// Calls in which at least one spike differed.
    pub calls_with_spike_mismatch: usize,
    /// Mean |a_fixed − a_f32| over every action entry of every chunk (raw action units).
    pub action_err_mean: f64,
    /// Largest |a_fixed − a_f32|.
    pub action_err_max: f64,
    /// ACs the f32 path executed (free-running chains).
    pub acs_f32: u64,
    /// ACs the fixed path executed (free-running chains).
    pub acs_fixed: u64,
    /// The first differing spike, or `None` when every spike agreed.
    pub first_divergence: Option<Divergence>,
    /// Per LIF layer, in execution order.
    pub layers: Vec<LayerAgreement>,
    /// infer-core's f32 path against an independent f32 implementation of the same
    /// weights, when one was given (a key of its own, absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub f32_reference: Option<ReferenceReport>,
}

/// A second f32 implementation of the blob's network: the trainer's batched forward on the
/// same f32 weights. Its dense layers round differently from infer-core's (other products),
/// while its spiking layers keep infer-core's summation order (built for bit parity), so
/// on teacher-forced calls it checks spike parity, and its free-running chains show how far
/// two f32 implementations drift apart over a chunk. (For exact arithmetic see
/// `python -m lsdppo_ref.spikes` on a [`CallDump`].)
#[derive(Debug, Clone, Copy)]
pub struct Reference<'a> {
    /// The wiring.
    pub net: &'a Sdp,
    /// The weights (the ones the blob's f32 tensors hold).
    pub params: &'a ParamSet,
    /// The normalisation ranges the blob was exported with.
    pub norm: &'a Normalization,
}

/// Spike agreement of one LIF layer between infer-core's f32 path and the reference.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceLayer {
    /// Layer name, as in [`LayerAgreement::name`].
    pub name: &'static str,
    /// Spikes of the reference on the same inputs.
    pub spikes_reference: u64,
    /// Fraction of neuron updates whose spike was the same on both.
    pub agreement: f64,
}

/// infer-core's f32 path against the reference ([`Reference`]): the same teacher-forced
/// calls (the reference fed infer-core's f32 x^t) and free-running chains from the same
/// seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceReport {
    /// What the reference is (`trainer`).
    pub source: &'static str,
    /// Calls in which at least one spike of the reference differed from infer-core's f32.
    pub calls_with_spike_mismatch: usize,
    /// Largest |ε̂_reference − ε̂_f32| over the teacher-forced calls.
    pub eps_err_max: f64,
    /// Mean |a_reference − a_f32| over every action entry (raw units, free-running).
    pub action_err_mean: f64,
    /// Largest |a_reference − a_f32|.
    pub action_err_max: f64,
    /// Per LIF layer, in execution order.
    pub layers: Vec<ReferenceLayer>,
}

/// Options of a cross-check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Options {
    /// Chunks to run; chunk c uses observation and sampler seed `seed + c`.
    pub chunks: usize,
    /// Base seed.
    pub seed: u64,
    /// Mean path (the default of the command) or DDPM noise.
    pub noise: NoiseMode,
}

/// The LIF layers of `model` in execution order: the input projection, then every block
/// layer (none for an ANN).
fn lif_layers(model: &Model<'_>) -> Vec<usize> {
    let spec = model.spec();
    match spec.kind {
        ModelKind::Snn => (4..spec.layer_count() - 1).collect(),
        ModelKind::Ann => Vec::new(),
    }
}

/// Where slot (t, τ, LIF layer j) of a chunk's spikes starts in a flat buffer.
#[derive(Debug, Clone, Copy)]
struct Slots {
    t_snn: usize,
    lifs: usize,
    width: usize,
}

impl Slots {
    fn of(model: &Model<'_>) -> Self {
        let spec = model.spec();
        Self {
            t_snn: usize::from(spec.snn_t),
            lifs: lif_layers(model).len(),
            width: usize::from(spec.hidden),
        }
    }
    fn len(&self, k: usize) -> usize {
        k * self.t_snn * self.lifs * self.width
    }
    /// The range of (t, τ, layer); `layer` is the weighted-layer index (≥ 4).
    fn range(&self, t: usize, tau: usize, layer: usize) -> std::ops::Range<usize> {
        let j = layer.saturating_sub(4);
        let start = ((t * self.t_snn + tau) * self.lifs + j) * self.width;
        start..start + self.width
    }
}

/// Records what the f32 path saw and emitted: x^t before every step, every spike.
struct Recorder {
    slots: Slots,
    x: Vec<Vec<f32>>,
    eps: Vec<Vec<f32>>,
    spikes: Vec<u8>,
}

impl Probe<f32> for Recorder {
    fn before_step(&mut self, t: usize, x: &mut [f32]) {
        if let Some(slot) = self.x.get_mut(t) {
            slot.clear();
            slot.extend_from_slice(x);
        }
    }
    fn spikes(&mut self, t: usize, tau: usize, layer: usize, spikes: &[u8]) {
        if let Some(dst) = self.spikes.get_mut(self.slots.range(t, tau, layer)) {
            dst.copy_from_slice(spikes);
        }
    }
    fn eps(&mut self, t: usize, eps: &[f32]) {
        if let Some(slot) = self.eps.get_mut(t) {
            slot.clear();
            slot.extend_from_slice(eps);
        }
    }
}

/// Running tallies of the comparison, over all chunks.
#[derive(Debug, Default, PartialEq)]
struct Tally {
    /// Per LIF layer j: (agreeing updates, updates, f32 spikes, fixed spikes).
    layers: Vec<(u64, u64, u64, u64)>,
    mismatched_calls: usize,
    first: Option<Divergence>,
}

/// Feeds the fixed path the recorded x^t and compares its spikes with the recorded ones.
struct Forced<'a> {
    rec: &'a Recorder,
    tally: &'a mut Tally,
    names: &'a [&'static str],
    call_mismatch: bool,
    /// The fixed path's spikes of the chunk, in the recorder's slots (when dumping).
    keep: Option<&'a mut Vec<u8>>,
}

impl Forced<'_> {
    fn end_call(&mut self) {
        if self.call_mismatch {
            self.tally.mismatched_calls += 1;
        }
        self.call_mismatch = false;
    }
}

impl Probe<I8F24> for Forced<'_> {
    fn before_step(&mut self, t: usize, x: &mut [I8F24]) {
        if let Some(want) = self.rec.x.get(t) {
            for (v, &w) in x.iter_mut().zip(want) {
                *v = I8F24::saturating_from_num(w);
            }
        }
    }
    fn spikes(&mut self, t: usize, tau: usize, layer: usize, spikes: &[u8]) {
        let want = self
            .rec
            .spikes
            .get(self.rec.slots.range(t, tau, layer))
            .unwrap_or(&[]);
        if let Some(dst) = self
            .keep
            .as_deref_mut()
            .and_then(|k| k.get_mut(self.rec.slots.range(t, tau, layer)))
        {
            dst.copy_from_slice(spikes);
        }
        let j = layer.saturating_sub(4);
        let Some(row) = self.tally.layers.get_mut(j) else {
            return;
        };
        for (n, (&a, &b)) in want.iter().zip(spikes).enumerate() {
            row.1 += 1;
            row.2 += u64::from(a);
            row.3 += u64::from(b);
            if a == b {
                row.0 += 1;
            } else {
                self.call_mismatch = true;
                if self.tally.first.is_none() {
                    self.tally.first = Some(Divergence {
                        step: t,
                        tau,
                        layer: self.names.get(j).copied().unwrap_or("?"),
                        neuron: n,
                    });
                }
            }
        }
    }
    fn eps(&mut self, _t: usize, _eps: &[I8F24]) {
        self.end_call();
    }
}

/// Every teacher-forced call of a cross-check, for an outside reference (the PyTorch
/// model in f32 or f64) to recompute and compare spike by spike
/// (`lsdppo crosscheck --dump-calls`). Chunk c, step t, SNN timestep τ, LIF layer j,
/// neuron n of the spike arrays sit at `((((c·K + t)·T + τ)·L + j)·H + n`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CallDump {
    /// (chunks, K, T, L, H).
    pub shape: [usize; 5],
    /// Chunk length (the last dimension of `x`).
    pub chunk_len: usize,
    /// Observation length (the last dimension of `obs`).
    pub obs_dim: usize,
    /// The raw observation of each chunk (chunks × obs; the Q16.16 value both paths took).
    pub obs: Vec<f32>,
    /// x^t that infer-core's f32 path saw before step t (chunks × K × chunk_len); the
    /// fixed path was fed the same (in Q8.24).
    pub x: Vec<f32>,
    /// Spikes of infer-core's f32 path (0/1).
    pub spikes_f32: Vec<u8>,
    /// Spikes of the fixed path on the same inputs (0/1).
    pub spikes_fixed: Vec<u8>,
}

impl CallDump {
    /// The dump as a safetensors file: `obs` (chunks, obs) and `x` (chunks, K, chunk) in
    /// f32, `spikes_f32` and `spikes_fixed` (chunks, K, T, L, H) in u8.
    pub fn to_safetensors(&self) -> Result<Vec<u8>> {
        use safetensors::tensor::TensorView;
        let [c, k, t, l, h] = self.shape;
        let f32s = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let (obs, x) = (f32s(&self.obs), f32s(&self.x));
        let tensors = [
            (
                "obs",
                safetensors::Dtype::F32,
                vec![c, self.obs_dim],
                &obs[..],
            ),
            (
                "x",
                safetensors::Dtype::F32,
                vec![c, k, self.chunk_len],
                &x[..],
            ),
            (
                "spikes_f32",
                safetensors::Dtype::U8,
                vec![c, k, t, l, h],
                &self.spikes_f32[..],
            ),
            (
                "spikes_fixed",
                safetensors::Dtype::U8,
                vec![c, k, t, l, h],
                &self.spikes_fixed[..],
            ),
        ];
        let views = tensors
            .into_iter()
            .map(|(n, d, shape, bytes)| TensorView::new(d, shape, bytes).map(|v| (n, v)))
            .collect::<std::result::Result<Vec<_>, _>>()
            .map_err(|e| Error::Spec(format!("call dump: {e}")))?;
        safetensors::serialize(views, None).map_err(|e| Error::Spec(format!("call dump: {e}")))
    }
}

/// Running tallies of infer-core's f32 path against the reference.
#[derive(Debug, Default)]
struct RefTally {
    /// Per LIF layer j: (agreeing updates, updates, reference spikes).
    layers: Vec<(u64, u64, u64)>,
    mismatched_calls: usize,
    eps_err_max: f64,
}

impl Reference<'_> {
    /// Checks that the reference has the blob's shape, so every index below is in range
    /// (that its weights are the blob's is the caller's check).
    fn check(&self, spec: &infer_core::ModelSpec) -> Result<()> {
        let c = &self.net.config;
        let n = self.norm;
        let same = c.obs_dim == usize::from(spec.obs_dim)
            && c.action_dim == usize::from(spec.action_dim)
            && c.chunk_len() == spec.chunk_len()
            && c.k_steps == usize::from(spec.k_steps)
            && c.hidden == usize::from(spec.hidden)
            && c.blocks == usize::from(spec.blocks)
            && c.snn_t == usize::from(spec.snn_t)
            && (c.kind == NetKind::Snn) == (spec.kind == ModelKind::Snn)
            && n.obs_min.len() == c.obs_dim
            && n.obs_max.len() == c.obs_dim
            && n.action_min.len() == c.action_dim
            && n.action_max.len() == c.action_dim;
        if !same {
            return Err(Error::Spec(
                "the f32 reference is not a network of the blob's shape".into(),
            ));
        }
        if spec.has_finetuned {
            return Err(Error::Spec(
                "the f32 reference holds one weight set; the blob carries a fine-tuned second one"
                    .into(),
            ));
        }
        Ok(())
    }

    /// One chunk's K calls in one batch (column t: the x^t infer-core's f32 path saw at
    /// step t), compared spike by spike with what that path emitted.
    fn teacher_forced(&self, rec: &Recorder, obs: &[f32], psi: f32, tally: &mut RefTally) {
        let c = &self.net.config;
        let (k, a, tt) = (c.k_steps, c.chunk_len(), c.snn_t);
        let x = Mat::from_fn(a, k, |i, t| {
            rec.x.get(t).and_then(|x| x.get(i)).copied().unwrap_or(0.0)
        });
        let s1 = normalize_obs(self.norm, obs);
        let s = Mat::from_fn(s1.nrows(), k, |i, _| s1[(i, 0)]);
        let steps: Vec<usize> = (0..k).collect();
        let (eps, cache) = self.net.forward(self.params, &x, &steps, &s, psi);
        for t in 0..k {
            let want = rec.eps.get(t).map_or(&[][..], Vec::as_slice);
            for (i, &w) in want.iter().enumerate().take(a) {
                let e = (f64::from(eps[(i, t)]) - f64::from(w)).abs();
                tally.eps_err_max = tally.eps_err_max.max(e);
            }
        }
        let mut mismatch = vec![false; k];
        for (j, u) in cache.lif_membranes().into_iter().enumerate() {
            let Some(row) = tally.layers.get_mut(j) else {
                continue;
            };
            let n = u.nrows();
            for (t, hit) in mismatch.iter_mut().enumerate() {
                for tau in 0..tt {
                    let want = rec
                        .spikes
                        .get(rec.slots.range(t, tau, 4 + j))
                        .unwrap_or(&[]);
                    let col = tau * k + t;
                    let us = u.as_slice().get(col * n..(col + 1) * n).unwrap_or(&[]);
                    for (&w, &uu) in want.iter().zip(us) {
                        let sp = u8::from(self.net.fires(uu));
                        row.1 += 1;
                        row.2 += u64::from(sp);
                        if sp == w {
                            row.0 += 1;
                        } else {
                            *hit = true;
                        }
                    }
                }
            }
        }
        tally.mismatched_calls += mismatch.iter().filter(|&&m| m).count();
    }

    /// The reference's free-running chains for `states` (normalised, one per chunk) from
    /// `seeds`, in raw action units, one chunk after another.
    fn chains(
        &self,
        states: &[Mat],
        seeds: &[u64],
        noise: NoiseMode,
        psi: f32,
        std_floor: f32,
    ) -> Vec<f32> {
        let c = &self.net.config;
        let s = Mat::from_fn(c.obs_dim, states.len(), |i, j| states[j][(i, 0)]);
        let sched = Schedule::new(c.k_steps, std_floor);
        let noise = match noise {
            NoiseMode::MeanPath => Noise::MeanPath,
            _ => Noise::Ddpm,
        };
        let x = sample(self.net, self.params, &sched, &s, seeds, noise, psi);
        (0..states.len())
            .flat_map(|j| {
                let col = Mat::from_fn(x.nrows(), 1, |i, _| x[(i, j)]);
                unnormalize_actions(self.norm, &col, c.action_dim)
            })
            .collect()
    }
}

/// Caller-owned workspace and output of one path.
struct Run<V: Numeric> {
    values: Vec<V::Work>,
    spikes: Vec<u8>,
    out: Vec<V>,
}

impl<V: Numeric> Run<V> {
    fn new(model: &Model<'_>) -> Self {
        let size = model.workspace_size();
        Self {
            values: vec![V::Work::default(); size.values],
            spikes: vec![0; size.spikes],
            out: vec![V::default(); model.spec().chunk_len()],
        }
    }

    fn act(
        &mut self,
        model: &Model<'_>,
        obs: &[V],
        opts: ActOptions,
        counts: &mut OpCounts,
        probe: &mut dyn Probe<V::Work>,
    ) -> Result<()> {
        let mut ws = Workspace::new(&mut self.values, &mut self.spikes);
        act_probed(model, obs, opts, &mut ws, counts, &mut self.out, probe)
            .map_err(|e| Error::Infer(e.to_string()))
    }
}

/// Runs the cross-check of `model` (which must carry f32 weights).
pub fn crosscheck(model: &Model<'_>, opts: Options) -> Result<Report> {
    crosscheck_against(model, opts, None, None)
}

/// [`crosscheck`], and with `reference` also infer-core's f32 path against that
/// independent f32 implementation of the same weights ([`Report::f32_reference`]).
pub fn crosscheck_against(
    model: &Model<'_>,
    opts: Options,
    reference: Option<Reference<'_>>,
    mut dump: Option<&mut CallDump>,
) -> Result<Report> {
    let spec = *model.spec();
    if let Some(r) = &reference {
        r.check(&spec)?;
    }
    let psi = spec.sdli.map_or(0.0, |p| p.psi);
    if !spec.has_f32 {
        return Err(Error::Infer(
            "the blob carries no f32 weights: export it without --no-f32 to cross-check".into(),
        ));
    }
    let k = usize::from(spec.k_steps);
    let lifs = lif_layers(model);
    let names: Vec<&'static str> = lifs.iter().map(|&l| spec.layer_name(l)).collect();
    let slots = Slots::of(model);
    let mut rec = Recorder {
        slots,
        x: vec![Vec::new(); k],
        eps: vec![Vec::new(); k],
        spikes: vec![0; slots.len(k)],
    };
    let mut ref_tally = RefTally {
        layers: vec![(0, 0, 0); lifs.len()],
        ..RefTally::default()
    };
    let (mut ref_states, mut ref_seeds, mut f32_outs) = (Vec::new(), Vec::new(), Vec::new());
    let mut fixed_spikes = vec![0u8; slots.len(k)];
    if let Some(d) = dump.as_deref_mut() {
        *d = CallDump {
            shape: [opts.chunks, k, slots.t_snn, slots.lifs, slots.width],
            chunk_len: spec.chunk_len(),
            obs_dim: usize::from(spec.obs_dim),
            ..CallDump::default()
        };
    }
    let mut tally = Tally {
        layers: vec![(0, 0, 0, 0); lifs.len()],
        ..Tally::default()
    };
    let (mut f32_run, mut fixed_run) = (Run::<f32>::new(model), Run::<I16F16>::new(model));
    let (mut c32, mut cq, mut scratch) = (
        OpCounts::default(),
        OpCounts::default(),
        OpCounts::default(),
    );
    let (mut err_sum, mut err_max, mut entries) = (0.0f64, 0.0f64, 0usize);
    for c in 0..opts.chunks {
        let seed = opts.seed.wrapping_add(c as u64);
        // Both paths take the same observation: the fixed path's API takes it in Q16.16,
        // so the f32 path gets that value too (exact in f32 below ±256). What is compared
        // is then the arithmetic of the two paths, not the rounding of their input.
        let obs_q = quantize(&observation(model, seed));
        let obs: Vec<f32> = obs_q.iter().map(|v| v.to_num::<f32>()).collect();
        let act_opts = ActOptions {
            seed,
            noise: opts.noise,
        };
        f32_run.act(model, &obs, act_opts, &mut c32, &mut rec)?;
        if let Some(r) = &reference {
            r.teacher_forced(&rec, &obs, psi, &mut ref_tally);
            ref_states.push(normalize_obs(r.norm, &obs));
            ref_seeds.push(seed);
            f32_outs.extend_from_slice(&f32_run.out);
        }
        let mut forced = Forced {
            rec: &rec,
            tally: &mut tally,
            names: &names,
            call_mismatch: false,
            keep: dump.as_ref().map(|_| &mut fixed_spikes),
        };
        fixed_run.act(model, &obs_q, act_opts, &mut scratch, &mut forced)?;
        if let Some(d) = dump.as_deref_mut() {
            d.obs.extend_from_slice(&obs);
            for xt in &rec.x {
                d.x.extend_from_slice(xt);
            }
            d.spikes_f32.extend_from_slice(&rec.spikes);
            d.spikes_fixed.extend_from_slice(&fixed_spikes);
        }
        fixed_run.act(model, &obs_q, act_opts, &mut cq, &mut infer_core::NoProbe)?;
        for (a, q) in f32_run.out.iter().zip(&fixed_run.out) {
            let e = (f64::from(*a) - q.to_num::<f64>()).abs();
            err_sum += e;
            err_max = err_max.max(e);
            entries += 1;
        }
    }
    let layers = names
        .iter()
        .zip(&lifs)
        .zip(&tally.layers)
        .map(|((&name, &l), &(same, all, s32, sq))| LayerAgreement {
            name,
            spikes_f32: s32,
            spikes_fixed: sq,
            acs_f32: c32.layers.get(l).map_or(0, |c| c.acs),
            acs_fixed: cq.layers.get(l).map_or(0, |c| c.acs),
            agreement: if all == 0 {
                1.0
            } else {
                same as f64 / all as f64
            },
        })
        .collect();
    let f32_reference = reference.map(|r| {
        let chains = r.chains(&ref_states, &ref_seeds, opts.noise, psi, spec.std_floor);
        let errs: Vec<f64> = chains
            .iter()
            .zip(&f32_outs)
            .map(|(&a, &b)| (f64::from(a) - f64::from(b)).abs())
            .collect();
        ReferenceReport {
            source: "trainer",
            calls_with_spike_mismatch: ref_tally.mismatched_calls,
            eps_err_max: ref_tally.eps_err_max,
            action_err_mean: if errs.is_empty() {
                0.0
            } else {
                errs.iter().sum::<f64>() / errs.len() as f64
            },
            action_err_max: errs.iter().copied().fold(0.0, f64::max),
            layers: names
                .iter()
                .zip(&ref_tally.layers)
                .map(|(&name, &(same, all, sr))| ReferenceLayer {
                    name,
                    spikes_reference: sr,
                    agreement: if all == 0 {
                        1.0
                    } else {
                        same as f64 / all as f64
                    },
                })
                .collect(),
        }
    });
    Ok(Report {
        f32_reference,
        chunks: opts.chunks,
        calls: opts.chunks * k,
        calls_with_spike_mismatch: tally.mismatched_calls,
        action_err_mean: if entries == 0 {
            0.0
        } else {
            err_sum / entries as f64
        },
        action_err_max: err_max,
        acs_f32: c32.acs(),
        acs_fixed: cq.acs(),
        first_divergence: tally.first,
        layers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{Preset, preset_spec, synthetic_blob};

    fn small() -> infer_core::ModelSpec {
        let mut s = preset_spec(Preset::Cpu, ModelKind::Snn, 9);
        (s.hidden, s.cond_hidden, s.k_steps, s.k_finetune) = (32, 32, 6, 3);
        s
    }

    /// The cross-check of `blob` over `chunks` mean-path chunks from base seed `seed`.
    fn mean_path(blob: &[u8], chunks: usize, seed: u64) -> Report {
        let model = Model::from_bytes(blob).expect("model");
        let opts = Options {
            chunks,
            seed,
            noise: NoiseMode::MeanPath,
        };
        crosscheck(&model, opts).expect("crosscheck")
    }

    #[test]
    fn report_shape_and_invariants_on_a_synthetic_model() {
        let spec = small();
        let blob = synthetic_blob(&spec, 3).expect("blob");
        let r = mean_path(&blob, 4, 1);
        assert_eq!((r.chunks, r.calls), (4, 4 * usize::from(spec.k_steps)));
        assert_eq!(r.layers.len(), 1 + 2 * usize::from(spec.blocks));
        assert_eq!(r.layers[0].name, "input_proj");
        assert!(r.layers.iter().all(|l| (0.0..=1.0).contains(&l.agreement)));
        assert!(
            r.layers.iter().any(|l| l.spikes_f32 > 0),
            "the model spikes"
        );
        assert!(r.acs_f32 > 0 && r.acs_fixed > 0);
        // Per layer: the encoding layer is dense (no ACs), the block layers' ACs add up to
        // the total less the decoder's.
        assert_eq!((r.layers[0].acs_f32, r.layers[0].acs_fixed), (0, 0));
        let block_acs: u64 = r.layers.iter().map(|l| l.acs_f32).sum();
        assert!(block_acs > 0 && block_acs < r.acs_f32);
        assert!(r.action_err_max >= r.action_err_mean && r.action_err_mean >= 0.0);
        assert!(r.calls_with_spike_mismatch <= r.calls);
        // A divergence is reported exactly when some call mismatched, and names a layer.
        assert_eq!(
            r.first_divergence.is_some(),
            r.calls_with_spike_mismatch > 0
        );
        if let Some(d) = r.first_divergence {
            assert!(d.step < usize::from(spec.k_steps) && d.tau < usize::from(spec.snn_t));
            assert!(r.layers.iter().any(|l| l.name == d.layer));
        }
        let json = serde_json::to_value(&r).expect("json");
        for key in [
            "chunks",
            "calls",
            "calls_with_spike_mismatch",
            "action_err_mean",
            "action_err_max",
            "acs_f32",
            "acs_fixed",
            "first_divergence",
            "layers",
        ] {
            assert!(json.get(key).is_some(), "{key}");
        }
        assert_eq!(json.as_object().map(|o| o.len()), Some(9));
    }

    #[test]
    fn a_flipped_spike_is_counted_and_is_the_first_divergence() {
        let spec = small();
        let blob = synthetic_blob(&spec, 3).expect("blob");
        let model = Model::from_bytes(&blob).expect("model");
        let slots = Slots::of(&model);
        let k = usize::from(spec.k_steps);
        let mut rec = Recorder {
            slots,
            x: vec![vec![0.25; spec.chunk_len()]; k],
            eps: vec![Vec::new(); k],
            spikes: vec![0; slots.len(k)],
        };
        let width = usize::from(spec.hidden);
        let mut pattern = vec![0u8; width];
        pattern[3] = 1;
        rec.spikes(5, 1, 6, &pattern);
        let mut tally = Tally {
            layers: vec![(0, 0, 0, 0); slots.lifs],
            ..Tally::default()
        };
        let names = ["input_proj", "block0.fc1", "block0.fc2", "b1", "b2"];
        let mut forced = Forced {
            rec: &rec,
            tally: &mut tally,
            names: &names,
            call_mismatch: false,
            keep: None,
        };
        // The forced input is the recorded x^t in Q8.24.
        let mut x = vec![I8F24::ZERO; spec.chunk_len()];
        forced.before_step(5, &mut x);
        assert!(x.iter().all(|v| v.to_bits() == 1 << 22));
        // The same spikes agree; one flipped neuron (7) is a mismatch of that call only.
        forced.spikes(5, 1, 6, &pattern);
        forced.eps(5, &[]);
        let mut flipped = pattern.clone();
        flipped[7] = 1;
        forced.spikes(5, 1, 6, &flipped);
        forced.spikes(5, 2, 6, &flipped);
        forced.eps(5, &[]);
        assert_eq!(tally.mismatched_calls, 1);
        let first = Divergence {
            step: 5,
            tau: 1,
            layer: "block0.fc2",
            neuron: 7,
        };
        assert_eq!(tally.first, Some(first));
        let w = width as u64;
        // Layer 6 is LIF slot 2: 3 updates of `width` neurons. τ = 2 was recorded silent,
        // so there both spikes of `flipped` disagree: 3 disagreements, f32 spikes 1 + 1 + 0,
        // fixed 1 + 2 + 2.
        assert_eq!(tally.layers[2], (3 * w - 3, 3 * w, 2, 5));
    }

    #[test]
    fn an_ann_has_no_spike_layers_and_a_blob_without_f32_is_an_error() {
        let spec = small().ann_equivalent();
        let blob = synthetic_blob(&spec, 3).expect("blob");
        let r = mean_path(&blob, 2, 0);
        assert!(r.layers.is_empty() && r.first_divergence.is_none());
        assert_eq!(
            (r.acs_f32, r.acs_fixed, r.calls_with_spike_mismatch),
            (0, 0, 0)
        );
        let mut no_f32 = small();
        no_f32.has_f32 = false;
        let blob = synthetic_blob(&no_f32, 3).expect("blob");
        let model = Model::from_bytes(&blob).expect("model");
        let opts = Options {
            chunks: 2,
            seed: 0,
            noise: NoiseMode::MeanPath,
        };
        assert!(crosscheck(&model, opts).is_err());
    }

    /// The synthetic tensors with every weight moved onto a grid of 2^−14, which the
    /// 16-bit quantization of every layer of this shape holds exactly (each row keeps at
    /// least 14 fractional bits): the two paths then run the same network, and whatever
    /// still differs is the fixed path's arithmetic.
    struct OnGrid(infer_core::synthetic::SyntheticSource);

    impl infer_core::TensorSource for OnGrid {
        fn get(&self, t: infer_core::SourceTensor, i: usize) -> f32 {
            let v = self.0.get(t, i);
            match t {
                infer_core::SourceTensor::Weight(_) => (v * 16384.0).round() / 16384.0,
                _ => v,
            }
        }
    }

    fn cpu_width() -> infer_core::ModelSpec {
        let mut s = preset_spec(Preset::Cpu, ModelKind::Snn, 31);
        s.k_steps = 10;
        s
    }

    /// Issue 16's agreement floors on a random CPU-width blob: spikes differ on at most 2 %
    /// of the denoiser calls. The action errors of a random network are dominated by the
    /// rare chunk whose mean path ends in another mode after one flipped spike, so they
    /// are asserted on the network both paths hold exactly (next test).
    #[test]
    fn spikes_agree_on_a_random_cpu_width_blob() {
        let spec = cpu_width();
        let blob = synthetic_blob(&spec, 0).expect("blob");
        let r = mean_path(&blob, 30, 0);
        let share = r.calls_with_spike_mismatch as f64 / r.calls as f64;
        assert!(share <= 0.02, "{share} of {} calls mismatched", r.calls);
    }

    /// With weights both paths hold exactly, the fixed path (Q8.24 values, exact
    /// LayerNorm statistics, exp-based Mish) agrees with f32 on every spike, and its
    /// actions lie within the floors (mean ≤ 0.002, max ≤ 0.02) by orders of magnitude.
    #[test]
    fn arithmetic_agrees_when_the_weights_are_exact() {
        let spec = cpu_width();
        let src = OnGrid(infer_core::synthetic::SyntheticSource::new(spec, 0));
        let mut blob = vec![0u8; infer_core::blob_len(&spec).expect("len")];
        infer_core::write_blob(&spec, &src, &mut blob).expect("blob");
        let r = mean_path(&blob, 30, 0);
        assert_eq!(r.calls_with_spike_mismatch, 0, "{:?}", r.first_divergence);
        assert!(
            r.action_err_mean <= 1e-4 && r.action_err_max <= 1e-3,
            "mean {} max {}",
            r.action_err_mean,
            r.action_err_max
        );
    }

    /// A trainer network, its normalisation and its exported blob.
    fn trainer_model(sdli: bool, hidden: usize) -> (Sdp, ParamSet, Normalization, Vec<u8>) {
        let mut cfg = crate::sdp::SdpConfig::cpu_default(9, 3);
        (cfg.hidden, cfg.cond_hidden, cfg.k_steps, cfg.k_finetune) = (hidden, 24, 8, 4);
        cfg.sdli = sdli.then(crate::sdp::SdliConfig::default);
        let mut ps = ParamSet::new();
        let net = Sdp::new(cfg, &mut ps, 7);
        for n in &net.norms {
            ps.tensors[n.gain] *= 1.5;
        }
        let norm = Normalization {
            obs_min: (0..9).map(|i| -1.0 - 0.1 * i as f32).collect(),
            obs_max: (0..9).map(|i| 1.0 + 0.05 * i as f32).collect(),
            action_min: vec![-0.5, -0.6, -0.7],
            action_max: vec![0.7, 0.8, 0.9],
        };
        let blob = crate::export::blob(&net, &ps, &norm, crate::export::ExportOptions::default())
            .expect("blob");
        (net, ps, norm, blob)
    }

    #[test]
    fn the_trainer_reference_agrees_with_infer_core_f32_and_a_changed_one_does_not() {
        let opts = |chunks, seed| Options {
            chunks,
            seed,
            noise: NoiseMode::MeanPath,
        };
        for sdli in [false, true] {
            let (net, ps, norm, blob) = trainer_model(sdli, 32);
            let model = Model::from_bytes(&blob).expect("model");
            let opts = opts(6, 2);
            let same = Reference {
                net: &net,
                params: &ps,
                norm: &norm,
            };
            let mut dump = CallDump::default();
            let r = crosscheck_against(&model, opts, Some(same), Some(&mut dump)).expect("run");
            let f = r.f32_reference.expect("reference report");
            assert!(f.layers.iter().any(|l| l.spikes_reference > 0), "it spikes");
            // The trainer's spiking layers keep infer-core's summation order: every spike
            // agrees; ε̂ differs by the dense layers' rounding only.
            assert_eq!(f.calls_with_spike_mismatch, 0, "{f:?}");
            assert!(f.eps_err_max < 1e-4, "{}", f.eps_err_max);
            assert!(f.action_err_max < 1e-3, "{}", f.action_err_max);
            // The dump holds every call of both paths.
            let [c, k, t, l, h] = dump.shape;
            assert_eq!((c, k), (6, 8));
            assert_eq!(dump.spikes_f32.len(), c * k * t * l * h);
            assert_eq!(dump.spikes_fixed.len(), dump.spikes_f32.len());
            assert_eq!(dump.x.len(), c * k * dump.chunk_len);
            assert_eq!(dump.obs.len(), c * dump.obs_dim);
            let st = dump.to_safetensors().expect("safetensors");
            let parsed = safetensors::SafeTensors::deserialize(&st).expect("parse");
            assert_eq!(
                parsed.tensor("spikes_fixed").expect("t").shape(),
                [c, k, t, l, h]
            );
            // A reference whose encoding currents are shifted (the input projection's
            // LayerNorm shift; a shift of its bias alone would be normalised away)
            // disagrees.
            let mut moved = ps.clone();
            let shift = net.norms[0].shift;
            moved.tensors[shift].iter_mut().for_each(|v| *v += 0.5);
            let other = Reference {
                net: &net,
                params: &moved,
                norm: &norm,
            };
            let r = crosscheck_against(&model, opts, Some(other), None).expect("run");
            let f = r.f32_reference.expect("reference report");
            assert!(
                f.calls_with_spike_mismatch > 0 && f.eps_err_max > 1e-3,
                "{f:?}"
            );
            assert!(f.layers.iter().any(|l| l.agreement < 1.0));
        }
        // A reference of another shape is an error, not a panic.
        let (net, ps, norm, _) = trainer_model(false, 32);
        let (_, _, _, other_blob) = trainer_model(false, 16);
        let model = Model::from_bytes(&other_blob).expect("model");
        let r = Reference {
            net: &net,
            params: &ps,
            norm: &norm,
        };
        assert!(crosscheck_against(&model, opts(1, 0), Some(r), None).is_err());
    }
}
