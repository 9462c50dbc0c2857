//! Evaluation of a policy in the simulator: parallel episodes (rayon), each chunk of
//! `horizon` actions executed open-loop, success by the sim's own predicate, a Wilson 95 %
//! interval on the success rate, average return and length, and the energy per action
//! chunk counted by infer-core on the code that runs (for the trainer backend, infer-core's
//! f32 path counts the same observations alongside). Not for training.

use infer_core::{ActOptions, EnergyModel, I16F16, Model, NoiseMode, OpCounts, Workspace};
use rayon::prelude::*;
use serde::Serialize;
use sim::{Env, Params};

use crate::diffusion::{Noise, Schedule, sample};
use crate::export::{normalize_obs, unnormalize_actions};
use crate::pretrain::Checkpoint;
use crate::{Error, Result};

/// Which implementation produces the actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// The trainer's own f32 forward pass on the EMA weights.
    Trainer,
    /// infer-core's f32 path on the exported blob.
    F32,
    /// infer-core's integer path on the exported blob.
    Fixed,
}

impl Backend {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Trainer => "trainer",
            Self::F32 => "f32",
            Self::Fixed => "fixed",
        }
    }
}

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// Task name.
    pub task: String,
    /// Episodes.
    pub episodes: usize,
    /// Base seed (env resets and sampler noise derive from it).
    pub seed: u64,
    /// Backend.
    pub backend: Backend,
    /// Episode length override.
    pub max_episode_steps: Option<usize>,
    /// Stop an episode at its first success (faster; returns are then shorter sums).
    pub end_on_success: bool,
}

/// The result, shaped as `lsdppo eval --json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    /// Task name.
    pub task: String,
    /// Backend name.
    pub backend: &'static str,
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that succeeded.
    pub success_rate: f64,
    /// Wilson 95 % interval of the success rate.
    pub success_ci95: [f64; 2],
    /// Mean sum of rewards.
    pub avg_return: f64,
    /// Mean episode length, control steps.
    pub mean_length: f64,
    /// Counted energy per action chunk, µJ, FP32 45 nm preset.
    pub energy_uj_per_chunk: f64,
    /// The ANN diffusion MLP of the same widths, same preset and kernel.
    pub ann_energy_uj_per_chunk: f64,
    /// Counted energy per chunk under every preset.
    pub energy_uj_per_chunk_by_preset: Vec<(&'static str, f64)>,
    /// The recorded successful episode of lowest index (poses for trajectory plots).
    #[serde(skip)]
    pub first_success: Option<sim::Episode>,
}

/// Wilson score interval for `k` successes in `n` trials at 95 %.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let (n, p, z) = (n as f64, k as f64 / n as f64, 1.959_964);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

struct EpisodeOut {
    episode: sim::Episode,
    success: bool,
    ret: f64,
    len: usize,
    counts: OpCounts,
}

/// Runs the evaluation of checkpoint `ck` (EMA weights, exported to a blob in memory).
pub fn evaluate(ck: &Checkpoint, cfg: &EvalConfig) -> Result<EvalResult> {
    let task_id = sim::TASK_NAMES
        .iter()
        .position(|t| *t == ck.task)
        .map_or(255, |i| i as u8);
    let opts = crate::export::ExportOptions {
        task: task_id,
        ..Default::default()
    };
    let blob = crate::export::blob(&ck.net, &ck.ema, &ck.normalization, opts)?;
    evaluate_blob(&blob, Some(ck), cfg)
}

/// Runs the evaluation of an exported blob; the trainer backend also needs the
/// checkpoint the blob came from.
pub fn evaluate_blob(blob: &[u8], ck: Option<&Checkpoint>, cfg: &EvalConfig) -> Result<EvalResult> {
    if cfg.episodes == 0 {
        return Err(Error::Config("episodes must be at least 1"));
    }
    let env_spec = Env::new(&cfg.task, Params::default())?.spec().clone();
    let model = Model::from_bytes(blob).map_err(|e| Error::Infer(e.to_string()))?;
    let spec = model.spec();
    if usize::from(spec.obs_dim) != env_spec.obs_dim
        || usize::from(spec.action_dim) != env_spec.action_dim
    {
        return Err(Error::Spec(format!(
            "model is for obs {} / action {}, task `{}` has {} / {}",
            spec.obs_dim, spec.action_dim, cfg.task, env_spec.obs_dim, env_spec.action_dim
        )));
    }
    if let Some(id) = sim::TASK_NAMES.get(usize::from(spec.task))
        && *id != cfg.task
    {
        return Err(Error::Spec(format!(
            "model was exported for task `{id}`, not `{}`",
            cfg.task
        )));
    }
    let trainer = match (cfg.backend, ck) {
        (Backend::Trainer, None) => {
            return Err(Error::Config(
                "the trainer backend needs a checkpoint, not a blob",
            ));
        }
        (Backend::Trainer, Some(c)) => {
            let sched = Schedule::new(c.net.config.k_steps, spec.std_floor);
            Some((c, sched, c.net.config.sdli.map_or(0.0, |s| s.psi_max)))
        }
        _ => None,
    };
    let outs: Vec<Result<EpisodeOut>> = (0..cfg.episodes)
        .into_par_iter()
        .map(|e| {
            run_episode(
                trainer.as_ref().map(|(c, s, p)| (*c, s, *p)),
                &model,
                cfg,
                e,
            )
        })
        .collect();
    summarize(
        cfg,
        outs,
        Some(crate::energy::ann_reference_energy(model.spec())?),
    )
}

/// Runs `cfg.episodes` episodes in parallel with a policy built per episode by `make`:
/// the policy maps (raw observation, chunk seed, op counter) to one raw action chunk and
/// counts the operations it executes. `ann_energy` is the ANN reference per chunk, if any.
pub fn evaluate_policy<P, F>(
    cfg: &EvalConfig,
    make: F,
    ann_energy: Option<f64>,
) -> Result<EvalResult>
where
    F: Fn() -> P + Sync,
    P: FnMut(&[f32], u64, &mut OpCounts) -> Result<Vec<f32>>,
{
    if cfg.episodes == 0 {
        return Err(Error::Config("episodes must be at least 1"));
    }
    let outs: Vec<Result<EpisodeOut>> = (0..cfg.episodes)
        .into_par_iter()
        .map(|e| run_policy_episode(cfg, e, &mut make()))
        .collect();
    summarize(cfg, outs, ann_energy)
}

fn summarize(
    cfg: &EvalConfig,
    outs: Vec<Result<EpisodeOut>>,
    ann_energy: Option<f64>,
) -> Result<EvalResult> {
    let mut outs_ok = Vec::with_capacity(outs.len());
    for o in outs {
        outs_ok.push(o?);
    }
    let n = outs_ok.len().max(1);
    let k = outs_ok.iter().filter(|o| o.success).count();
    let mut counts = OpCounts::default();
    for o in &outs_ok {
        counts.add(&o.counts);
    }
    let chunks = counts.chunks.max(1) as f64;
    let per_chunk = |m: &EnergyModel| m.of(&counts) / chunks;
    Ok(EvalResult {
        task: cfg.task.clone(),
        backend: cfg.backend.name(),
        episodes: outs_ok.len(),
        success_rate: k as f64 / n as f64,
        success_ci95: wilson95(k, n),
        avg_return: outs_ok.iter().map(|o| o.ret).sum::<f64>() / n as f64,
        mean_length: outs_ok.iter().map(|o| o.len as f64).sum::<f64>() / n as f64,
        energy_uj_per_chunk: per_chunk(&EnergyModel::FP32_45NM),
        ann_energy_uj_per_chunk: ann_energy.unwrap_or(f64::NAN),
        energy_uj_per_chunk_by_preset: EnergyModel::PRESETS
            .iter()
            .map(|p| (p.name, per_chunk(p)))
            .collect(),
        first_success: outs_ok.into_iter().find(|o| o.success).map(|o| o.episode),
    })
}

/// A policy as evaluation drives it: (raw observation, chunk seed, op counter) → chunk.
type ChunkPolicy<'a> = dyn FnMut(&[f32], u64, &mut OpCounts) -> Result<Vec<f32>> + 'a;

type TrainerPolicy<'a> = Option<(&'a Checkpoint, &'a Schedule, f32)>;

fn run_episode(
    trainer: TrainerPolicy<'_>,
    model: &Model<'_>,
    cfg: &EvalConfig,
    e: usize,
) -> Result<EpisodeOut> {
    let spec = model.spec();
    let ad = spec.action_dim as usize;
    let size = model.workspace_size();
    let (mut vf, mut vq, mut sp) = (
        vec![0.0f32; size.values],
        vec![I16F16::ZERO; size.values],
        vec![0u8; size.spikes],
    );
    let mut chunk_f = vec![0.0f32; spec.chunk_len()];
    let mut chunk_q = vec![I16F16::ZERO; spec.chunk_len()];
    let map = |e: infer_core::ActError| Error::Infer(e.to_string());
    let mut act = |obs: &[f32], seed: u64, counts: &mut OpCounts| -> Result<Vec<f32>> {
        let opts = ActOptions {
            seed,
            noise: NoiseMode::Ddpm,
        };
        Ok(match cfg.backend {
            Backend::Fixed => {
                let q: Vec<I16F16> = obs
                    .iter()
                    .map(|&v| I16F16::saturating_from_num(v))
                    .collect();
                infer_core::act(
                    model,
                    &q,
                    opts,
                    &mut Workspace::new(&mut vq, &mut sp),
                    counts,
                    &mut chunk_q,
                )
                .map_err(map)?;
                chunk_q.iter().map(|v| v.to_num::<f32>()).collect()
            }
            Backend::F32 | Backend::Trainer => {
                // The trainer backend acts with the trainer's own chain; infer-core's f32
                // path counts the operations of the same observation alongside.
                infer_core::act(
                    model,
                    obs,
                    opts,
                    &mut Workspace::new(&mut vf, &mut sp),
                    counts,
                    &mut chunk_f,
                )
                .map_err(map)?;
                match trainer {
                    Some((ck, sched, psi)) if cfg.backend == Backend::Trainer => {
                        let s = normalize_obs(&ck.normalization, obs);
                        let x = sample(&ck.net, &ck.ema, sched, &s, &[seed], Noise::Ddpm, psi);
                        unnormalize_actions(&ck.normalization, &x, ad)
                    }
                    _ if cfg.backend == Backend::Trainer => {
                        return Err(Error::Config("trainer backend without a checkpoint"));
                    }
                    _ => chunk_f.clone(),
                }
            }
        })
    };
    run_policy_episode(cfg, e, &mut act)
}

/// One evaluation episode: reset from (seed, episode index), chunks from `act` executed
/// open-loop until the time limit (or the first success with `end_on_success`).
fn run_policy_episode(cfg: &EvalConfig, e: usize, act: &mut ChunkPolicy<'_>) -> Result<EpisodeOut> {
    let mut env = Env::new(&cfg.task, Params::default())?;
    if let Some(n) = cfg.max_episode_steps {
        env = env.with_max_episode_steps(n);
    }
    let ad = env.spec().action_dim;
    let ep_seed = mix(cfg.seed, e as u64 + 1);
    let mut obs = env.reset(ep_seed);
    let mut episode = sim::Episode::start(&env, &obs);
    let mut counts = OpCounts::default();
    let (mut ret, mut len, mut success) = (0.0f64, 0usize, false);
    'episode: for c in 0.. {
        let seed = mix(ep_seed, c as u64 + 1);
        let actions = act(&obs, seed, &mut counts)?;
        if actions.is_empty() || actions.len() % ad != 0 {
            return Err(Error::Spec(format!(
                "policy returned {} action values, not a multiple of {ad}",
                actions.len()
            )));
        }
        for a in actions.chunks(ad) {
            let step = env.step(a)?;
            episode.push(a, &step);
            ret += f64::from(step.reward);
            len += 1;
            success |= step.success;
            obs = step.obs;
            if step.truncated || (cfg.end_on_success && step.success) {
                break 'episode;
            }
        }
    }
    Ok(EpisodeOut {
        episode,
        success,
        ret,
        len,
        counts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_reference_values() {
        // 8 of 10: the textbook Wilson interval is [0.490, 0.943].
        let [lo, hi] = wilson95(8, 10);
        assert!(
            (lo - 0.4902).abs() < 1e-3 && (hi - 0.9433).abs() < 1e-3,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(0, 20);
        assert!(lo.abs() < 1e-12 && (hi - 0.1611).abs() < 1e-3, "{hi}");
    }
}

#[cfg(test)]
mod e2e {
    use super::*;
    use crate::pretrain::tests::{tiny_net, toy_dataset};
    use crate::pretrain::{PretrainConfig, Windows, train};

    /// Trains a tiny model for a few epochs, exports it and runs all three backends.
    #[test]
    fn tiny_model_trains_exports_and_runs_on_every_backend() {
        let data = toy_dataset(3, 16);
        let cfg = PretrainConfig {
            epochs: 3,
            batch: 16,
            warmup_epochs: 1,
            ..Default::default()
        };
        let mut ck = Checkpoint::new("hatch", tiny_net(23), cfg, &data).expect("ckpt");
        train(
            &mut ck,
            &Windows::of(&data, 4).expect("windows"),
            3,
            None,
            &mut |_| {},
        )
        .expect("train");
        let mut results = Vec::new();
        for backend in [Backend::Trainer, Backend::F32, Backend::Fixed] {
            let cfg = EvalConfig {
                task: "hatch".into(),
                episodes: 2,
                seed: 9,
                backend,
                max_episode_steps: Some(8),
                end_on_success: false,
            };
            let r = evaluate(&ck, &cfg).expect("eval");
            assert_eq!(r.episodes, 2);
            assert!((r.mean_length - 8.0).abs() < 1e-9, "{r:?}");
            assert!(r.avg_return.is_finite() && r.avg_return >= 0.0 && r.avg_return <= 8.0);
            assert!(r.energy_uj_per_chunk > 0.0 && r.ann_energy_uj_per_chunk > 0.0);
            assert!(r.success_ci95[0] <= r.success_rate && r.success_rate <= r.success_ci95[1]);
            results.push(r);
        }
        // The trainer and infer-core f32 act alike (parity is tested exactly elsewhere); their
        // counted energy comes from the same kernel on the same observations.
        assert!(
            (results[0].energy_uj_per_chunk - results[1].energy_uj_per_chunk).abs()
                < 1e-6 * results[1].energy_uj_per_chunk.max(1.0)
        );
        // A blob alone cannot run the trainer backend; a wrong task is refused.
        let blob = crate::export::blob(&ck.net, &ck.ema, &ck.normalization, Default::default())
            .expect("blob");
        let mut cfg = EvalConfig {
            task: "hatch".into(),
            episodes: 1,
            seed: 0,
            backend: Backend::Trainer,
            max_episode_steps: Some(4),
            end_on_success: false,
        };
        assert!(evaluate_blob(&blob, None, &cfg).is_err());
        cfg.task = "panel".into();
        cfg.backend = Backend::Fixed;
        let err = evaluate_blob(&blob, None, &cfg).expect_err("dims differ");
        assert!(err.to_string().contains("panel"), "{err}");
    }

    /// The DP and DPPO baselines end to end: the ANN diffusion MLP pretrains, fine-tunes
    /// with the same DPPO code for two iterations, exports a blob of the ANN kind with both
    /// weight sets and runs on infer-core's fixed-point path with counted MACs and no ACs.
    #[test]
    fn dp_and_dppo_train_export_and_run_end_to_end() {
        use crate::finetune::{EpisodeTracker, FinetuneConfig, Finetuner, TrainScope};
        let data = toy_dataset(3, 16);
        let cfg = PretrainConfig {
            epochs: 2,
            batch: 16,
            warmup_epochs: 1,
            ..Default::default()
        };
        let mut ck = Checkpoint::new("hatch", tiny_net(23).ann_of(), cfg, &data).expect("ann ckpt");
        let windows = Windows::of(&data, 4).expect("windows");
        train(&mut ck, &windows, 2, None, &mut |_| {}).expect("train");
        let n = &ck.normalization;
        for scope in [TrainScope::All, TrainScope::Decoder] {
            let ft_cfg = FinetuneConfig {
                steps_per_iter: 2,
                update_epochs: 1,
                minibatch: 16,
                critic_warmup_iters: 1,
                scope,
                ..Default::default()
            };
            let mut ft = Finetuner::new(
                ck.net.clone(),
                &ck.ema,
                (n.obs_min.clone(), n.obs_max.clone()),
                (n.action_min.clone(), n.action_max.clone()),
                ft_cfg,
                2,
                false,
            )
            .expect("finetuner");
            let mut envs: Vec<Env> = (0..2)
                .map(|_| {
                    Env::new("hatch", Params::default())
                        .expect("env")
                        .with_max_episode_steps(8)
                })
                .collect();
            let mut tracker = EpisodeTracker::new(2);
            for _ in 0..2 {
                let st = ft.iterate(&mut envs, &mut tracker).expect("iterate");
                assert!(st.avg_return.is_finite());
            }
            assert!(ft.actor != ft.base, "the actor moved");
            let blob = crate::export::blob_with(
                &ft.net,
                &ft.base,
                Some(&ft.actor),
                n,
                crate::export::ExportOptions {
                    task: 0,
                    ..Default::default()
                },
            )
            .expect("blob");
            let model = Model::from_bytes(&blob).expect("valid");
            assert_eq!(model.spec().kind, infer_core::ModelKind::Ann);
            assert!(model.spec().has_finetuned);
            let r = evaluate_blob(
                &blob,
                None,
                &EvalConfig {
                    task: "hatch".into(),
                    episodes: 2,
                    seed: 3,
                    backend: Backend::Fixed,
                    max_episode_steps: Some(8),
                    end_on_success: false,
                },
            )
            .expect("eval");
            // An ANN pays only MACs: its energy per chunk equals the ANN reference.
            assert!(r.energy_uj_per_chunk > 0.0);
            assert!(
                (r.energy_uj_per_chunk - r.ann_energy_uj_per_chunk).abs()
                    < 1e-9 * r.ann_energy_uj_per_chunk,
                "{r:?}"
            );
        }
    }
}
