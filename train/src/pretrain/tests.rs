//! Tests of pretraining, and the tiny dataset and network other modules' tests train on
//! (`toy_dataset`, `tiny_net`).

use super::*;
use crate::optim::AdamW;
use crate::sdp::SdpConfig;
use sim::Dataset;
use sim::record::Episode;
use sim::record::Normalization;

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
        train: super::checkpoint::PretrainConfigV2,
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
        train: (&ck.config).into(),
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
    let mut straight = Checkpoint::new("hatch", tiny_net(23), tiny_cfg(4), &data).expect("ckpt");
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

/// Settings that cannot train are refused when the run is created (`lr = nan` used to be
/// found only as "training loss became non-finite" after an epoch), and a checkpoint
/// whose tensors do not fit its configuration is refused when it is read.
#[test]
fn bad_settings_and_inconsistent_checkpoints_are_refused_up_front() {
    let data = toy_dataset(2, 10);
    for (edit, want) in [
        (
            (|c: &mut PretrainConfig| c.lr = f32::NAN) as fn(&mut PretrainConfig),
            "lr",
        ),
        (|c| c.lr = -1e-3, "lr"),
        (|c| c.lr_min = f32::INFINITY, "lr_min"),
        (|c| c.weight_decay = 2.0, "weight_decay"),
        (|c| c.ema_decay = f32::NAN, "ema_decay"),
    ] {
        let mut cfg = tiny_cfg(2);
        edit(&mut cfg);
        let e = Checkpoint::new("hatch", tiny_net(23), cfg, &data).unwrap_err();
        assert!(e.to_string().contains(want), "{want}: {e}");
    }
    let ck = Checkpoint::new("hatch", tiny_net(23), tiny_cfg(2), &data).expect("ckpt");
    ck.check().expect("a fresh checkpoint is consistent");
    let mut bad = ck.clone();
    bad.ema.tensors.pop();
    assert!(bad.check().unwrap_err().contains("EMA tensors"));
    let mut bad = ck.clone();
    bad.params.tensors[0] = crate::layers::Mat::zeros(3, 3);
    assert!(bad.check().unwrap_err().contains("parameter tensors"));
    let mut bad = ck.clone();
    bad.normalization.obs_min.pop();
    assert!(bad.check().unwrap_err().contains("obs normalization"));
    let mut bad = ck;
    bad.net.config.hidden = 60_000;
    assert!(
        bad.check().is_err(),
        "a configuration beyond the size limit"
    );
}

/// The firing-rate penalty does what it is for: on the toy dataset, the same run with
/// λ = 2 ends with fewer spikes per neuron and timestep than with λ = 0 (and λ = 0 is the
/// plain MSE run: its reported rate is measured, not trained on). Bad weights are refused.
#[test]
fn spike_penalty_lowers_the_firing_rate() {
    let data = toy_dataset(4, 24);
    let w = Windows::of(&data, 4).expect("windows");
    let run = |lambda: f32| {
        let cfg = PretrainConfig {
            spike_penalty: lambda,
            ..tiny_cfg(12)
        };
        let mut ck = Checkpoint::new("hatch", tiny_net(23), cfg, &data).expect("ckpt");
        let mut rates = Vec::new();
        train(&mut ck, &w, 12, None, &mut |r| {
            rates.push(r.spike_rate.expect("snn"))
        })
        .expect("train");
        (
            rates[0],
            *rates.last().expect("rates"),
            *ck.losses.last().expect("loss"),
        )
    };
    let (r0_first, r0, loss0) = run(0.0);
    let (_, r2, loss2) = run(2.0);
    assert!(r0 > 0.0 && r0_first > 0.0, "the plain run spikes: {r0}");
    assert!(r2 < 0.7 * r0, "penalised rate {r2} vs plain {r0}");
    assert!(loss0.is_finite() && loss2.is_finite());
    for bad in [-1.0, f32::NAN, f32::INFINITY] {
        let cfg = PretrainConfig {
            spike_penalty: bad,
            ..tiny_cfg(1)
        };
        let err = Checkpoint::new("hatch", tiny_net(23), cfg, &data).expect_err("refused");
        assert!(err.to_string().contains("spike_penalty"), "{err}");
    }
    let ann = PretrainConfig {
        spike_penalty: 0.5,
        ..tiny_cfg(1)
    };
    let err = Checkpoint::new("hatch", tiny_net(23).ann_of(), ann, &data).expect_err("ann");
    assert!(err.to_string().contains("ANN"), "{err}");
}

/// A format-2 checkpoint (before the spike penalty existed) loads as the same run with
/// the penalty off, and a format-3 one keeps its penalty.
#[test]
fn format_2_checkpoints_load_with_the_penalty_off() {
    let data = toy_dataset(2, 8);
    let mut ck = Checkpoint::new("hatch", tiny_net(23), tiny_cfg(2), &data).expect("ckpt");
    let w = Windows::of(&data, 4).expect("windows");
    train(&mut ck, &w, 1, None, &mut |_| {}).expect("train");
    let path = std::env::temp_dir().join(format!("lsdppo-v2-{}.ckpt", std::process::id()));
    ck.save_v2(&path).expect("write v2");
    assert_eq!(&std::fs::read(&path).expect("read")[..8], CKPT_MAGIC_V2);
    let back = Checkpoint::load(&path).expect("format 2 loads");
    assert_eq!(back, ck);
    ck.config.spike_penalty = 0.25;
    ck.save(&path).expect("write v3");
    let back = Checkpoint::load(&path).expect("format 3 loads");
    let _ = std::fs::remove_file(&path);
    assert_eq!(back.config.spike_penalty.to_bits(), 0.25f32.to_bits());
    assert_eq!(back, ck);
}
