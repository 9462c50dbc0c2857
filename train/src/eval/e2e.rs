//! End-to-end evaluation tests: a tiny model trained, exported and run on every backend,
//! and the DP / DPPO baselines through the same path.

use super::*;
use crate::pretrain::tests::{tiny_net, toy_dataset};
use crate::pretrain::{Checkpoint, PretrainConfig, Windows, train};
use infer_core::Model;
use sim::{Env, Params};

/// A hatch checkpoint of `net` pretrained for `epochs` epochs (batch 16, one warm-up
/// epoch) on the toy dataset of three 16-step episodes.
fn pretrained(net: crate::sdp::SdpConfig, epochs: usize) -> Checkpoint {
    let data = toy_dataset(3, 16);
    let cfg = PretrainConfig {
        epochs,
        batch: 16,
        warmup_epochs: 1,
        ..Default::default()
    };
    let mut ck = Checkpoint::new("hatch", net, cfg, &data).expect("ckpt");
    let windows = Windows::of(&data, 4).expect("windows");
    train(&mut ck, &windows, epochs, None, &mut |_| {}).expect("train");
    ck
}

/// Trains a tiny model for a few epochs, exports it and runs all three backends.
#[test]
fn tiny_model_trains_exports_and_runs_on_every_backend() {
    let ck = pretrained(tiny_net(23), 3);
    let mut results = Vec::new();
    for backend in [Backend::Trainer, Backend::F32, Backend::Fixed] {
        let cfg = EvalConfig {
            task: "hatch".into(),
            episodes: 2,
            seed: 9,
            backend,
            max_episode_steps: Some(8),
            end_on_success: false,
            mean_path: false,
        };
        let r = evaluate(&ck, &cfg).expect("eval");
        assert_eq!(r.episodes, 2);
        assert!((r.mean_length - 8.0).abs() < 1e-9, "{r:?}");
        assert!(r.avg_return.is_finite() && r.avg_return >= 0.0 && r.avg_return <= 8.0);
        assert!(r.energy_uj_per_chunk > 0.0 && r.ann_energy_uj_per_chunk > 0.0);
        // Every episode runs 8 control steps, i.e. ⌈8 / horizon⌉ chunks.
        let chunks = 8usize.div_ceil(ck.net.config.horizon) as f64;
        let ratio = r.energy_uj_per_episode / r.energy_uj_per_chunk;
        assert!(
            (ratio - chunks).abs() < 1e-9,
            "{ratio} chunks per episode, want {chunks}"
        );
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
    let blob =
        crate::export::blob(&ck.net, &ck.ema, &ck.normalization, Default::default()).expect("blob");
    let mut cfg = EvalConfig {
        task: "hatch".into(),
        episodes: 1,
        seed: 0,
        backend: Backend::Trainer,
        max_episode_steps: Some(4),
        end_on_success: false,
        mean_path: false,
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
    use crate::dppo::{FinetuneConfig, Finetuner, TrainScope};
    use crate::rl::EpisodeTracker;
    let ck = pretrained(tiny_net(23).ann_of(), 2);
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
                mean_path: false,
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
