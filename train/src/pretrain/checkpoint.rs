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

    /// Reads a checkpoint, checking magic and CRC.
    pub fn load(path: &Path) -> Result<Self> {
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
