//! The plain C structs and constants of the API: the noise-mode codes, the model shape
//! `lsdppo_model_info` fills, and the operation totals `lsdppo_counts` and
//! `lsdppo_layer_counts` fill, with the one mapping from infer-core's `OpCounts` to them.
//! Not for the opaque handle and counter (see `handles`) or any entry point (see `api`).

use infer_core::spec::MAX_LAYERS;
use infer_core::{LayerCounts, OpCounts};

/// `noise` argument of `lsdppo_act_*`: the deterministic mean path (flight use).
pub const LSDPPO_NOISE_MEAN_PATH: u32 = 0;
/// `noise` argument of `lsdppo_act_*`: DDPM sampling with seeded per-step noise.
pub const LSDPPO_NOISE_DDPM: u32 = 1;
/// Number of per-layer counters (`lsdppo_layer_counts` takes `layer < LSDPPO_MAX_LAYERS`).
pub const LSDPPO_MAX_LAYERS: usize = 14;
const _: () = assert!(LSDPPO_MAX_LAYERS == MAX_LAYERS);

/// What a model is, filled by `lsdppo_model_info`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct LsdppoInfo {
    /// 1 spiking diffusion policy, 2 ANN diffusion MLP.
    pub kind: u32,
    /// Bits of the quantized weights: 8 or 16.
    pub weight_bits: u32,
    /// 1 if the blob carries f32 weights (`lsdppo_act_f32` needs them).
    pub has_f32: u32,
    /// 1 if the blob carries a fine-tuned weight set for the last `k_finetune` steps.
    pub has_finetuned: u32,
    /// 1 if the model uses state-dependent latency injection.
    pub sdli: u32,
    /// Observation length (`obs_len` of `lsdppo_act_*`).
    pub obs_dim: u32,
    /// Action length per step.
    pub action_dim: u32,
    /// Steps per action chunk.
    pub horizon: u32,
    /// `horizon × action_dim` (`out_len` of `lsdppo_act_*`).
    pub chunk_len: u32,
    /// Denoising steps K per chunk.
    pub k_steps: u32,
    /// SNN timesteps T per denoising step.
    pub snn_t: u32,
    /// Spiking residual blocks M (ANN: hidden body layers).
    pub blocks: u32,
    /// Width of the spiking (or body) layers.
    pub hidden: u32,
    /// Weighted layers (indices `0..layer_count` of `lsdppo_layer_counts`).
    pub layer_count: u32,
    /// The blob the model borrows (the address given to `lsdppo_model_open`: no copy).
    pub blob: *const u8,
    /// Bytes of the blob (its stated length, CRC included; padding after it not counted).
    pub blob_len: usize,
}

/// Totals of a counter, filled by `lsdppo_counts`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LsdppoCounts {
    /// Multiply-accumulates of dense layers.
    pub macs: u64,
    /// Spike-triggered accumulates of synaptic layers.
    pub acs: u64,
    /// Spikes emitted.
    pub spikes: u64,
    /// LIF membrane updates.
    pub neuron_updates: u64,
    /// Elements normalised by LayerNorm.
    pub layernorm_elems: u64,
    /// Mish evaluations.
    pub activation_evals: u64,
    /// Sampler multiply-adds.
    pub sampler_ops: u64,
    /// Gaussian samples drawn.
    pub noise_draws: u64,
    /// SDLI gate evaluations.
    pub sdli_gates: u64,
    /// Observation normalisation and action un-normalisation multiply-adds.
    pub normalize_ops: u64,
    /// Denoising steps executed.
    pub denoise_steps: u64,
    /// Action chunks produced.
    pub chunks: u64,
}

impl LsdppoCounts {
    /// The totals of `c` (sums over layers where infer-core counts per layer).
    pub fn of(c: &OpCounts) -> Self {
        let sum = |f: fn(&LayerCounts) -> u64| c.layers.iter().map(f).sum();
        Self {
            macs: c.macs(),
            acs: c.acs(),
            spikes: c.spikes(),
            neuron_updates: c.neuron_updates(),
            layernorm_elems: sum(|l| l.layernorm_elems),
            activation_evals: sum(|l| l.activation_evals),
            sampler_ops: c.sampler_ops,
            noise_draws: c.noise_draws,
            sdli_gates: c.sdli_gates,
            normalize_ops: c.normalize_ops,
            denoise_steps: c.denoise_steps,
            chunks: c.chunks,
        }
    }

    /// The twelve totals in field order (the order of the C struct).
    pub fn to_array(&self) -> [u64; 12] {
        [
            self.macs,
            self.acs,
            self.spikes,
            self.neuron_updates,
            self.layernorm_elems,
            self.activation_evals,
            self.sampler_ops,
            self.noise_draws,
            self.sdli_gates,
            self.normalize_ops,
            self.denoise_steps,
            self.chunks,
        ]
    }
}

/// Counts of one weighted layer, filled by `lsdppo_layer_counts`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LsdppoLayerCounts {
    /// Multiply-accumulates (dense layers).
    pub macs: u64,
    /// Spike-triggered accumulates (synaptic layers).
    pub acs: u64,
    /// Input spike counts received.
    pub spikes_in: u64,
    /// Spikes emitted by the LIF neurons after the layer.
    pub spikes_out: u64,
    /// LIF membrane updates after the layer.
    pub neuron_updates: u64,
    /// Elements normalised by the LayerNorm after the layer.
    pub layernorm_elems: u64,
    /// Mish evaluations after the layer.
    pub activation_evals: u64,
    /// Times the layer ran.
    pub calls: u64,
}
