//! Behaviour-cloning pretraining of the SDP as a DDPM (NOTES.md, "Diffusion"): samples
//! (`obs[s]`, `actions[s..s+H]`) inside each demonstration, normalised to [−1, 1] with the
//! dataset's statistics; t ~ U{0..K−1}, ε ~ N(0, I), x_t = √ᾱ_t x0 + √(1−ᾱ_t) ε, MSE on
//! ε; AdamW with a cosine schedule and warm-up, EMA of the weights; checkpoints written
//! atomically; `resume` continues exactly as if never stopped.
//!
//! Determinism: all randomness of epoch e comes from a ChaCha8 stream seeded by (seed,
//! e), and a batch is split into a fixed number of chunks whose gradients are computed in
//! parallel (rayon) and summed in chunk order, so results do not depend on thread count
//! and a run resumed at an epoch boundary is bit-identical. Not for fine-tuning.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sim::Dataset;
use sim::record::Normalization;

use crate::diffusion::{Schedule, standard_normal};
use crate::export::to_unit;
use crate::layers::{Mat, ParamSet, mse};
use crate::optim::{AdamW, cosine_lr, ema_update};
use crate::sdp::{Sdp, SdpConfig};
use crate::{Error, Result};

/// Pretraining hyper-parameters (defaults from NOTES.md, scaled epochs for a CPU).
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
        }
    }
}

/// Normalised training windows of a dataset.
#[derive(Debug, Clone)]
pub struct Windows {
    /// Observations (obs × N).
    pub obs: Mat,
    /// Action chunks (chunk × N).
    pub actions: Mat,
}

impl Windows {
    /// Every (`obs[s]`, `actions[s..s+horizon]`) inside an episode of `data`.
    pub fn of(data: &Dataset, horizon: usize) -> Result<Self> {
        let n = &data.normalization;
        let (od, ad) = (data.spec.obs_dim, data.spec.action_dim);
        let mut cols: Vec<(usize, usize)> = Vec::new();
        for (e, ep) in data.episodes.iter().enumerate() {
            for s in 0..(ep.actions.len() + 1).saturating_sub(horizon) {
                cols.push((e, s));
            }
        }
        if cols.is_empty() {
            return Err(Error::Config(
                "dataset has no episode as long as the action horizon",
            ));
        }
        let obs = Mat::from_fn(od, cols.len(), |i, c| {
            let (e, s) = cols[c];
            to_unit(
                data.episodes[e].observations[s][i],
                n.obs_min[i],
                n.obs_max[i],
            )
        });
        let actions = Mat::from_fn(horizon * ad, cols.len(), |i, c| {
            let (e, s) = cols[c];
            let (k, d) = (i / ad, i % ad);
            to_unit(
                data.episodes[e].actions[s + k][d],
                n.action_min[d],
                n.action_max[d],
            )
        });
        Ok(Self { obs, actions })
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.obs.ncols()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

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
}

/// Trains from the checkpoint's epoch up to `until` epochs (at most the configured
/// total), writing checkpoints to `ckpt_path` (if any) every `checkpoint_every` epochs
/// and at the end. Calls `on_epoch` after every epoch.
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
        let mut batches = 0usize;
        for idx in order.chunks(cfg.batch) {
            let (loss, grads) = denoise_batch_grads(
                &ck.net, &ck.params, windows, idx, &sched, 0.0, cfg.chunks, &mut rng,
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
            batches += 1;
        }
        ck.epoch += 1;
        let mean = (loss_sum / batches.max(1) as f64) as f32;
        ck.losses.push(mean);
        let done = ck.epoch == until;
        if let Some(p) = ckpt_path
            && (done || ck.epoch.is_multiple_of(cfg.checkpoint_every.max(1)))
        {
            ck.save(p)?;
        }
        on_epoch(&EpochReport {
            epoch: ck.epoch,
            epochs: cfg.epochs,
            loss: mean,
            samples_per_s: n as f64 / start.elapsed().as_secs_f64().max(1e-9),
            lr,
        });
    }
    Ok(())
}

/// The ε-MSE of `net`/`params` on the windows `idx` (one batch: t ~ U{0..K−1} and ε drawn
/// from `rng` in that order) and its gradient, with the SDLI strength `psi`. The batch is
/// split into `chunks` column ranges computed in parallel and summed in range order, so the
/// result does not depend on the thread count.
#[allow(clippy::too_many_arguments)]
pub(crate) fn denoise_batch_grads(
    net: &Sdp,
    params: &ParamSet,
    windows: &Windows,
    idx: &[usize],
    sched: &Schedule,
    psi: f32,
    chunks: usize,
    rng: &mut ChaCha8Rng,
) -> (f32, Vec<Mat>) {
    let b = idx.len();
    let k = net.config.k_steps;
    let x0 = Mat::from_fn(windows.actions.nrows(), b, |i, j| {
        windows.actions[(i, idx[j])]
    });
    let s = Mat::from_fn(windows.obs.nrows(), b, |i, j| windows.obs[(i, idx[j])]);
    let t: Vec<usize> = (0..b).map(|_| rng.random_range(0..k)).collect();
    let eps = Mat::from_fn(x0.nrows(), b, |_, _| standard_normal(rng));
    let xt = sched.q_sample(&x0, &t, &eps);
    let per = b.div_ceil(chunks.max(1));
    let ranges: Vec<(usize, usize)> = (0..chunks.max(1))
        .map(|c| (c * per, ((c + 1) * per).min(b)))
        .filter(|(a, e)| a < e)
        .collect();
    let results: Vec<(f32, Vec<Mat>)> = ranges
        .par_iter()
        .map(|&(a, e)| {
            let w = e - a;
            let (pred, cache) = net.forward(
                params,
                &xt.columns(a, w).into_owned(),
                &t[a..e],
                &s.columns(a, w).into_owned(),
                psi,
            );
            let (loss, mut d) = mse(&pred, &eps.columns(a, w).into_owned());
            // The batch loss is the mean over all columns: weight each chunk by its share.
            d *= w as f32 / b as f32;
            let mut grads = params.zeros_like();
            net.backward(params, &mut grads, &cache, &d);
            (loss * w as f32 / b as f32, grads)
        })
        .collect();
    let mut grads = params.zeros_like();
    let mut loss = 0.0;
    for (l, g) in results {
        loss += l;
        for (acc, gi) in grads.iter_mut().zip(g) {
            *acc += gi;
        }
    }
    (loss, grads)
}

/// Default checkpoint path of a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("pretrain.ckpt")
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use sim::record::Episode;

    /// A tiny dataset without physics: actions are a smooth function of the observation.
    pub(crate) fn toy_dataset(episodes: usize, len: usize) -> Dataset {
        let spec = sim::Env::new("hatch", sim::Params::default())
            .expect("hatch")
            .spec()
            .clone();
        let eps = (0..episodes)
            .map(|e| {
                let obs: Vec<Vec<f32>> = (0..=len)
                    .map(|t| {
                        (0..spec.obs_dim)
                            .map(|i| ((e * 7 + t * 3 + i) as f32 * 0.13).sin())
                            .collect()
                    })
                    .collect();
                let actions: Vec<Vec<f32>> = (0..len)
                    .map(|t| {
                        (0..7)
                            .map(|d| 0.8 * (obs[t][d] * 1.5 + 0.3 * d as f32).tanh())
                            .collect()
                    })
                    .collect();
                Episode {
                    seed: e as u64,
                    task: "hatch".into(),
                    rewards: vec![0.0; len],
                    successes: vec![false; len],
                    ee_poses: vec![[0.0; 7]; len + 1],
                    object_poses: vec![[0.0; 7]; len + 1],
                    observations: obs,
                    actions,
                }
            })
            .collect();
        Dataset::new(spec, eps).expect("dataset")
    }

    pub(crate) fn tiny_net(obs: usize) -> SdpConfig {
        let mut c = SdpConfig::cpu_default(obs, 7);
        (c.hidden, c.cond_hidden, c.k_steps, c.k_finetune) = (32, 32, 8, 4);
        c
    }

    fn tiny_cfg(epochs: usize) -> PretrainConfig {
        PretrainConfig {
            epochs,
            batch: 32,
            lr: 3e-3,
            warmup_epochs: 1,
            ema_start_epoch: 1,
            checkpoint_every: 1,
            ..Default::default()
        }
    }

    #[test]
    fn format_1_checkpoints_still_load_as_spiking_networks() {
        // A format-1 file is the format-2 layout without the config's trailing `kind`:
        // write one by hand (postcard encodes structs as their fields in order).
        #[derive(Serialize)]
        struct V1<'a> {
            task: &'a str,
            config: (
                usize,
                usize,
                usize,
                usize,
                usize,
                usize,
                usize,
                usize,
                usize,
            ),
            config2: (usize, usize, usize, usize, f32, f32, f32, f32),
            sdli: Option<crate::sdp::SdliConfig>,
            linears: &'a [crate::layers::Linear],
            norms: &'a [crate::layers::norm::LayerNorm],
            spike: crate::layers::lif::SpikeFn,
            train: &'a PretrainConfig,
            params: &'a ParamSet,
            ema: &'a ParamSet,
            optim: &'a AdamW,
            epoch: usize,
            global_step: u64,
            normalization: &'a Normalization,
            losses: &'a [f32],
        }
        let data = toy_dataset(2, 8);
        let ck =
            Checkpoint::new("hatch", tiny_net(23), PretrainConfig::default(), &data).expect("ckpt");
        let c = &ck.net.config;
        let v1 = V1 {
            task: &ck.task,
            config: (
                c.obs_dim,
                c.action_dim,
                c.horizon,
                c.k_steps,
                c.k_finetune,
                c.hidden,
                c.blocks,
                c.snn_t,
                c.time_dim,
            ),
            config2: (
                c.time_hidden,
                c.time_out,
                c.cond_hidden,
                c.cond_out,
                c.lif_beta,
                c.lif_threshold,
                c.surrogate,
                c.ln_eps,
            ),
            sdli: c.sdli,
            linears: &ck.net.linears,
            norms: &ck.net.norms,
            spike: ck.net.spike,
            train: &ck.config,
            params: &ck.params,
            ema: &ck.ema,
            optim: &ck.optim,
            epoch: ck.epoch,
            global_step: ck.global_step,
            normalization: &ck.normalization,
            losses: &ck.losses,
        };
        let path = std::env::temp_dir().join(format!("lsdppo-v1-{}.ckpt", std::process::id()));
        crate::files::save(&path, CKPT_MAGIC_V1, &v1).expect("write v1");
        let back = Checkpoint::load(&path).expect("format 1 loads");
        let _ = std::fs::remove_file(&path);
        assert_eq!(back.net, ck.net);
        assert_eq!(back.net.config.kind, crate::sdp::NetKind::Snn);
        assert!(back.ema == ck.ema && back.params == ck.params);
    }

    #[test]
    fn loss_decreases_on_a_learnable_toy_dataset() {
        let data = toy_dataset(6, 30);
        let w = Windows::of(&data, 4).expect("windows");
        assert_eq!(w.len(), 6 * 27);
        let mut ck = Checkpoint::new("hatch", tiny_net(23), tiny_cfg(80), &data).expect("ckpt");
        train(&mut ck, &w, 80, None, &mut |_| {}).expect("train");
        let (first, last) = (ck.losses[0], *ck.losses.last().expect("losses"));
        assert!(last < 0.6 * first, "loss {first} -> {last}");
    }

    #[test]
    fn resume_continues_bit_for_bit() {
        let data = toy_dataset(3, 20);
        let w = Windows::of(&data, 4).expect("windows");
        let dir = std::env::temp_dir().join(format!("lsdppo-resume-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("a.ckpt");
        let mut straight =
            Checkpoint::new("hatch", tiny_net(23), tiny_cfg(4), &data).expect("ckpt");
        train(&mut straight, &w, 4, None, &mut |_| {}).expect("train");
        let mut first = Checkpoint::new("hatch", tiny_net(23), tiny_cfg(4), &data).expect("ckpt");
        train(&mut first, &w, 2, Some(&path), &mut |_| {}).expect("train");
        drop(first);
        let mut resumed = Checkpoint::load(&path).expect("load");
        assert_eq!(resumed.epoch, 2);
        train(&mut resumed, &w, 4, Some(&path), &mut |_| {}).expect("train");
        let bits = |p: &ParamSet| {
            p.tensors
                .iter()
                .flat_map(|t| t.iter().map(|v| v.to_bits()))
                .collect::<Vec<u32>>()
        };
        assert_eq!(bits(&resumed.params), bits(&straight.params));
        assert_eq!(bits(&resumed.ema), bits(&straight.ema));
        assert_eq!(resumed.losses, straight.losses);
        // A corrupted checkpoint is refused with a clear message.
        let mut bytes = std::fs::read(&path).expect("read");
        let n = bytes.len();
        bytes[n / 2] ^= 1;
        std::fs::write(&path, &bytes).expect("write");
        let err = Checkpoint::load(&path).expect_err("corrupt");
        assert!(err.to_string().contains("checksum"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
