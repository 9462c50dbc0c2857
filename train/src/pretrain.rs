//! Behaviour-cloning pretraining of the SDP as a DDPM (docs/METHOD.md §2): samples
//! (`obs[s]`, `actions[s..s+H]`) inside each demonstration, normalised to [−1, 1] with the
//! dataset's statistics; t ~ U{0..K−1}, ε ~ N(0, I), x_t = √ᾱ_t x0 + √(1−ᾱ_t) ε, MSE on
//! ε; AdamW with a cosine schedule and warm-up, EMA of the weights; checkpoints written
//! atomically; `resume` continues exactly as if never stopped.
//!
//! Determinism: all randomness of epoch e comes from a ChaCha8 stream seeded by (seed,
//! e), and a batch is split into a fixed number of chunks whose gradients are computed in
//! parallel (rayon) and summed in chunk order, so results do not depend on thread count
//! and a run resumed at an epoch boundary is bit-identical. The windows of a dataset are in
//! `windows`, the checkpoint and its file format in `checkpoint` (both re-exported here).
//! Not for fine-tuning.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::diffusion::{Schedule, standard_normal};
use crate::layers::{Mat, ParamSet, mse};
use crate::optim::{cosine_lr, ema_update};
use crate::sdp::Sdp;
use crate::{Error, Result};

mod checkpoint;
mod windows;

pub use checkpoint::{CKPT_MAGIC, CKPT_MAGIC_V1, CKPT_MAGIC_V2, Checkpoint};
pub use windows::Windows;

/// Pretraining hyper-parameters (defaults from docs/METHOD.md §2, scaled epochs for a CPU).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PretrainConfig {
    /// Epochs over the windows.
    pub epochs: usize,
    /// Batch size.
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f32,
    /// Final learning rate of the cosine schedule.
    pub lr_min: f32,
    /// Warm-up epochs.
    pub warmup_epochs: usize,
    /// AdamW weight decay.
    pub weight_decay: f32,
    /// EMA decay.
    pub ema_decay: f32,
    /// EMA update period, batches.
    pub ema_every: usize,
    /// Epochs during which the EMA is reset to the weights.
    pub ema_start_epoch: usize,
    /// Checkpoint period, epochs (a checkpoint is also written at the end).
    pub checkpoint_every: usize,
    /// Gradient chunks per batch (computed in parallel; fixed for determinism).
    pub chunks: usize,
    /// Seed of initialisation and sampling.
    pub seed: u64,
    /// Weight λ of the firing-rate penalty: the loss is the ε-MSE plus λ × the SNN's mean
    /// firing rate (spikes per neuron and timestep, averaged over its LIF layers and the
    /// batch). 0, the default, trains on the MSE alone; the ANN refuses a nonzero weight.
    pub spike_penalty: f32,
}

impl PretrainConfig {
    /// Refuses settings that cannot train: a spike penalty that is negative or not finite.
    pub fn validate(&self) -> Result<()> {
        if !self.spike_penalty.is_finite() || self.spike_penalty < 0.0 {
            return Err(Error::Config(
                "spike_penalty must be a finite weight ≥ 0 (0 turns the penalty off)",
            ));
        }
        Ok(())
    }
}

impl Default for PretrainConfig {
    fn default() -> Self {
        Self {
            epochs: 100,
            batch: 256,
            lr: 1e-4,
            lr_min: 1e-5,
            warmup_epochs: 10,
            weight_decay: 1e-6,
            ema_decay: 0.995,
            ema_every: 10,
            ema_start_epoch: 20,
            checkpoint_every: 10,
            chunks: 2,
            seed: 0,
            spike_penalty: 0.0,
        }
    }
}

/// Progress of one finished epoch.
#[derive(Debug, Clone, Copy)]
pub struct EpochReport {
    /// Epochs completed.
    pub epoch: usize,
    /// Of how many.
    pub epochs: usize,
    /// Mean training loss of the epoch.
    pub loss: f32,
    /// Training samples per second in the epoch.
    pub samples_per_s: f64,
    /// Learning rate used.
    pub lr: f32,
    /// Mean firing rate of the SNN over the epoch's batches (spikes per neuron and
    /// timestep, averaged over the LIF layers); `None` for the ANN.
    pub spike_rate: Option<f32>,
}

/// Trains from the checkpoint's epoch up to `until` epochs (at most the configured
/// total), writing checkpoints to `ckpt_path` (if any) every `checkpoint_every` epochs
/// and at the end. Calls `on_epoch` after every epoch, before that epoch's checkpoint.
pub fn train(
    ck: &mut Checkpoint,
    windows: &Windows,
    until: usize,
    ckpt_path: Option<&Path>,
    on_epoch: &mut dyn FnMut(&EpochReport),
) -> Result<()> {
    let cfg = ck.config.clone();
    let until = until.min(cfg.epochs);
    let sched = Schedule::new(ck.net.config.k_steps, 1e-3);
    let n = windows.len();
    while ck.epoch < until {
        let start = Instant::now();
        let epoch = ck.epoch;
        let mut rng = ChaCha8Rng::seed_from_u64(sim::seed::mix(cfg.seed, epoch as u64 + 1));
        let mut order: Vec<usize> = (0..n).collect();
        order.shuffle(&mut rng);
        let lr = cosine_lr(epoch, cfg.epochs, cfg.warmup_epochs, cfg.lr, cfg.lr_min);
        let mut loss_sum = 0.0f64;
        let mut rate_sum = 0.0f64;
        let mut batches = 0usize;
        for idx in order.chunks(cfg.batch) {
            let (loss, rate, grads) = denoise_batch_grads(
                &ck.net,
                &ck.params,
                windows,
                idx,
                &sched,
                0.0,
                cfg.spike_penalty,
                cfg.chunks,
                &mut rng,
            );
            if !loss.is_finite() {
                return Err(Error::Config("training loss became non-finite"));
            }
            ck.optim.step(&mut ck.params, &grads, lr);
            ck.global_step += 1;
            if ck.global_step.is_multiple_of(cfg.ema_every.max(1) as u64) {
                if epoch < cfg.ema_start_epoch {
                    ck.ema = ck.params.clone();
                } else {
                    ema_update(&mut ck.ema, &ck.params, cfg.ema_decay);
                }
            }
            loss_sum += f64::from(loss);
            rate_sum += f64::from(rate);
            batches += 1;
        }
        ck.epoch += 1;
        let mean = (loss_sum / batches.max(1) as f64) as f32;
        ck.losses.push(mean);
        let done = ck.epoch == until;
        // The report (a metrics line) before the checkpoint: a crash between the two then
        // leaves a line past the checkpoint, which a resume drops, never a missing line.
        on_epoch(&EpochReport {
            epoch: ck.epoch,
            epochs: cfg.epochs,
            loss: mean,
            samples_per_s: n as f64 / start.elapsed().as_secs_f64().max(1e-9),
            lr,
            spike_rate: (ck.net.config.kind == crate::sdp::NetKind::Snn)
                .then_some((rate_sum / batches.max(1) as f64) as f32),
        });
        if let Some(p) = ckpt_path
            && (done || ck.epoch.is_multiple_of(cfg.checkpoint_every.max(1)))
        {
            ck.save(p)?;
        }
    }
    Ok(())
}

/// The ε-MSE of `net`/`params` on the windows `idx` (one batch: t ~ U{0..K−1} and ε drawn
/// from `rng` in that order), the SNN's mean firing rate on the batch (0 for the ANN) and
/// the gradient of MSE + `spike_penalty` × that rate, with the SDLI strength `psi`. The
/// batch is split into `chunks` column ranges computed in parallel and summed in range
/// order, so the result does not depend on the thread count.
#[allow(clippy::too_many_arguments)]
pub(crate) fn denoise_batch_grads(
    net: &Sdp,
    params: &ParamSet,
    windows: &Windows,
    idx: &[usize],
    sched: &Schedule,
    psi: f32,
    spike_penalty: f32,
    chunks: usize,
    rng: &mut ChaCha8Rng,
) -> (f32, f32, Vec<Mat>) {
    let b = idx.len();
    let k = net.config.k_steps;
    let x0 = Mat::from_fn(windows.actions.nrows(), b, |i, j| {
        windows.actions[(i, idx[j])]
    });
    let s = Mat::from_fn(windows.obs.nrows(), b, |i, j| windows.obs[(i, idx[j])]);
    let t: Vec<usize> = (0..b).map(|_| rng.random_range(0..k)).collect();
    let eps = Mat::from_fn(x0.nrows(), b, |_, _| standard_normal(rng));
    let xt = sched.q_sample(&x0, &t, &eps);
    let (losses, grads) = crate::chunked::chunked_grads(
        b,
        chunks,
        || params.zeros_like(),
        |r, grads| {
            let (a, w) = (r.start, r.len());
            let (pred, cache) = net.forward(
                params,
                &xt.columns(a, w).into_owned(),
                &t[r.clone()],
                &s.columns(a, w).into_owned(),
                psi,
            );
            let (loss, mut d) = mse(&pred, &eps.columns(a, w).into_owned());
            // The batch loss is the mean over all columns: weight each chunk by its share
            // (the penalty's too, so it is λ × the rate of the whole batch).
            let share = w as f32 / b as f32;
            d *= share;
            net.backward_rate(params, grads, &cache, &d, spike_penalty * share);
            (loss * share, net.mean_spike_rate(&cache) * share)
        },
    );
    let (mut loss, mut rate) = (0.0, 0.0);
    for (l, r) in losses {
        loss += l;
        rate += r;
    }
    (loss, rate, grads)
}

/// Default checkpoint path of a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("pretrain.ckpt")
}

#[cfg(test)]
pub(crate) mod tests;
