//! GBC, the Gaussian behaviour-cloning baseline of the paper's Table II: an MLP (Mish
//! between layers) maps the normalised observation to the mean and log-std of a diagonal
//! Gaussian over the normalised action chunk, trained by negative log-likelihood on the
//! same demonstration windows as the SDP; the evaluation acts with the mean. Its energy is
//! the MACs of one forward pass (one per chunk, no denoising chain), priced with the same
//! `infer_core::EnergyModel` presets as every other method. Not for fine-tuning (PPO/GPPO
//! reuse the network, not this trainer).

use std::path::Path;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sim::Dataset;
use sim::record::Normalization;

use crate::chunked::{chunked_grads, chunks_for};
use crate::eval::{EvalConfig, EvalResult, evaluate_policy};
use crate::export::{normalize_obs, unnormalize_actions};
use crate::layers::{Linear, Mat, ParamSet, mish, mish_backward};
use crate::optim::{AdamW, cosine_lr};
use crate::pretrain::Windows;
use crate::{Error, Result};

/// GBC hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GbcConfig {
    /// Hidden widths of the MLP.
    pub hidden: Vec<usize>,
    /// Actions per chunk (the SDP's horizon, so both execute the same chunks open-loop).
    pub horizon: usize,
    /// Epochs over the windows.
    pub epochs: usize,
    /// Batch size.
    pub batch: usize,
    /// Peak learning rate (cosine schedule to a tenth, no warm-up).
    pub lr: f32,
    /// AdamW weight decay.
    pub weight_decay: f32,
    /// Bounds of the predicted log-std.
    pub log_std_range: (f32, f32),
    /// Seed of initialisation and batching.
    pub seed: u64,
}

impl Default for GbcConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256],
            horizon: 4,
            epochs: 100,
            batch: 256,
            lr: 1e-3,
            weight_decay: 1e-6,
            log_std_range: (-5.0, 1.0),
            seed: 0,
        }
    }
}

/// The Gaussian MLP.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Gbc {
    /// Observation length.
    pub obs_dim: usize,
    /// Chunk length (horizon × action_dim).
    pub chunk_len: usize,
    /// Layers; the last one outputs 2 × chunk_len (mean, then log-std).
    pub layers: Vec<Linear>,
    /// Log-std bounds.
    pub log_std_range: (f32, f32),
}

/// Activations kept for the backward pass.
#[derive(Debug)]
pub struct GbcCache {
    inputs: Vec<Mat>,
    pre: Vec<Mat>,
    raw_log_std: Mat,
}

impl Gbc {
    /// Registers the layers in `ps`.
    pub fn new(
        ps: &mut ParamSet,
        obs_dim: usize,
        chunk_len: usize,
        hidden: &[usize],
        log_std_range: (f32, f32),
        rng: &mut impl Rng,
    ) -> Self {
        let mut widths = vec![obs_dim];
        widths.extend_from_slice(hidden);
        widths.push(2 * chunk_len);
        let layers = widths
            .windows(2)
            .enumerate()
            .map(|(i, w)| Linear::new(ps, &format!("gbc.{i}"), w[0], w[1], rng))
            .collect();
        Self {
            obs_dim,
            chunk_len,
            layers,
            log_std_range,
        }
    }

    /// Mean and (clamped) log-std of the chunk for every column of `s` (obs × B).
    pub fn forward(&self, ps: &ParamSet, s: &Mat) -> (Mat, Mat, GbcCache) {
        let (mut inputs, mut pre) = (Vec::new(), Vec::new());
        let mut h = s.clone();
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            let z = l.forward(ps, &h);
            inputs.push(h);
            if i == last {
                h = z;
            } else {
                h = mish(&z);
                pre.push(z);
            }
        }
        let c = self.chunk_len;
        let mean = h.rows(0, c).into_owned();
        let raw = h.rows(c, c).into_owned();
        let (lo, hi) = self.log_std_range;
        let log_std = raw.map(|v| v.clamp(lo, hi));
        (
            mean,
            log_std,
            GbcCache {
                inputs,
                pre,
                raw_log_std: raw,
            },
        )
    }

    /// Accumulates parameter gradients given dL/dmean and dL/dlog-std.
    pub fn backward(
        &self,
        ps: &ParamSet,
        grads: &mut [Mat],
        cache: &GbcCache,
        dmean: &Mat,
        dlog_std: &Mat,
    ) {
        let c = self.chunk_len;
        let (lo, hi) = self.log_std_range;
        let mut dy = Mat::zeros(2 * c, dmean.ncols());
        dy.rows_mut(0, c).copy_from(dmean);
        let dls = dlog_std.zip_map(
            &cache.raw_log_std,
            |g, r| {
                if r > lo && r < hi { g } else { 0.0 }
            },
        );
        dy.rows_mut(c, c).copy_from(&dls);
        for i in (0..self.layers.len()).rev() {
            let dx = self.layers[i].backward(ps, grads, &cache.inputs[i], &dy);
            if i > 0 {
                dy = mish_backward(&cache.pre[i - 1], &dx);
            }
        }
    }

    /// Multiply-accumulates of every layer in one forward pass (one observation).
    pub fn layer_macs(&self, ps: &ParamSet) -> Vec<u64> {
        self.layers
            .iter()
            .map(|l| ps.tensors[l.w].len() as u64)
            .collect()
    }

    /// Multiply-accumulates of one forward pass (one observation).
    pub fn macs(&self, ps: &ParamSet) -> u64 {
        self.layer_macs(ps).iter().sum()
    }
}

/// Mean Gaussian negative log-likelihood (without the constant) and its gradients with
/// respect to the mean and the log-std.
pub fn gaussian_nll(target: &Mat, mean: &Mat, log_std: &Mat) -> (f32, Mat, Mat) {
    let n = target.len().max(1) as f32;
    let mut loss = 0.0f32;
    let mut dmean = Mat::zeros(mean.nrows(), mean.ncols());
    let mut dls = Mat::zeros(mean.nrows(), mean.ncols());
    for k in 0..target.len() {
        let inv = (-log_std[k]).exp();
        let z = (target[k] - mean[k]) * inv;
        loss += 0.5 * z * z + log_std[k];
        dmean[k] = -z * inv / n;
        dls[k] = (1.0 - z * z) / n;
    }
    (loss / n, dmean, dls)
}

/// A trained GBC with everything evaluation needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GbcCheckpoint {
    /// Task name.
    pub task: String,
    /// Action dimension.
    pub action_dim: usize,
    /// Configuration.
    pub config: GbcConfig,
    /// Network.
    pub net: Gbc,
    /// Weights.
    pub params: ParamSet,
    /// Normalisation of the training data.
    pub normalization: Normalization,
    /// Mean NLL per epoch.
    pub losses: Vec<f32>,
}

const GBC_MAGIC: &[u8; 8] = b"LSDPGBC1";

impl GbcCheckpoint {
    /// Writes the checkpoint atomically with a CRC.
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::files::save(path, GBC_MAGIC, self)
    }

    /// Reads a checkpoint written by [`GbcCheckpoint::save`].
    pub fn load(path: &Path) -> Result<Self> {
        crate::files::load(path, GBC_MAGIC, "GBC checkpoint")
    }

    /// The mean action chunk (raw units) for one raw observation.
    pub fn act(&self, obs: &[f32]) -> Vec<f32> {
        let s = normalize_obs(&self.normalization, obs);
        let (mean, _, _) = self.net.forward(&self.params, &s);
        unnormalize_actions(&self.normalization, &mean, self.action_dim)
    }

    /// A chunk drawn from the policy's Gaussian (normalised units, clamped to [−1, 1],
    /// then raw) with the noise of `seed`.
    pub fn act_sampled(&self, obs: &[f32], seed: u64) -> Vec<f32> {
        let s = normalize_obs(&self.normalization, obs);
        let (mean, log_std, _) = self.net.forward(&self.params, &s);
        let x = gaussian_draw(&mean, &log_std, seed);
        unnormalize_actions(
            &self.normalization,
            &Mat::from_column_slice(x.len(), 1, &x),
            self.action_dim,
        )
    }
}

/// One draw from the diagonal Gaussian (`mean`, exp(`log_std`)) of a single column, with
/// the noise of `seed`, clamped to the normalised action range [−1, 1].
pub(crate) fn gaussian_draw(mean: &Mat, log_std: &Mat, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    mean.iter()
        .zip(log_std.iter())
        .map(|(&mu, &ls)| {
            (mu + ls.exp() * crate::diffusion::standard_normal(&mut rng)).clamp(-1.0, 1.0)
        })
        .collect()
}

/// Trains GBC on `data`; `progress(epoch, loss)` is called after every epoch.
pub fn train(
    data: &Dataset,
    cfg: &GbcConfig,
    mut progress: impl FnMut(usize, f32),
) -> Result<GbcCheckpoint> {
    if cfg.epochs == 0 || cfg.batch == 0 || cfg.horizon == 0 {
        return Err(Error::Config("GBC needs epochs, batch and horizon ≥ 1"));
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0) {
        return Err(Error::Config("GBC learning rate must be positive"));
    }
    let w = Windows::of(data, cfg.horizon)?;
    let (od, ad) = (data.spec.obs_dim, data.spec.action_dim);
    let chunk = cfg.horizon * ad;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut params = ParamSet::new();
    let net = Gbc::new(
        &mut params,
        od,
        chunk,
        &cfg.hidden,
        cfg.log_std_range,
        &mut rng,
    );
    let mut opt = AdamW::new(&params, cfg.weight_decay);
    let mut order: Vec<usize> = (0..w.len()).collect();
    let mut losses = Vec::with_capacity(cfg.epochs);
    for epoch in 0..cfg.epochs {
        order.shuffle(&mut rng);
        let lr = cosine_lr(epoch, cfg.epochs, 0, cfg.lr, cfg.lr * 0.1);
        let (mut sum, mut batches) = (0.0f32, 0usize);
        for idx in order.chunks(cfg.batch) {
            // Fixed gradient chunks in parallel, each weighted by its share of the batch.
            let b = idx.len();
            let (parts, g) = chunked_grads(
                b,
                chunks_for(b),
                || params.zeros_like(),
                |r, g| {
                    let idx = &idx[r];
                    let share = idx.len() as f32 / b as f32;
                    let s = Mat::from_fn(od, idx.len(), |i, j| w.obs[(i, idx[j])]);
                    let a = Mat::from_fn(chunk, idx.len(), |i, j| w.actions[(i, idx[j])]);
                    let (mean, log_std, cache) = net.forward(&params, &s);
                    let (loss, dm, dl) = gaussian_nll(&a, &mean, &log_std);
                    net.backward(&params, g, &cache, &(dm * share), &(dl * share));
                    loss * share
                },
            );
            let loss: f32 = parts.iter().sum();
            if !loss.is_finite() {
                return Err(Error::Config("GBC loss diverged (not finite)"));
            }
            opt.step(&mut params, &g, lr);
            sum += loss;
            batches += 1;
        }
        let l = sum / batches.max(1) as f32;
        losses.push(l);
        progress(epoch + 1, l);
    }
    Ok(GbcCheckpoint {
        task: data.spec.name.clone(),
        action_dim: ad,
        config: cfg.clone(),
        net,
        params,
        normalization: data.normalization.clone(),
        losses,
    })
}

/// Evaluates the mean policy; its MACs per chunk are counted into the op counter (one
/// forward pass per chunk) and priced like every other method's.
pub fn evaluate(ck: &GbcCheckpoint, cfg: &EvalConfig, mode: ActMode) -> Result<EvalResult> {
    if ck.task != cfg.task {
        return Err(Error::Spec(format!(
            "GBC checkpoint is for task `{}`, not `{}`",
            ck.task, cfg.task
        )));
    }
    evaluate_mlp(&ck.net, &ck.params, cfg, |obs, seed| match mode {
        ActMode::Mean => ck.act(obs),
        ActMode::Sample => ck.act_sampled(obs, seed),
    })
}

/// How a Gaussian policy acts in evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActMode {
    /// The mean chunk (deterministic).
    #[default]
    Mean,
    /// A draw from the Gaussian, seeded per chunk by the evaluation.
    Sample,
}

/// Evaluates a policy that runs one forward pass of `net` per chunk (`act` maps a raw
/// observation and the chunk's seed to a raw chunk): the MACs of every layer are counted per chunk into
/// infer-core's op counter and priced like every other method's. Shared by GBC and the
/// Gaussian PPO baselines.
pub fn evaluate_mlp(
    net: &Gbc,
    params: &ParamSet,
    cfg: &EvalConfig,
    act: impl Fn(&[f32], u64) -> Vec<f32> + Sync,
) -> Result<EvalResult> {
    let per_layer = net.layer_macs(params);
    if per_layer.len() > infer_core::OpCounts::default().layers.len() {
        return Err(Error::Config(
            "the MLP has more layers than the op counter holds",
        ));
    }
    evaluate_policy(
        cfg,
        || {
            |obs: &[f32], seed: u64, counts: &mut infer_core::OpCounts| {
                for (l, m) in per_layer.iter().enumerate() {
                    counts.layers[l].macs += m;
                    counts.layers[l].calls += 1;
                }
                counts.chunks += 1;
                Ok(act(obs, seed))
            }
        },
        None,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trained_mean_reproduces_a_deterministic_demonstrator_in_raw_units() {
        // Actions are a smooth function of the observation: the mean policy must recover
        // them through the normalisation round trip.
        let data = crate::pretrain::tests::toy_dataset(4, 24);
        let cfg = GbcConfig {
            hidden: vec![64, 64],
            epochs: 300,
            batch: 32,
            lr: 3e-3,
            ..Default::default()
        };
        let ck = train(&data, &cfg, |_, _| {}).expect("train");
        assert!(
            ck.losses[ck.losses.len() - 1] < ck.losses[0] - 1.0,
            "{:?}",
            ck.losses
        );
        let (mut err, mut n) = (0.0f32, 0usize);
        for ep in &data.episodes {
            for t in 0..ep.actions.len() - cfg.horizon {
                let chunk = ck.act(&ep.observations[t]);
                for (k, a) in chunk.iter().enumerate() {
                    err += (a - ep.actions[t + k / 7][k % 7]).abs();
                    n += 1;
                }
            }
        }
        let mae = err / n as f32;
        assert!(mae < 0.05, "mean absolute action error {mae}");
    }

    #[test]
    fn training_gives_the_same_bits_for_one_and_two_threads() {
        let data = crate::pretrain::tests::toy_dataset(3, 20);
        let cfg = GbcConfig {
            hidden: vec![32, 32],
            epochs: 3,
            batch: 16,
            ..Default::default()
        };
        let run = || {
            let ck = train(&data, &cfg, |_, _| {}).expect("train");
            let w: Vec<u32> = ck
                .params
                .tensors
                .iter()
                .flat_map(|t| t.iter().map(|v| v.to_bits()))
                .collect();
            (w, ck.losses.iter().map(|l| l.to_bits()).collect::<Vec<_>>())
        };
        let one = crate::chunked::with_threads(1, run);
        assert!(one == crate::chunked::with_threads(2, run));
    }

    #[test]
    fn nll_gradients_match_finite_differences() {
        let t = Mat::from_fn(3, 2, |i, j| (i as f32 - j as f32) * 0.3);
        let m = Mat::from_fn(3, 2, |i, j| (i * j) as f32 * 0.1);
        let l = Mat::from_fn(3, 2, |i, j| -0.5 + 0.2 * (i + j) as f32);
        let (_, dm, dl) = gaussian_nll(&t, &m, &l);
        let h = 1e-3;
        for k in 0..6 {
            let (mut mp, mut mn) = (m.clone(), m.clone());
            mp[k] += h;
            mn[k] -= h;
            let fd = (gaussian_nll(&t, &mp, &l).0 - gaussian_nll(&t, &mn, &l).0) / (2.0 * h);
            assert!((fd - dm[k]).abs() < 1e-3, "mean {k}: {fd} vs {}", dm[k]);
            let (mut lp, mut ln) = (l.clone(), l.clone());
            lp[k] += h;
            ln[k] -= h;
            let fd = (gaussian_nll(&t, &m, &lp).0 - gaussian_nll(&t, &m, &ln).0) / (2.0 * h);
            assert!((fd - dl[k]).abs() < 1e-3, "log-std {k}: {fd} vs {}", dl[k]);
        }
    }

    #[test]
    fn network_gradients_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut ps = ParamSet::new();
        let net = Gbc::new(&mut ps, 4, 3, &[8, 8], (-5.0, 1.0), &mut rng);
        let s = Mat::from_fn(4, 5, |i, j| ((i * 5 + j) as f32 * 0.41).sin());
        let a = Mat::from_fn(3, 5, |i, j| ((i + 2 * j) as f32 * 0.7).cos() * 0.5);
        let loss = |ps: &ParamSet| {
            let (m, l, _) = net.forward(ps, &s);
            gaussian_nll(&a, &m, &l).0
        };
        let (m, l, cache) = net.forward(&ps, &s);
        let (_, dm, dl) = gaussian_nll(&a, &m, &l);
        let mut g = ps.zeros_like();
        net.backward(&ps, &mut g, &cache, &dm, &dl);
        for (ti, gt) in g.iter().enumerate() {
            for k in [0, gt.len() / 2, gt.len() - 1] {
                let h = 1e-2;
                let (mut up, mut dn) = (ps.clone(), ps.clone());
                up.tensors[ti][k] += h;
                dn.tensors[ti][k] -= h;
                let fd = (loss(&up) - loss(&dn)) / (2.0 * h);
                assert!(
                    (fd - gt[k]).abs() < 2e-3 + 2e-2 * fd.abs(),
                    "tensor {ti}[{k}]: fd {fd} vs {}",
                    gt[k]
                );
            }
        }
        assert_eq!(net.macs(&ps), 4 * 8 + 8 * 8 + 8 * 6);
    }
}
