//! The shape of a model: every header value of a blob as one plain struct, the layer list
//! it implies, and the range checks shared by the writer and the reader (so what one
//! accepts the other accepts). Not for parsing bytes (see `format`) or running layers.

use crate::error::WriteError;

/// Largest number of spiking residual blocks (SNN) or hidden body layers (ANN).
pub const MAX_BLOCKS: usize = 4;
/// Largest number of weighted layers in a model (SNN: 5 + 2·M + 1).
pub const MAX_LAYERS: usize = 5 + 2 * MAX_BLOCKS + 1;
/// Largest number of denoising steps K.
pub const MAX_K: usize = 128;
/// Largest number of SNN timesteps T.
pub const MAX_T: usize = 16;
/// Largest width of any layer. Together with 16-bit weights and spike counts of at most
/// `MAX_BLOCKS + 1` this keeps every accumulator of the fixed path from overflowing
/// (see the crate docs, "Fixed-point arithmetic").
pub const MAX_WIDTH: usize = 4096;

/// Which network a blob holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    /// The spiking diffusion policy (SDP) of the ARCHITECTURE contract.
    Snn,
    /// The ANN diffusion MLP of the DP/DPPO baselines: time MLP, condition MLP, then a Mish
    /// MLP body `[x, e_k, e_s] → H → … → H → horizon·action_dim`.
    Ann,
}

impl ModelKind {
    /// The byte stored in the header.
    pub const fn code(self) -> u8 {
        match self {
            Self::Snn => 1,
            Self::Ann => 2,
        }
    }

    /// The kind of a header byte.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Self::Snn),
            2 => Some(Self::Ann),
            _ => None,
        }
    }
}

/// Parameters of state-dependent latency injection (paper Sec. III-B).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SdliParams {
    /// Lower latency bound T_min (SNN timesteps).
    pub t_min: f32,
    /// Upper latency bound T_max (SNN timesteps).
    pub t_max: f32,
    /// Gate strength ψ used at inference (ψ_max after warm-up).
    pub psi: f32,
    /// Sigmoid smoothness κ.
    pub kappa: f32,
    /// η in the min-max normalisation of the state.
    pub eta: f32,
    /// `true`: the inverted gate σ((δ − τ)/κ) ("early timesteps see the state more").
    pub inverted: bool,
}

impl SdliParams {
    /// The paper's defaults: T_min 1, T_max 3, ψ 0.2, κ 0.9, η 1e-6, not inverted.
    pub const PAPER: Self = Self {
        t_min: 1.0,
        t_max: 3.0,
        psi: 0.2,
        kappa: 0.9,
        eta: 1e-6,
        inverted: false,
    };
}

/// Every header value of a model blob.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSpec {
    /// SNN or ANN.
    pub kind: ModelKind,
    /// Task id 0..=4 (hatch, stow, cap, panel, drawer) or 255 for none.
    pub task: u8,
    /// Bits of the quantized weights: 8, 16, or 32 — two i16 planes per weight, the row's
    /// i16 rounding and an i16 residual 2⁻¹⁵ below it (31 significant bits; every product
    /// runs once per plane, so twice the ACs and MACs of 16).
    pub weight_bits: u8,
    /// Whether the blob also carries f32 weights (needed by the f32 path).
    pub has_f32: bool,
    /// Whether the blob carries a second, fine-tuned weight set used for the last
    /// `k_finetune` denoising steps (t < K'); the first set runs the others (DPPO's frozen
    /// base and trainable copy).
    pub has_finetuned: bool,
    /// Observation length.
    pub obs_dim: u16,
    /// Action length per step.
    pub action_dim: u16,
    /// Action chunk length (steps per chunk).
    pub horizon: u16,
    /// Denoising steps K.
    pub k_steps: u16,
    /// Fine-tuned denoising steps K' (informational for the sampler; ≤ K).
    pub k_finetune: u16,
    /// SNN timesteps T (1 for ANN).
    pub snn_t: u16,
    /// Spiking residual blocks M (SNN) or hidden body layers (ANN, ≥ 1).
    pub blocks: u16,
    /// Sinusoidal time-embedding length.
    pub time_dim: u16,
    /// Time MLP hidden width.
    pub time_hidden: u16,
    /// Time MLP output width (e_k).
    pub time_out: u16,
    /// Condition MLP hidden width.
    pub cond_hidden: u16,
    /// Condition MLP output width (e_s).
    pub cond_out: u16,
    /// Width H of the spiking layers (SNN) or of every body layer (ANN).
    pub hidden: u16,
    /// LIF decay β.
    pub lif_beta: f32,
    /// LIF threshold u_thr.
    pub lif_threshold: f32,
    /// LayerNorm ε.
    pub ln_eps: f32,
    /// SDLI parameters, or `None` when the model does not use SDLI.
    pub sdli: Option<SdliParams>,
    /// Lower bound of the sampler's per-step noise std (DPPO evaluation uses 1e-3).
    pub std_floor: f32,
}

impl ModelSpec {
    /// The CPU default SDP of this project: widths 256, M = 2, T = 3, K = 20.
    pub const fn cpu_default(obs_dim: u16, action_dim: u16) -> Self {
        Self {
            kind: ModelKind::Snn,
            task: 255,
            weight_bits: 16,
            has_f32: true,
            has_finetuned: false,
            obs_dim,
            action_dim,
            horizon: 4,
            k_steps: 20,
            k_finetune: 10,
            snn_t: 3,
            blocks: 2,
            time_dim: 32,
            time_hidden: 64,
            time_out: 32,
            cond_hidden: 256,
            cond_out: 64,
            hidden: 256,
            lif_beta: 0.9,
            lif_threshold: 1.0,
            ln_eps: 1e-5,
            sdli: None,
            std_floor: 1e-3,
        }
    }

    /// The paper's SDP: widths 2048, M = 1, time 32, condition [512, 64], K = 20.
    pub const fn paper(obs_dim: u16, action_dim: u16) -> Self {
        let mut s = Self::cpu_default(obs_dim, action_dim);
        s.hidden = 2048;
        s.blocks = 1;
        s.cond_hidden = 512;
        s
    }

    /// The same widths as an ANN diffusion MLP with two hidden body layers ("hidden [H, H]"),
    /// the baseline an SNN's energy is compared with.
    pub const fn ann_equivalent(&self) -> Self {
        let mut s = *self;
        s.kind = ModelKind::Ann;
        s.blocks = 2;
        s.snn_t = 1;
        s.sdli = None;
        s
    }

    /// Length of one action chunk, `horizon × action_dim`.
    pub const fn chunk_len(&self) -> usize {
        self.horizon as usize * self.action_dim as usize
    }

    /// Length of the input `[x^k, e_k, e_s]` of the input projection / first body layer.
    pub const fn z_in_len(&self) -> usize {
        self.chunk_len() + self.time_out as usize + self.cond_out as usize
    }

    /// Number of weighted layers (see [`Self::layer`]).
    pub const fn layer_count(&self) -> usize {
        match self.kind {
            ModelKind::Snn => 5 + 2 * self.blocks as usize + 1,
            ModelKind::Ann => 4 + self.blocks as usize + 1,
        }
    }

    /// Geometry of weighted layer `i` (`i < layer_count()`), in execution order.
    pub const fn layer(&self, i: usize) -> LayerGeom {
        let h = self.hidden as usize;
        let (t_in, t_h, t_out) = (
            self.time_dim as usize,
            self.time_hidden as usize,
            self.time_out as usize,
        );
        let (obs, c_h, c_out) = (
            self.obs_dim as usize,
            self.cond_hidden as usize,
            self.cond_out as usize,
        );
        const fn dense(fan_in: usize, fan_out: usize, mish: bool) -> LayerGeom {
            LayerGeom {
                fan_in,
                fan_out,
                synaptic: false,
                mish,
                layer_norm: false,
            }
        }
        match i {
            0 => dense(t_in, t_h, true),
            1 => dense(t_h, t_out, false),
            2 => dense(obs, c_h, true),
            3 => dense(c_h, c_out, false),
            _ => match self.kind {
                ModelKind::Snn => {
                    let last = 5 + 2 * self.blocks as usize;
                    if i == 4 {
                        LayerGeom {
                            fan_in: self.z_in_len(),
                            fan_out: h,
                            synaptic: false,
                            mish: false,
                            layer_norm: true,
                        }
                    } else if i < last {
                        LayerGeom {
                            fan_in: h,
                            fan_out: h,
                            synaptic: true,
                            mish: false,
                            layer_norm: true,
                        }
                    } else {
                        dense(h, self.chunk_len(), false)
                    }
                }
                ModelKind::Ann => {
                    let last = 4 + self.blocks as usize;
                    if i == 4 {
                        dense(self.z_in_len(), h, true)
                    } else if i < last {
                        dense(h, h, true)
                    } else {
                        dense(h, self.chunk_len(), false)
                    }
                }
            },
        }
    }

    /// A stable name of layer `i` for reports ("time.fc1", "block0.fc2", "decoder", ...).
    pub const fn layer_name(&self, i: usize) -> &'static str {
        const SNN_BLOCKS: [&str; 2 * MAX_BLOCKS] = [
            "block0.fc1",
            "block0.fc2",
            "block1.fc1",
            "block1.fc2",
            "block2.fc1",
            "block2.fc2",
            "block3.fc1",
            "block3.fc2",
        ];
        const ANN_BODY: [&str; MAX_BLOCKS] = ["body.fc1", "body.fc2", "body.fc3", "body.fc4"];
        match i {
            0 => "time.fc1",
            1 => "time.fc2",
            2 => "cond.fc1",
            3 => "cond.fc2",
            _ => {
                if i + 1 == self.layer_count() {
                    return "decoder";
                }
                match self.kind {
                    ModelKind::Snn if i == 4 => "input_proj",
                    ModelKind::Snn if i - 5 < SNN_BLOCKS.len() => SNN_BLOCKS[i - 5],
                    ModelKind::Ann if i - 4 < ANN_BODY.len() => ANN_BODY[i - 4],
                    _ => "?",
                }
            }
        }
    }

    /// Checks every value against the ranges the format allows.
    pub fn check(&self) -> Result<(), WriteError> {
        let bad = |what| Err(WriteError::BadSpec(what));
        let w = |x: u16| x >= 1 && x as usize <= MAX_WIDTH;
        if self.task > 4 && self.task != 255 {
            return bad("task id must be 0..=4 or 255");
        }
        if !matches!(self.weight_bits, 8 | 16 | 32) {
            return bad("weight_bits must be 8, 16 or 32");
        }
        if !(w(self.obs_dim) && w(self.action_dim) && w(self.horizon)) {
            return bad("obs_dim, action_dim and horizon must be 1..=4096");
        }
        if self.chunk_len() > MAX_WIDTH || self.z_in_len() > MAX_WIDTH {
            return bad("horizon × action_dim + time_out + cond_out must be ≤ 4096");
        }
        if self.k_steps == 0 || self.k_steps as usize > MAX_K || self.k_finetune > self.k_steps {
            return bad("k_steps must be 1..=128 and k_finetune ≤ k_steps");
        }
        if self.has_finetuned && self.k_finetune == 0 {
            return bad("a fine-tuned weight set needs k_finetune ≥ 1");
        }
        let t_ok = match self.kind {
            ModelKind::Snn => self.snn_t >= 1 && self.snn_t as usize <= MAX_T,
            ModelKind::Ann => self.snn_t == 1,
        };
        if !t_ok {
            return bad("snn_t must be 1..=16 for an SNN and 1 for an ANN");
        }
        let min_blocks = match self.kind {
            ModelKind::Snn => 0,
            ModelKind::Ann => 1,
        };
        if (self.blocks as usize) < min_blocks || self.blocks as usize > MAX_BLOCKS {
            return bad("blocks must be 0..=4 (SNN) or 1..=4 (ANN)");
        }
        if self.time_dim < 4
            || !self.time_dim.is_multiple_of(2)
            || self.time_dim as usize > MAX_WIDTH
        {
            return bad("time_dim must be even and 4..=4096");
        }
        if !(w(self.time_hidden)
            && w(self.time_out)
            && w(self.cond_hidden)
            && w(self.cond_out)
            && w(self.hidden))
        {
            return bad("every width must be 1..=4096");
        }
        if !(self.lif_beta.is_finite() && (0.0..=1.0).contains(&self.lif_beta)) {
            return bad("lif_beta must be in [0, 1]");
        }
        if !(self.lif_threshold.is_finite()
            && self.lif_threshold > 0.0
            && self.lif_threshold <= 64.0)
        {
            return bad("lif_threshold must be in (0, 64]");
        }
        if !(self.ln_eps.is_finite() && self.ln_eps >= 1e-8 && self.ln_eps <= 1.0) {
            return bad("ln_eps must be in [1e-8, 1]");
        }
        if !(self.std_floor.is_finite() && (0.0..=1.0).contains(&self.std_floor)) {
            return bad("std_floor must be in [0, 1]");
        }
        if let Some(s) = self.sdli {
            if self.kind != ModelKind::Snn {
                return bad("SDLI is defined for SNN models only");
            }
            let fin = s.t_min.is_finite()
                && s.t_max.is_finite()
                && s.psi.is_finite()
                && s.kappa.is_finite();
            if !fin || s.t_min < 0.0 || s.t_max < s.t_min || s.t_max > 64.0 {
                return bad("SDLI latency bounds must satisfy 0 ≤ t_min ≤ t_max ≤ 64");
            }
            if !((0.0..=1.0).contains(&s.psi) && s.kappa >= 0.01 && s.kappa <= 64.0) {
                return bad("SDLI psi must be in [0, 1] and kappa in [0.01, 64]");
            }
            if !(s.eta.is_finite() && s.eta > 0.0 && s.eta <= 1.0) {
                return bad("SDLI eta must be in (0, 1]");
            }
        }
        Ok(())
    }
}

/// Geometry of one weighted layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LayerGeom {
    /// Inputs.
    pub fan_in: usize,
    /// Outputs.
    pub fan_out: usize,
    /// Spike-driven (AC) layer, weights stored input-major (`[in][out]`) so a spike walks
    /// one contiguous row of fan-out weights; otherwise dense (MAC), stored `[out][in]`.
    pub synaptic: bool,
    /// Followed by Mish.
    pub mish: bool,
    /// Followed by LayerNorm (the SNN's input projection and block layers).
    pub layer_norm: bool,
}
