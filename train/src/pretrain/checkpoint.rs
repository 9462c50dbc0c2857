//! The pretraining checkpoint: what a run needs to continue (weights, EMA, optimiser,
//! progress) and what evaluation and export read, with its file format (format 2, and the
//! format-1 files still read). Not for the training loop.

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

/// Magic of checkpoint files (format 2: the network config carries its kind).
pub const CKPT_MAGIC: &[u8; 8] = b"LSDPCKP2";
/// Magic of format-1 checkpoints (spiking networks only), still read.
pub const CKPT_MAGIC_V1: &[u8; 8] = b"LSDPCKPT";

/// A format-1 checkpoint, as stored.
#[derive(Deserialize)]
struct CheckpointV1 {
    task: String,
    net: crate::sdp::SdpV1,
    config: PretrainConfig,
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
        let mut fresh_params = ParamSet::new();
        let fresh = Sdp::new(c.clone(), &mut fresh_params, 0);
        if fresh.linears != self.net.linears || fresh.norms != self.net.norms {
            return Err("network wiring does not match its configuration".to_owned());
        }
        for (what, set) in [("parameter", &self.params), ("EMA", &self.ema)] {
            let same = set.names == fresh_params.names
                && set.tensors.len() == fresh_params.tensors.len()
                && set
                    .tensors
                    .iter()
                    .zip(&fresh_params.tensors)
                    .all(|(a, b)| a.shape() == b.shape());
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

    /// Decodes either checkpoint format (magic and CRC checked).
    fn decode(path: &Path) -> Result<Self> {
        match crate::files::load(path, CKPT_MAGIC, "checkpoint") {
            Err(Error::BadFile { reason, .. }) if reason.contains("(magic)") => {
                let v: CheckpointV1 = crate::files::load(path, CKPT_MAGIC_V1, "checkpoint")?;
                Ok(Self {
                    task: v.task,
                    net: v.net.into(),
                    config: v.config,
                    params: v.params,
                    ema: v.ema,
                    optim: v.optim,
                    epoch: v.epoch,
                    global_step: v.global_step,
                    normalization: v.normalization,
                    losses: v.losses,
                })
            }
            other => other,
        }
    }
}
