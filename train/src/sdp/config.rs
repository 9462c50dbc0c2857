//! The serde configuration of an SDP ([`SdpConfig`], [`SdliConfig`], [`NetKind`]) with its
//! presets and the translation into infer-core's model spec, plus the read-only format-1
//! layout of old checkpoints. Not for the wiring or the passes (see the parent module).

use serde::{Deserialize, Serialize};

use super::Sdp;
use crate::layers::Linear;
use crate::layers::lif::SpikeFn;
use crate::layers::norm::LayerNorm;

/// SDLI configuration (paper Sec. III-B; docs/METHOD.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SdliConfig {
    /// Lower latency bound T_min.
    pub t_min: f32,
    /// Upper latency bound T_max.
    pub t_max: f32,
    /// Final gate strength ψ_max.
    pub psi_max: f32,
    /// Sigmoid smoothness κ.
    pub kappa: f32,
    /// η of the state's min-max normalisation.
    pub eta: f32,
    /// Use the inverted gate σ((δ − τ)/κ).
    pub inverted: bool,
    /// Warm-up length N_w of ψ(n) = ψ_max·min(1, n/N_w), in PPO iterations.
    pub warmup_iters: u32,
}

impl SdliConfig {
    /// Refuses a final gate strength ψ_max outside [0, 1].
    pub fn validate(&self) -> crate::Result<()> {
        if !(self.psi_max.is_finite() && (0.0..=1.0).contains(&self.psi_max)) {
            return Err(crate::Error::Config("psi_max must lie in [0, 1]"));
        }
        Ok(())
    }
}

impl Default for SdliConfig {
    fn default() -> Self {
        Self {
            t_min: 1.0,
            t_max: 3.0,
            psi_max: 0.2,
            kappa: 0.9,
            eta: 1e-6,
            inverted: false,
            warmup_iters: 10,
        }
    }
}

/// Shape and neuron parameters of an SDP (TOML or JSON via serde).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SdpConfig {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length per step.
    pub action_dim: usize,
    /// Action chunk length.
    pub horizon: usize,
    /// Denoising steps K.
    pub k_steps: usize,
    /// Fine-tuned denoising steps K'.
    pub k_finetune: usize,
    /// Width H of the spiking layers.
    pub hidden: usize,
    /// Spiking residual blocks M.
    pub blocks: usize,
    /// SNN timesteps T.
    pub snn_t: usize,
    /// Sinusoidal embedding length.
    pub time_dim: usize,
    /// Time MLP hidden width.
    pub time_hidden: usize,
    /// Time MLP output width.
    pub time_out: usize,
    /// Condition MLP hidden width.
    pub cond_hidden: usize,
    /// Condition MLP output width.
    pub cond_out: usize,
    /// LIF decay β.
    pub lif_beta: f32,
    /// LIF threshold.
    pub lif_threshold: f32,
    /// Surrogate sharpness g.
    pub surrogate: f32,
    /// LayerNorm ε.
    pub ln_eps: f32,
    /// SDLI, or none.
    #[serde(default)]
    pub sdli: Option<SdliConfig>,
    /// Spiking network (the SDP) or the ANN diffusion MLP of the DP/DPPO baselines.
    #[serde(default)]
    pub kind: NetKind,
}

/// The configuration as format-1 files stored it (before [`NetKind`]): read-only, for
/// loading old checkpoints.
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct SdpConfigV1 {
    obs_dim: usize,
    action_dim: usize,
    horizon: usize,
    k_steps: usize,
    k_finetune: usize,
    hidden: usize,
    blocks: usize,
    snn_t: usize,
    time_dim: usize,
    time_hidden: usize,
    time_out: usize,
    cond_hidden: usize,
    cond_out: usize,
    lif_beta: f32,
    lif_threshold: f32,
    surrogate: f32,
    ln_eps: f32,
    sdli: Option<SdliConfig>,
}

/// A format-1 [`Sdp`] (always spiking).
#[derive(Debug, Clone, Deserialize)]
pub(crate) struct SdpV1 {
    config: SdpConfigV1,
    linears: Vec<Linear>,
    norms: Vec<LayerNorm>,
    spike: SpikeFn,
}

impl From<SdpV1> for Sdp {
    fn from(v: SdpV1) -> Self {
        let c = v.config;
        Self {
            config: SdpConfig {
                obs_dim: c.obs_dim,
                action_dim: c.action_dim,
                horizon: c.horizon,
                k_steps: c.k_steps,
                k_finetune: c.k_finetune,
                hidden: c.hidden,
                blocks: c.blocks,
                snn_t: c.snn_t,
                time_dim: c.time_dim,
                time_hidden: c.time_hidden,
                time_out: c.time_out,
                cond_hidden: c.cond_hidden,
                cond_out: c.cond_out,
                lif_beta: c.lif_beta,
                lif_threshold: c.lif_threshold,
                surrogate: c.surrogate,
                ln_eps: c.ln_eps,
                sdli: c.sdli,
                kind: NetKind::Snn,
            },
            linears: v.linears,
            norms: v.norms,
            spike: v.spike,
        }
    }
}

/// Which denoising network an [`Sdp`] wires.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NetKind {
    /// The spiking residual network (input projection + LN + LIF, M residual blocks).
    #[default]
    Snn,
    /// The ANN diffusion MLP (DP): `blocks` Mish layers of width `hidden` on
    /// [x, e_k, e_s], then the decoder; T, LIF and LayerNorm do not apply.
    Ann,
}

impl SdpConfig {
    /// The CPU default: widths 256, M = 2, T = 3, K = 20, condition [256, 64], time 32.
    pub fn cpu_default(obs_dim: usize, action_dim: usize) -> Self {
        Self {
            obs_dim,
            action_dim,
            horizon: 4,
            k_steps: 20,
            k_finetune: 10,
            hidden: 256,
            blocks: 2,
            snn_t: 3,
            time_dim: 32,
            time_hidden: 64,
            time_out: 32,
            cond_hidden: 256,
            cond_out: 64,
            lif_beta: 0.9,
            lif_threshold: 1.0,
            surrogate: 4.0,
            ln_eps: 1e-5,
            sdli: None,
            kind: NetKind::Snn,
        }
    }

    /// The DP baseline of the same widths: the ANN diffusion MLP with two Mish layers
    /// (the layout of `infer_core::ModelSpec::ann_equivalent`).
    pub fn ann_of(&self) -> Self {
        Self {
            kind: NetKind::Ann,
            blocks: 2,
            snn_t: 1,
            sdli: None,
            ..self.clone()
        }
    }

    /// The paper's preset: widths 2048, M = 1, time 32, condition [512, 64].
    pub fn paper(obs_dim: usize, action_dim: usize) -> Self {
        Self {
            hidden: 2048,
            blocks: 1,
            cond_hidden: 512,
            ..Self::cpu_default(obs_dim, action_dim)
        }
    }

    /// Length of one action chunk.
    pub fn chunk_len(&self) -> usize {
        self.horizon * self.action_dim
    }

    /// The infer-core header of this network (16-bit weights, f32 weights included).
    pub fn to_spec(&self, task: u8, std_floor: f32) -> Result<infer_core::ModelSpec, crate::Error> {
        let u =
            |v: usize, what: &'static str| u16::try_from(v).map_err(|_| crate::Error::Config(what));
        let mut s = infer_core::ModelSpec::cpu_default(
            u(self.obs_dim, "obs_dim")?,
            u(self.action_dim, "action_dim")?,
        );
        s.task = task;
        s.horizon = u(self.horizon, "horizon")?;
        s.k_steps = u(self.k_steps, "k_steps")?;
        s.k_finetune = u(self.k_finetune, "k_finetune")?;
        s.snn_t = u(self.snn_t, "snn_t")?;
        s.blocks = u(self.blocks, "blocks")?;
        s.time_dim = u(self.time_dim, "time_dim")?;
        s.time_hidden = u(self.time_hidden, "time_hidden")?;
        s.time_out = u(self.time_out, "time_out")?;
        s.cond_hidden = u(self.cond_hidden, "cond_hidden")?;
        s.cond_out = u(self.cond_out, "cond_out")?;
        s.hidden = u(self.hidden, "hidden")?;
        s.lif_beta = self.lif_beta;
        s.lif_threshold = self.lif_threshold;
        s.ln_eps = self.ln_eps;
        s.std_floor = std_floor;
        s.sdli = self.sdli.map(|c| infer_core::SdliParams {
            t_min: c.t_min,
            t_max: c.t_max,
            psi: c.psi_max,
            kappa: c.kappa,
            eta: c.eta,
            inverted: c.inverted,
        });
        if self.kind == NetKind::Ann {
            if self.sdli.is_some() {
                return Err(crate::Error::Config("SDLI needs the spiking network"));
            }
            s.kind = infer_core::ModelKind::Ann;
            s.snn_t = 1;
        }
        s.check().map_err(|e| crate::Error::Spec(e.to_string()))?;
        Ok(s)
    }
}
