//! Tests of `pretrain`, `export` and `eval` as commands: resume rules, overwrite refusals,
//! the --save-success folder.

use super::*;

/// A fresh scratch folder and an untrained tiny hatch checkpoint saved in it.
fn tiny_run(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("lsdppo-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    let data = crate::test_support::random_hatch_dataset(8);
    let mut net = SdpConfig::cpu_default(data.spec.obs_dim, data.spec.action_dim);
    (net.hidden, net.cond_hidden, net.k_steps, net.k_finetune) = (16, 16, 4, 2);
    let ckpt = dir.join("pretrain.ckpt");
    Checkpoint::new("hatch", net, Default::default(), &data)
        .expect("ckpt")
        .save(&ckpt)
        .expect("save");
    (dir, ckpt)
}

/// `export` never writes the safetensors sidecar over its own blob and never replaces
/// an existing artifact without `--force`.
#[test]
fn export_refuses_a_safetensors_out_and_existing_files_without_force() {
    let (dir, ckpt) = tiny_run("export");
    let args = |out: &str, force: bool| ExportArgs {
        ckpt: ckpt.clone(),
        out: dir.join(out),
        weight_bits: 16,
        no_f32: false,
        force,
        json: false,
    };
    let e = export(&args("m.safetensors", false)).expect_err("sidecar over the blob");
    assert!(e.to_string().contains("names the blob"), "{e}");
    assert!(!dir.join("m.safetensors").exists(), "nothing written");
    export(&args("m.sdp", false)).expect("fresh export");
    let blob = std::fs::read(dir.join("m.sdp")).expect("blob");
    infer_core::Model::from_bytes(&blob).expect("a blob, not safetensors");
    let e = export(&args("m.sdp", false)).expect_err("exists");
    assert!(e.to_string().contains("--force"), "{e}");
    export(&args("m.sdp", true)).expect("replaced with --force");
    assert_eq!(std::fs::read(dir.join("m.sdp")).expect("blob"), blob);
}

/// `eval --save-success` into a folder that does not exist yet creates it before the
/// evaluation runs (it used to evaluate, then fail without printing the results).
#[test]
fn eval_prepares_the_save_success_folder_before_evaluating() {
    let (dir, ckpt) = tiny_run("evalsave");
    let target = dir.join("not/yet/here/episode.demos");
    eval(&EvalArgs {
        model: ckpt,
        task: "hatch".into(),
        episodes: 1,
        seed: 0,
        backend: BackendArg::Trainer,
        max_episode_steps: Some(4),
        end_on_success: false,
        mean_path: false,
        save_success: Some(target.clone()),
        json: false,
    })
    .expect("eval");
    assert!(target.parent().expect("parent").is_dir());
}

/// A fresh scratch folder holding a small random hatch dataset (`hatch.demos`).
fn scratch_demos(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("lsdppo-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    let demos = dir.join("hatch.demos");
    crate::test_support::random_hatch_dataset(8)
        .write(&demos)
        .expect("demos");
    (dir, demos)
}

/// A resumed pretraining drops metrics lines past its checkpoint (written before a
/// crash; they used to be kept, so epochs appeared twice) and refuses settings that
/// would change its schedule instead of ignoring them.
#[test]
fn pretrain_resume_trims_metrics_and_refuses_a_new_epoch_count() {
    let (dir, demos) = scratch_demos("ptresume");
    let out = dir.join("run");
    let args = |epochs: Option<usize>, resume: bool| PretrainArgs {
        demos: demos.clone(),
        out: out.clone(),
        preset: NetPreset::Cpu,
        config: None,
        kind: KindArg::Snn,
        hidden: None,
        blocks: None,
        epochs,
        seed: None,
        spike_penalty: None,
        resume,
        json: false,
    };
    pretrain(&args(Some(2), false)).expect("fresh run");
    // The run's metrics report its firing rate, and a resume may not change its penalty.
    let first = std::fs::read_to_string(out.join("metrics.jsonl")).expect("metrics");
    assert!(first.contains("\"spike_rate\""), "{first}");
    let e = pretrain(&PretrainArgs {
        spike_penalty: Some(0.5),
        ..args(None, true)
    })
    .expect_err("--spike-penalty on resume");
    assert!(e.to_string().contains("spike penalty 0"), "{e}");
    let e = pretrain(&PretrainArgs {
        hidden: Some(64),
        ..args(None, true)
    })
    .expect_err("--hidden on resume");
    assert!(e.to_string().contains("--hidden and --blocks"), "{e}");
    let m = out.join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&m).expect("metrics");
    text.push_str("{\"epoch\":7,\"loss\":0.5,\"lr\":0.001,\"samples_per_s\":1.0}\n");
    std::fs::write(&m, text).expect("write");
    let e = pretrain(&args(Some(5), true)).expect_err("--epochs on resume");
    assert!(e.to_string().contains("schedule of 2 epochs"), "{e}");
    pretrain(&args(None, true)).expect("resume");
    let epochs: Vec<u64> = std::fs::read_to_string(&m)
        .expect("metrics")
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).expect("json")["epoch"]
                .as_u64()
                .expect("epoch")
        })
        .collect();
    assert_eq!(epochs, [1, 2]);
}

/// `--hidden` and `--blocks` size the network of a fresh run (for the ANN too, after its
/// own block count), and a width of 0 is refused before anything is written.
#[test]
fn pretrain_hidden_and_blocks_size_the_network() {
    let (dir, demos) = scratch_demos("pretrain-size");
    let args = |out: &str, kind: KindArg, hidden: usize, blocks: usize| PretrainArgs {
        demos: demos.clone(),
        out: dir.join(out),
        preset: NetPreset::Cpu,
        config: None,
        kind,
        hidden: Some(hidden),
        blocks: Some(blocks),
        epochs: Some(1),
        seed: None,
        spike_penalty: None,
        resume: false,
        json: false,
    };
    for (out, kind) in [("snn", KindArg::Snn), ("ann", KindArg::Ann)] {
        pretrain(&args(out, kind, 24, 3)).expect("fresh run");
        let ck = Checkpoint::load(&dir.join(out).join("pretrain.ckpt")).expect("load");
        assert_eq!(
            (ck.net.config.hidden, ck.net.config.blocks),
            (24, 3),
            "{out}"
        );
    }
    let e = pretrain(&args("zero", KindArg::Snn, 0, 1)).expect_err("hidden 0");
    assert!(e.to_string().contains("hidden ≥ 1"), "{e}");
    assert!(!dir.join("zero").join("pretrain.ckpt").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
