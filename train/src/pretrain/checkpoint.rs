//! The pretraining checkpoint: what a run needs to continue (weights, EMA, optimiser,
//! progress) and what evaluation and export read, with its file format (format 3, and the
//! format-1 and format-2 files still read). Not for the training loop.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sim::Dataset;
use sim::record::Normalization;

use super::PretrainConfig;
use crate::layers::ParamSet;
use crate::optim::AdamW;
use crate::sdp::{Sdp, SdpConfig};
use crate::{Error, Result};

/// Everything needed to continue or use a pretraining run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    /// Task name.
    pub task: String,
    /// Network wiring and config.
    pub net: Sdp,
    /// Training config.
    pub config: PretrainConfig,
    /// Current weights.
    pub params: ParamSet,
    /// EMA weights (what evaluation and export use).
    pub ema: ParamSet,
    /// Optimizer state.
    pub optim: AdamW,
    /// Epochs completed.
    pub epoch: usize,
    /// Batches completed.
    pub global_step: u64,
    /// Dataset normalisation.
    pub normalization: Normalization,
    /// Mean loss of every completed epoch.
    pub losses: Vec<f32>,
}

/// Magic of checkpoint files (format 3: the training config carries the spike penalty).
pub const CKPT_MAGIC: &[u8; 8] = b"LSDPCKP3";
/// Magic of format-2 checkpoints (the network config carries its kind), still read.
pub const CKPT_MAGIC_V2: &[u8; 8] = b"LSDPCKP2";
/// Magic of format-1 checkpoints (spiking networks only), still read.
pub const CKPT_MAGIC_V1: &[u8; 8] = b"LSDPCKPT";

/// The training config of format-1 and format-2 checkpoints: no spike penalty (it was 0).
#[derive(Serialize, Deserialize)]
pub(crate) struct PretrainConfigV2 {
    epochs: usize,
    batch: usize,
    lr: f32,
    lr_min: f32,
    warmup_epochs: usize,
    weight_decay: f32,
    ema_decay: f32,
    ema_every: usize,
    ema_start_epoch: usize,
    checkpoint_every: usize,
    chunks: usize,
    seed: u64,
}

impl From<PretrainConfigV2> for PretrainConfig {
    fn from(v: PretrainConfigV2) -> Self {
        Self {
            epochs: v.epochs,
            batch: v.batch,
            lr: v.lr,
            lr_min: v.lr_min,
            warmup_epochs: v.warmup_epochs,
            weight_decay: v.weight_decay,
            ema_decay: v.ema_decay,
            ema_every: v.ema_every,
            ema_start_epoch: v.ema_start_epoch,
            checkpoint_every: v.checkpoint_every,
            chunks: v.chunks,
            seed: v.seed,
            spike_penalty: 0.0,
        }
    }
}

#[cfg(test)]
impl From<&PretrainConfig> for PretrainConfigV2 {
    fn from(c: &PretrainConfig) -> Self {
        Self {
            epochs: c.epochs,
            batch: c.batch,
            lr: c.lr,
            lr_min: c.lr_min,
            warmup_epochs: c.warmup_epochs,
            weight_decay: c.weight_decay,
            ema_decay: c.ema_decay,
            ema_every: c.ema_every,
            ema_start_epoch: c.ema_start_epoch,
            checkpoint_every: c.checkpoint_every,
            chunks: c.chunks,
            seed: c.seed,
        }
    }
}

#[cfg(test)]
impl Checkpoint {
    /// Writes `self` as a format-2 file (which has no spike penalty), for the reading tests.
    pub(crate) fn save_v2(&self, path: &Path) -> Result<()> {
        #[derive(Serialize)]
        struct V2<'a> {
            task: &'a str,
            net: &'a Sdp,
            config: PretrainConfigV2,
            params: &'a ParamSet,
            ema: &'a ParamSet,
            optim: &'a AdamW,
            epoch: usize,
            global_step: u64,
            normalization: &'a Normalization,
            losses: &'a [f32],
        }
        let v2 = V2 {
            task: &self.task,
            net: &self.net,
            config: (&self.config).into(),
            params: &self.params,
            ema: &self.ema,
            optim: &self.optim,
            epoch: self.epoch,
            global_step: self.global_step,
            normalization: &self.normalization,
            losses: &self.losses,
        };
        crate::files::save(path, CKPT_MAGIC_V2, &v2)
    }
}

/// A format-1 (`net` an [`crate::sdp::SdpV1`]) or format-2 (`net` an [`Sdp`]) checkpoint,
/// as stored.
#[derive(Deserialize)]
struct CheckpointOld<N> {
    task: String,
    net: N,
    config: PretrainConfigV2,
    params: ParamSet,
    ema: ParamSet,
    optim: AdamW,
    epoch: usize,
    global_step: u64,
    normalization: Normalization,
    losses: Vec<f32>,
}

/// Largest network (in blob bytes, f32 and i16 weights) a checkpoint may describe: loading
/// rebuilds the configured network to check the stored tensors against it.
const MAX_NET_BYTES: usize = 1 << 30;

impl Checkpoint {
    /// A fresh run for `data`.
    pub fn new(
        task: &str,
        net_config: SdpConfig,
        config: PretrainConfig,
        data: &Dataset,
    ) -> Result<Self> {
        if net_config.obs_dim != data.spec.obs_dim || net_config.action_dim != data.spec.action_dim
        {
            return Err(Error::Config(
                "network dims do not match the dataset's task",
            ));
        }
        if config.batch == 0 || config.chunks == 0 || config.epochs == 0 {
            return Err(Error::Config("epochs, batch and chunks must be at least 1"));
        }
        // Refused up front rather than found as a non-finite loss after an epoch.
        let positive = |v: f32| v.is_finite() && v > 0.0;
        let unit = |v: f32| v.is_finite() && (0.0..=1.0).contains(&v);
        if !(positive(config.lr) && config.lr_min.is_finite() && config.lr_min >= 0.0) {
            return Err(Error::Config(
                "lr must be a positive number and lr_min a non-negative one",
            ));
        }
        if !unit(config.weight_decay) || !unit(config.ema_decay) {
            return Err(Error::Config(
                "weight_decay and ema_decay must be numbers in [0, 1]",
            ));
        }
        config.validate()?;
        if config.spike_penalty != 0.0 && net_config.kind != crate::sdp::NetKind::Snn {
            return Err(Error::Config(
                "spike_penalty needs the spiking network (the ANN has no spikes)",
            ));
        }
        let mut params = ParamSet::new();
        let net = Sdp::new(net_config, &mut params, config.seed);
        let optim = AdamW::new(&params, config.weight_decay);
        Ok(Self {
            task: task.to_owned(),
            net,
            config,
            ema: params.clone(),
            params,
            optim,
            epoch: 0,
            global_step: 0,
            normalization: data.normalization.clone(),
            losses: Vec::new(),
        })
    }

    /// Writes the checkpoint atomically: magic, CRC-32 of the body, postcard body.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::files::save(path, CKPT_MAGIC, self)
    }

    /// Reads a checkpoint, checking magic and CRC, then its contents ([`Checkpoint::check`]).
    pub fn load(path: &Path) -> Result<Self> {
        let ck = Self::decode(path)?;
        ck.check().map_err(|reason| Error::BadFile {
            path: path.to_owned(),
            reason,
        })?;
        Ok(ck)
    }

    /// What a checkpoint with a valid checksum can still get wrong, found before anything
    /// uses it: a network configuration outside what a blob can hold or larger than
    /// 1 GiB of blob, wiring or parameter and EMA tensors (names, shapes) that are not
    /// the ones its configuration builds, normalisation vectors of the wrong length, not
    /// finite or with a minimum above its maximum.
    pub fn check(&self) -> std::result::Result<(), String> {
        let c = &self.net.config;
        let spec = c
            .to_spec(255, 1e-3)
            .map_err(|e| format!("network configuration: {e}"))?;
        let need =
            infer_core::blob_len(&spec).map_err(|e| format!("network configuration: {e}"))?;
        if need > MAX_NET_BYTES {
            return Err(format!(
                "network of {need} bytes is beyond the {MAX_NET_BYTES}-byte limit"
            ));
        }
        self.config
            .validate()
            .map_err(|e| format!("training config: {e}"))?;
        let mut fresh_params = ParamSet::new();
        let fresh = Sdp::new(c.clone(), &mut fresh_params, 0);
        if fresh.linears != self.net.linears || fresh.norms != self.net.norms {
            return Err("network wiring does not match its configuration".to_owned());
        }
        for (what, set) in [("parameter", &self.params), ("EMA", &self.ema)] {
            let same = set.names == fresh_params.names && set.same_shapes(&fresh_params);
            if !same {
                return Err(format!(
                    "{what} tensors do not have the names and shapes of the configured network"
                ));
            }
        }
        let n = &self.normalization;
        for (what, lo, hi, dim) in [
            ("obs", &n.obs_min, &n.obs_max, c.obs_dim),
            ("action", &n.action_min, &n.action_max, c.action_dim),
        ] {
            if lo.len() != dim || hi.len() != dim {
                return Err(format!(
                    "{what} normalization has {} / {} entries, the network's dimension is {dim}",
                    lo.len(),
                    hi.len()
                ));
            }
            if !lo
                .iter()
                .zip(hi)
                .all(|(a, b)| a.is_finite() && b.is_finite() && a <= b)
            {
                return Err(format!(
                    "{what} normalization must be finite with min ≤ max"
                ));
            }
        }
        Ok(())
    }

    /// Decodes any checkpoint format (magic and CRC checked).
    fn decode(path: &Path) -> Result<Self> {
        let magic = |r: &Result<Self>| matches!(r, Err(Error::BadFile { reason, .. }) if reason.contains("(magic)"));
        let v3 = crate::files::load(path, CKPT_MAGIC, "checkpoint");
        if !magic(&v3) {
            return v3;
        }
        let v2 = crate::files::load::<CheckpointOld<Sdp>>(path, CKPT_MAGIC_V2, "checkpoint")
            .map(Self::from_old);
        if !magic(&v2) {
            return v2;
        }
        let v1 = crate::files::load::<CheckpointOld<crate::sdp::SdpV1>>(
            path,
            CKPT_MAGIC_V1,
            "checkpoint",
        )?;
        Ok(Self::from_old(v1))
    }

    /// An older checkpoint in the current form (no spike penalty).
    fn from_old<N: Into<Sdp>>(v: CheckpointOld<N>) -> Self {
        Self {
            task: v.task,
            net: v.net.into(),
            config: v.config.into(),
            params: v.params,
            ema: v.ema,
            optim: v.optim,
            epoch: v.epoch,
            global_step: v.global_step,
            normalization: v.normalization,
            losses: v.losses,
        }
    }
}
