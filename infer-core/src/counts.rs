//! Event counters and energy models. The kernels increment these fields as they execute
//! work — a dense row adds its fan-in to `macs`, a spike adds its fan-out to `acs` once per
//! unit of its count — so the totals are what ran, not a formula. Energy is a read-out of
//! the counts under a per-operation cost table. Not for timing.
//!
//! Two accountings. The layer counters hold what the kernels **executed**: the condition
//! MLP and the observation's columns of the input projection once per chunk (once per τ
//! with SDLI), the SNN decoder as ACs over spike counts. [`OpCounts::paper_macs`] and
//! [`OpCounts::paper_acs`] hold the **paper** accounting of the same run: every layer at
//! every denoising step, as the paper and DPPO's code run the network — the time,
//! condition, input and decoder layers dense at every step (with SDLI the condition MLP
//! and the e_s columns at every SNN timestep of every step), the block ACs as executed.
//! The paper MACs are the layer shapes times the steps run ([`paper_step_macs`]), the
//! paper ACs are counted.

use crate::spec::{MAX_K, MAX_LAYERS, MAX_T, ModelKind, ModelSpec};

/// Counts of one weighted layer (and the LayerNorm, LIF or Mish that follow it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LayerCounts {
    /// Multiply-accumulates of a dense layer on non-spike input.
    pub macs: u64,
    /// Accumulates of weights triggered by input spikes (count c on fan-out n adds c·n).
    pub acs: u64,
    /// Sum of the input spike counts a synaptic layer received.
    pub spikes_in: u64,
    /// Spikes emitted by the LIF neurons after this layer.
    pub spikes_out: u64,
    /// LIF membrane updates after this layer.
    pub neuron_updates: u64,
    /// Elements normalised by the LayerNorm after this layer.
    pub layernorm_elems: u64,
    /// Mish evaluations after this layer.
    pub activation_evals: u64,
    /// Times the layer ran.
    pub calls: u64,
}

/// Every counter of one or more `act` calls; add calls up by running them on the same value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OpCounts {
    /// Per weighted layer, in execution order (see `ModelSpec::layer_name`).
    pub layers: [LayerCounts; MAX_LAYERS],
    /// MACs per denoising step index t (0 = the last step run).
    pub step_macs: [u64; MAX_K],
    /// ACs per denoising step index t.
    pub step_acs: [u64; MAX_K],
    /// ACs per SNN timestep τ (0-based), summed over steps.
    pub timestep_acs: [u64; MAX_T],
    /// Sampler multiply-adds (x0, μ and noise updates).
    pub sampler_ops: u64,
    /// Gaussian samples drawn.
    pub noise_draws: u64,
    /// SDLI gate evaluations (one per state entry per SNN timestep).
    pub sdli_gates: u64,
    /// Observation normalisation and action un-normalisation multiply-adds.
    pub normalize_ops: u64,
    /// Denoising steps executed.
    pub denoise_steps: u64,
    /// Action chunks produced.
    pub chunks: u64,
    /// Paper accounting: the MACs of every dense layer at every denoising step run.
    pub paper_macs: u64,
    /// Paper accounting: the block ACs executed (the SNN decoder priced as MACs instead).
    pub paper_acs: u64,
}

/// The MACs one denoising step of `spec` costs in the paper accounting: every layer that
/// is not a block synapse, dense at every step (with SDLI the condition MLP and the e_s
/// columns of the input projection once per SNN timestep, the rest once per step).
pub const fn paper_step_macs(spec: &ModelSpec) -> u64 {
    let mut total = 0u64;
    let mut l = 0;
    let reps = match (spec.kind, spec.sdli) {
        (ModelKind::Snn, Some(_)) => spec.snn_t as u64,
        _ => 1,
    };
    while l < spec.layer_count() {
        let g = spec.layer(l);
        let full = (g.fan_in * g.fan_out) as u64;
        total += match l {
            _ if g.synaptic => 0,
            2 | 3 => reps * full,
            4 => {
                let es = spec.cond_out as u64 * g.fan_out as u64;
                full - es + reps * es
            }
            _ => full,
        };
        l += 1;
    }
    total
}

impl Default for OpCounts {
    fn default() -> Self {
        Self {
            layers: [LayerCounts::default(); MAX_LAYERS],
            step_macs: [0; MAX_K],
            step_acs: [0; MAX_K],
            timestep_acs: [0; MAX_T],
            sampler_ops: 0,
            noise_draws: 0,
            sdli_gates: 0,
            normalize_ops: 0,
            denoise_steps: 0,
            chunks: 0,
            paper_macs: 0,
            paper_acs: 0,
        }
    }
}

/// `a.f += b.f` for every listed field `f`.
macro_rules! add_fields {
    ($a:expr, $b:expr; $($field:ident),+ $(,)?) => {
        $($a.$field += $b.$field;)+
    };
}

impl OpCounts {
    /// Adds every counter of `other` (e.g. the counts of another episode) to `self`.
    pub fn add(&mut self, other: &Self) {
        for (a, b) in self.layers.iter_mut().zip(&other.layers) {
            add_fields!(a, b; macs, acs, spikes_in, spikes_out, neuron_updates,
                layernorm_elems, activation_evals, calls);
        }
        let pairs = [
            (&mut self.step_macs[..], &other.step_macs[..]),
            (&mut self.step_acs[..], &other.step_acs[..]),
            (&mut self.timestep_acs[..], &other.timestep_acs[..]),
        ];
        for (a, b) in pairs {
            a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
        }
        add_fields!(self, other; sampler_ops, noise_draws, sdli_gates, normalize_ops,
            denoise_steps, chunks, paper_macs, paper_acs);
    }

    /// All MACs.
    pub fn macs(&self) -> u64 {
        self.layers.iter().map(|l| l.macs).sum()
    }
    /// All ACs.
    pub fn acs(&self) -> u64 {
        self.layers.iter().map(|l| l.acs).sum()
    }
    /// All spikes emitted.
    pub fn spikes(&self) -> u64 {
        self.layers.iter().map(|l| l.spikes_out).sum()
    }
    /// All LIF updates.
    pub fn neuron_updates(&self) -> u64 {
        self.layers.iter().map(|l| l.neuron_updates).sum()
    }
}

/// Energy per operation, in picojoules.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyModel {
    /// Short name used in reports and JSON keys.
    pub name: &'static str,
    /// Energy of one MAC, pJ.
    pub e_mac_pj: f64,
    /// Energy of one AC, pJ.
    pub e_ac_pj: f64,
}

impl EnergyModel {
    /// A named cost table: `e_mac_pj` per MAC, `e_ac_pj` per AC.
    const fn preset(name: &'static str, e_mac_pj: f64, e_ac_pj: f64) -> Self {
        Self {
            name,
            e_mac_pj,
            e_ac_pj,
        }
    }

    /// The paper's 45 nm FP32 figures (Horowitz, ISSCC 2014): MAC 4.6 pJ (3.7 mult + 0.9
    /// add), AC 0.9 pJ. For comparison with the literature.
    pub const FP32_45NM: Self = Self::preset("fp32_45nm", 4.6, 0.9);
    /// 32-bit integer from the same table: MAC 3.1 (mult) + 0.1 (add), AC 0.1. What this
    /// crate's fixed path executes (i32 activations × i8/i16 weights, wide accumulators).
    pub const INT32_45NM: Self = Self::preset("int32_45nm", 3.2, 0.1);
    /// 16-bit adds (0.05 pJ) for ACs, with the 32-bit multiply for MACs (the table has no
    /// 16-bit multiply): a core with 16-bit synaptic accumulators.
    pub const INT16_45NM: Self = Self::preset("int16_45nm", 3.15, 0.05);
    /// 8-bit from the same table: MAC 0.2 (mult) + 0.03 (add), AC 0.03. An int8 accelerator.
    pub const INT8_45NM: Self = Self::preset("int8_45nm", 0.23, 0.03);
    /// Every preset, the paper's first.
    pub const PRESETS: [Self; 4] = [
        Self::FP32_45NM,
        Self::INT32_45NM,
        Self::INT16_45NM,
        Self::INT8_45NM,
    ];

    /// Energy of `macs` and `acs` in microjoules.
    pub fn energy_uj(&self, macs: u64, acs: u64) -> f64 {
        (macs as f64 * self.e_mac_pj + acs as f64 * self.e_ac_pj) * 1e-6
    }

    /// Energy of everything counted in `counts` (executed accounting), µJ.
    pub fn of(&self, counts: &OpCounts) -> f64 {
        self.energy_uj(counts.macs(), counts.acs())
    }

    /// Energy of `counts` in the paper accounting, µJ.
    pub fn of_paper(&self, counts: &OpCounts) -> f64 {
        self.energy_uj(counts.paper_macs, counts.paper_acs)
    }
}
