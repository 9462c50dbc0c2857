//! The policies of an exported blob: infer-core's fixed-point or f32 path, or the
//! trainer's own sampling chain on the checkpoint's EMA weights (with infer-core's f32 path
//! counting the same observations alongside), and their evaluation. Not for the episode
//! loop (see [`super::episode`]).

use infer_core::{ActOptions, I8F24, I16F16, Model, NoiseMode, OpCounts, Workspace};
use rayon::prelude::*;
use sim::{Env, Params};

use super::episode::{EpisodeOut, run_policy_episode};
use super::{Backend, EvalConfig, EvalResult, summarize};
use crate::diffusion::{Noise, Schedule, sample};
use crate::export::{normalize_obs, unnormalize_actions};
use crate::pretrain::Checkpoint;
use crate::{Error, Result};

/// Runs the evaluation of checkpoint `ck` (EMA weights, exported to a blob in memory).
pub fn evaluate(ck: &Checkpoint, cfg: &EvalConfig) -> Result<EvalResult> {
    let opts = crate::export::ExportOptions::for_task(&ck.task);
    let blob = crate::export::blob(&ck.net, &ck.ema, &ck.normalization, opts)?;
    evaluate_blob(&blob, Some(ck), cfg)
}

/// Runs the evaluation of an exported blob; the trainer backend also needs the
/// checkpoint the blob came from.
pub fn evaluate_blob(blob: &[u8], ck: Option<&Checkpoint>, cfg: &EvalConfig) -> Result<EvalResult> {
    cfg.check()?;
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
    if cfg.mean_path && cfg.backend == Backend::Trainer {
        return Err(Error::Config(
            "mean-path sampling runs on the f32 and fixed backends, not the trainer's",
        ));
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
        vec![I8F24::ZERO; size.values],
        vec![0u8; size.spikes],
    );
    let mut chunk_f = vec![0.0f32; spec.chunk_len()];
    let mut chunk_q = vec![I16F16::ZERO; spec.chunk_len()];
    let map = |e: infer_core::ActError| Error::Infer(e.to_string());
    let mut act = |obs: &[f32], seed: u64, counts: &mut OpCounts| -> Result<Vec<f32>> {
        let opts = ActOptions {
            seed,
            noise: if cfg.mean_path {
                NoiseMode::MeanPath
            } else {
                NoiseMode::Ddpm
            },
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
