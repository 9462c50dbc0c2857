//! Tests of the finetune settings: defaults, config file against flags, overrides,
//! unknown keys, and every committed config file.

use super::*;
use clap::Parser;

use crate::cli::{Cli, Command};

/// `lsdppo finetune <flags>` as the command line parses it.
fn parse(flags: &[&str]) -> FinetuneArgs {
    let argv = ["lsdppo", "finetune"].iter().chain(flags);
    match Cli::try_parse_from(argv).expect("parses").command {
        Some(Command::Finetune(a)) => a,
        other => panic!("not finetune: {other:?}"),
    }
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("lsdppo-cfg-{}-{name}", std::process::id()));
    std::fs::write(&p, text).expect("write config");
    p
}

/// The fine-tuning flags of the ablation's committed configs (scripts/ablation.sh), as
/// flags; the std floor (0.03) comes on top where a test needs it.
const ABLATION_FLAGS: [&str; 18] = [
    "--iterations",
    "40",
    "--envs",
    "32",
    "--max-minutes",
    "90",
    "--train-scope",
    "decoder",
    "--actor-lr",
    "3e-4",
    "--clip-scale",
    "10",
    "--minibatch",
    "10000",
    "--eval-every",
    "8",
    "--bc-coef",
    "0.5",
];

#[test]
fn without_flags_or_file_the_defaults_are_the_documented_ones() {
    let s = FinetuneSettings::of_args(&parse(&[])).expect("settings");
    assert_eq!(s, FinetuneSettings::default());
    let (i, e, u, m, w) = (
        s.iterations,
        s.envs,
        s.update_epochs,
        s.minibatch,
        s.critic_warmup,
    );
    assert_eq!((i, e, u, m, w), (40, 32, 10, 10_000, 2));
    assert_eq!((s.actor_lr, s.critic_lr, s.clip_scale), (3e-4, 1e-3, 10.0));
    assert_eq!((s.psi_max, s.sdli_adapt_lr), (0.2, 1e-4));
    assert_eq!((s.eval_every, s.eval_episodes, s.eval_seed), (8, 50, 1000));
    assert_eq!((s.train_scope, s.reward), (Scope::Decoder, RewardArg::Env));
    assert_eq!(s.min_std.to_bits(), 0.03f32.to_bits());
    // Without demonstrations there is no BC term and no SDLI adaptation.
    assert_eq!((s.bc().to_bits(), s.adapt_epochs()), (0f32.to_bits(), 0));
    assert!(s.max_minutes.is_none() && s.psi_warmup.is_none() && s.demos.is_none());
    // The trainer's own defaults fill what the command does not set.
    let c = s.finetune_config(25);
    let d = FinetuneConfig::default();
    assert_eq!(
        (c.gamma, c.lambda, c.vf_coef, c.target_kl),
        (d.gamma, d.lambda, d.vf_coef, d.target_kl)
    );
    // --target-kl reaches the trainer.
    let t = FinetuneSettings::of_args(&parse(&["--target-kl", "0.001"])).expect("settings");
    assert_eq!(t.finetune_config(25).target_kl.to_bits(), 1e-3f32.to_bits());
    // So do --gamma and --gae-lambda.
    let g = FinetuneSettings::of_args(&parse(&["--gamma", "0.99", "--gae-lambda", "0.5"]))
        .expect("settings");
    let gc = g.finetune_config(25);
    assert_eq!(
        (gc.gamma.to_bits(), gc.lambda.to_bits()),
        (0.99f32.to_bits(), 0.5f32.to_bits())
    );
}

#[test]
fn a_config_file_gives_the_run_its_flags_give_and_a_flag_overrides_it() {
    let mut flags = vec![
        "--ckpt",
        "a/pretrain.ckpt",
        "--method",
        "l-sdppo",
        "--out",
        "runs/x",
    ];
    flags.extend(ABLATION_FLAGS);
    flags.extend([
        "--demos",
        "data/cap.demos",
        "--sdli-adapt-epochs",
        "20",
        "--psi-warmup",
        "0",
        "--sdli-inverted",
        "--reward",
        "success",
        "--max-episode-steps",
        "40",
        "--seed",
        "3",
        "--min-std",
        "0.05",
    ]);
    let file = temp_file(
        "same.toml",
        r#"
ckpt = "a/pretrain.ckpt"
method = "l-sdppo"
out = "runs/x"
iterations = 40
envs = 32
max_minutes = 90
train_scope = "decoder"
actor_lr = 3e-4
clip_scale = 10
minibatch = 10000
eval_every = 8
bc_coef = 0.5
demos = "data/cap.demos"
sdli_adapt_epochs = 20
psi_warmup = 0
sdli_inverted = true
reward = "success"
max_episode_steps = 40
seed = 3
min_std = 0.05
"#,
    );
    let by_flags = FinetuneSettings::of_args(&parse(&flags)).expect("flags");
    let cfg = file.display().to_string();
    let by_file = FinetuneSettings::of_args(&parse(&["--config", &cfg])).expect("file");
    assert_eq!(by_file, by_flags);
    let (a, b) = (
        by_file.into_run().expect("run"),
        by_flags.into_run().expect("run"),
    );
    assert_eq!(a, b);
    assert_eq!(a.s.finetune_config(13), b.s.finetune_config(13));
    assert_eq!(a.s.sdli_config(), b.s.sdli_config());
    assert_eq!(a.s.finetune_config(13).min_std.to_bits(), 0.05f32.to_bits());
    // A flag given on the command line wins over the file; the rest stays the file's.
    let over = FinetuneSettings::of_args(&parse(&[
        "--config",
        &cfg,
        "--actor-lr",
        "1e-3",
        "--method",
        "sdppo",
    ]))
    .expect("override");
    assert_eq!((over.actor_lr, over.method), (1e-3, Some(Method::Sdppo)));
    assert_eq!((over.iterations, over.minibatch), (40, 10000));
    let _ = std::fs::remove_file(&file);
}

/// With demonstrations and no flags, a run gets the settings that lifted success: the BC
/// term at 0.5 and, for l-sdppo, 20 epochs of SDLI adaptation with ψ_max from the first
/// iteration; a flag given explicitly (even 0) wins.
#[test]
fn demonstrations_bring_the_bc_term_and_the_sdli_adaptation_unless_flags_say_otherwise() {
    let base = [
        "--ckpt",
        "a/pretrain.ckpt",
        "--out",
        "runs/x",
        "--demos",
        "data/cap.demos",
    ];
    let with = |extra: &[&str]| {
        let mut f = base.to_vec();
        f.extend(extra);
        FinetuneSettings::of_args(&parse(&f)).expect("settings")
    };
    let l = with(&["--method", "l-sdppo"]);
    assert_eq!((l.bc().to_bits(), l.adapt_epochs()), (0.5f32.to_bits(), 20));
    assert_eq!(l.sdli_config().warmup_iters, 0);
    assert_eq!(l.finetune_config(3).bc_coef.to_bits(), 0.5f32.to_bits());
    let sd = with(&["--method", "sdppo"]);
    assert_eq!(
        (sd.bc().to_bits(), sd.adapt_epochs()),
        (0.5f32.to_bits(), 0)
    );
    let off = with(&[
        "--method",
        "l-sdppo",
        "--bc-coef",
        "0",
        "--sdli-adapt-epochs",
        "0",
    ]);
    assert_eq!(
        (off.bc().to_bits(), off.adapt_epochs()),
        (0f32.to_bits(), 0)
    );
    assert_eq!(off.sdli_config().warmup_iters, 40 / 4);
    // The paper's settings stay one file away, and its zeros hold with demonstrations.
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/paper-finetune.toml");
    let cfg = paper.display().to_string();
    let p = with(&["--method", "l-sdppo", "--config", &cfg]);
    assert_eq!((p.bc().to_bits(), p.adapt_epochs()), (0f32.to_bits(), 0));
    assert_eq!((p.train_scope, p.envs, p.iterations), (Scope::All, 50, 101));
    assert_eq!(p.min_std.to_bits(), train::dppo::MIN_STD.to_bits());
    assert_eq!(p.sdli_config().warmup_iters, 12);
}

#[test]
fn an_unknown_key_is_refused_by_name_and_required_settings_are_asked_for() {
    let file = temp_file("bad.toml", "actor_lr = 1e-4\nactor_rate = 3\n");
    let err = FinetuneSettings::from_file(&file).expect_err("unknown key");
    assert!(format!("{err:#}").contains("actor_rate"), "{err:#}");
    let _ = std::fs::remove_file(&file);
    let err = FinetuneSettings::default().into_run().expect_err("no ckpt");
    assert!(format!("{err:#}").contains("--ckpt"), "{err:#}");
    // Values are checked by the trainer's own validation.
    let mut s = FinetuneSettings {
        ckpt: Some("c".into()),
        method: Some(Method::Sdppo),
        out: Some("o".into()),
        ..Default::default()
    };
    s.clip_scale = 0.0;
    let err = s.clone().into_run().expect_err("clip");
    assert!(format!("{err:#}").contains("clip_scale"), "{err:#}");
    (s.clip_scale, s.psi_max) = (1.0, 1.5);
    let err = s.clone().into_run().expect_err("psi");
    assert!(format!("{err:#}").contains("psi_max"), "{err:#}");
    (s.psi_max, s.bc_coef) = (0.2, Some(0.5));
    let err = s.clone().into_run().expect_err("bc without demos");
    assert!(format!("{err:#}").contains("--demos"), "{err:#}");
    s.bc_coef = None;
    s.clone()
        .into_run()
        .expect("valid again: no BC term without demonstrations");
    // Counts that used to be accepted silently (iterations 0, episode length 0,
    // validation with 0 episodes ran 1) or to abort the process (100,000 envs).
    let refused = |edit: fn(&mut FinetuneSettings), want: &str| {
        let mut t = s.clone();
        edit(&mut t);
        let err = t.into_run().expect_err(want);
        assert!(format!("{err:#}").contains(want), "{err:#}");
    };
    refused(|t| t.envs = 100_000, "--envs must be between");
    refused(|t| t.envs = 0, "--envs must be between");
    refused(|t| t.iterations = 0, "--iterations");
    refused(|t| t.max_episode_steps = Some(0), "--max-episode-steps");
    refused(|t| t.min_std = 0.0, "min_std must be in (0, 1]");
    refused(|t| t.min_std = 1.5, "min_std must be in (0, 1]");
    refused(|t| t.target_kl = Some(f32::NAN), "target_kl");
    refused(|t| t.target_kl = Some(-1e-3), "target_kl");
    refused(|t| t.gae_lambda = 1.5, "lambda (GAE) must be in [0, 1]");
    refused(|t| t.gamma = f32::NAN, "gamma must be in (0, 1]");
    refused(
        |t| (t.eval_every, t.eval_episodes) = (4, 0),
        "--eval-episodes",
    );
}

/// Every file in configs/ parses with the parser of the command it is for, so a stale
/// key fails here: pretraining files (`[net]`/`[train]` tables), the PPO baselines'
/// (`ppo*.toml`, `gppo*.toml`) and fine-tuning (all others).
#[test]
fn every_committed_config_parses() {
    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Pretrain {
        net: Option<train::sdp::SdpConfig>,
        train: Option<train::pretrain::PretrainConfig>,
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir).expect("configs/") {
        let path = entry.expect("entry").path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("")
            .to_owned();
        let text = std::fs::read_to_string(&path).expect("read");
        let tables = text.lines().any(|l| l.starts_with('['));
        let parsed = if tables {
            toml::from_str::<Pretrain>(&text)
                .map(|_| ())
                .map_err(anyhow::Error::from)
        } else if name.starts_with("ppo") || name.starts_with("gppo") {
            crate::baseline_cmd::PpoSettings::from_file(&path).map(|_| ())
        } else {
            // Values checked as a run would (the per-task paths come from flags).
            FinetuneSettings::from_file(&path).and_then(|s| {
                FinetuneSettings {
                    demos: Some("data/task.demos".into()),
                    ..s
                }
                .check()
            })
        };
        if let Err(e) = parsed {
            panic!("{name}: {e:#}");
        }
        seen += 1;
    }
    assert!(seen >= 6, "only {seen} configs found in {}", dir.display());
}

/// The committed run configs give the settings of the equivalent flag lists (the ablation's
/// and, for the PPO baselines, the list scripts/baselines.sh passed before its configs).
#[test]
fn the_committed_run_configs_match_the_scripts_former_flag_lists() {
    let configs = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let paths = ["--ckpt", "c.ckpt", "--out", "o", "--demos", "data/t.demos"];
    let common: Vec<&str> = paths.iter().chain(&ABLATION_FLAGS).copied().collect();
    for (file, method, extra) in [
        ("ablation-sdppo.toml", "sdppo", &["--min-std", "0.03"][..]),
        (
            "ablation-l-sdppo.toml",
            "l-sdppo",
            &[
                "--sdli-adapt-epochs",
                "20",
                "--psi-warmup",
                "0",
                "--min-std",
                "0.03",
            ][..],
        ),
        ("dppo.toml", "dppo", &["--min-std", "0.03"][..]),
    ] {
        let mut old = common.clone();
        old.extend(["--method", method]);
        old.extend(extra);
        let cfg = configs.join(file).display().to_string();
        let mut new = vec!["--config", cfg.as_str()];
        new.extend(paths);
        let a = FinetuneSettings::of_args(&parse(&old)).expect("old flags");
        let b = FinetuneSettings::of_args(&parse(&new)).expect("config");
        assert_eq!(a, b, "{file}");
    }
    let ppo = |flags: &[&str]| -> crate::baseline_cmd::PpoSettings {
        let argv = ["lsdppo", "baseline"].iter().chain(flags);
        match Cli::try_parse_from(argv).expect("parses").command {
            Some(Command::Baseline(
                crate::baseline_cmd::BaselineCommand::Ppo(a)
                | crate::baseline_cmd::BaselineCommand::Gppo(a),
            )) => crate::baseline_cmd::PpoSettings::of_args(&a).expect("settings"),
            other => panic!("not ppo: {other:?}"),
        }
    };
    let run = [
        "--out",
        "o",
        "--iterations",
        "400",
        "--envs",
        "16",
        "--max-minutes",
        "20",
    ];
    for (sub, file, own) in [
        ("ppo", "ppo.toml", &["--task", "cap"][..]),
        (
            "gppo",
            "gppo.toml",
            &[
                "--gbc",
                "g.ckpt",
                "--critic-warmup",
                "2",
                "--actor-lr",
                "3e-5",
            ][..],
        ),
    ] {
        let mut old = vec![sub];
        old.extend(own);
        old.extend(run);
        let cfg = configs.join(file).display().to_string();
        let mut new = vec![sub, "--config", cfg.as_str(), "--out", "o"];
        new.extend(own.iter().take(2));
        assert_eq!(ppo(&old), ppo(&new), "{file}");
    }
}
