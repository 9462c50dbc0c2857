//! Crash safety of the long runs, with the real binary: `pretrain` and `finetune` are
//! killed with SIGKILL at seeded random moments, the artifacts left in place are checked
//! (every state file that exists reads back whole: no truncated file in place of a good
//! one), the run is resumed with `--resume`, and its final artifacts must be byte-identical
//! to an uninterrupted run's. Timings are the only thing allowed to differ (metrics lines
//! are compared without their throughput fields).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

const BIN: &str = env!("CARGO_BIN_EXE_lsdppo");

fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("lsdppo-crash-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch");
    d
}

fn run_ok<S: AsRef<std::ffi::OsStr> + std::fmt::Debug>(args: &[S]) {
    let out = Command::new(BIN).args(args).output().expect("spawn");
    assert!(
        out.status.success(),
        "lsdppo {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs `args` uninterrupted and returns how long it took.
fn timed(args: &[String]) -> Duration {
    let t = Instant::now();
    run_ok(args);
    t.elapsed()
}

/// Starts `args`, kills it after `after`, and waits for it.
fn killed(args: &[String], after: Duration) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn");
    std::thread::sleep(after);
    let _ = child.kill(); // SIGKILL; it may have finished already
    let _ = child.wait();
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Metrics lines without their wall-clock fields.
fn metrics(p: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).expect("metrics line");
            if let Some(o) = v.as_object_mut() {
                o.retain(|k, _| !(k.ends_with("_s") || k.contains("per_s") || k.ends_with("_ms")));
            }
            v
        })
        .collect()
}

const TINY: &str = r#"
[net]
obs_dim = 23
action_dim = 7
horizon = 4
k_steps = 4
k_finetune = 2
hidden = 16
blocks = 1
snn_t = 2
time_dim = 8
time_hidden = 8
time_out = 8
cond_hidden = 16
cond_out = 8
lif_beta = 0.9
lif_threshold = 1.0
surrogate = 4.0
ln_eps = 1e-5

[train]
epochs = 30
batch = 32
lr = 1e-3
lr_min = 1e-4
warmup_epochs = 2
ema_start_epoch = 5
checkpoint_every = 1
"#;

#[test]
fn killed_runs_resume_to_the_bytes_of_an_uninterrupted_run() {
    let dir = scratch();
    let d = |p: &str| dir.join(p).display().to_string();
    run_ok(&[
        "demos",
        "--task",
        "hatch",
        "--episodes",
        "2",
        "--seed",
        "0",
        "--out",
        &d("hatch.demos"),
    ]);
    std::fs::write(dir.join("tiny.toml"), TINY).expect("config");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);

    // Pretraining.
    let pre = |out: &str| {
        vec![
            "pretrain".to_owned(),
            "--demos".into(),
            d("hatch.demos"),
            "--out".into(),
            d(out),
        ]
    };
    let with = |mut v: Vec<String>, more: &[&str]| {
        v.extend(more.iter().map(|s| (*s).to_owned()));
        v
    };
    let reference = with(pre("pre-ref"), &["--config", &d("tiny.toml")]);
    let t_pre = timed(&reference);
    let want = bytes(&dir.join("pre-ref/pretrain.ckpt"));
    for k in 0..5 {
        let out = format!("pre-{k}");
        let at = t_pre.mul_f64(rng.random_range(0.1..0.9));
        killed(&with(pre(&out), &["--config", &d("tiny.toml")]), at);
        let ckpt = dir.join(&out).join("pretrain.ckpt");
        if ckpt.exists() {
            train::pretrain::Checkpoint::load(&ckpt)
                .expect("a checkpoint left by a kill reads back whole");
            run_ok(&with(pre(&out), &["--resume"]));
        } else {
            run_ok(&with(pre(&out), &["--config", &d("tiny.toml")]));
        }
        assert!(
            bytes(&ckpt) == want,
            "pretrain killed at {at:?}: resumed checkpoint differs"
        );
        assert_eq!(
            metrics(&dir.join(&out).join("metrics.jsonl")),
            metrics(&dir.join("pre-ref/metrics.jsonl")),
            "pretrain killed at {at:?}"
        );
    }

    // Fine-tuning from the reference checkpoint.
    let ckpt = d("pre-ref/pretrain.ckpt");
    let ft = |out: &str| -> Vec<String> {
        let mut v: Vec<String> = [
            "finetune",
            "--ckpt",
            &ckpt,
            "--method",
            "sdppo",
            "--out",
            &d(out),
        ]
        .map(str::to_owned)
        .to_vec();
        let rest = "--iterations 6 --envs 2 --max-episode-steps 12 --minibatch 32 --update-epochs 2 \
                    --critic-warmup 0 --train-scope all --seed 5";
        v.extend(rest.split_whitespace().map(str::to_owned));
        v
    };
    let t_ft = timed(&ft("ft-ref"));
    let want_blob = bytes(&dir.join("ft-ref/finetuned.sdp"));
    let want_state = bytes(&dir.join("ft-ref/finetune.state"));
    for k in 0..5 {
        let out = format!("ft-{k}");
        let at = t_ft.mul_f64(rng.random_range(0.1..0.9));
        killed(&ft(&out), at);
        let state = dir.join(&out).join("finetune.state");
        let mut again = ft(&out);
        if state.exists() {
            train::dppo::Finetuner::load(&state).expect("a state left by a kill reads back whole");
            again.push("--resume".to_owned());
        } else {
            let _ = std::fs::remove_dir_all(dir.join(&out));
        }
        run_ok(&again);
        assert!(
            bytes(&state) == want_state,
            "finetune killed at {at:?}: state differs"
        );
        assert!(
            bytes(&dir.join(&out).join("finetuned.sdp")) == want_blob,
            "finetune killed at {at:?}: blob differs"
        );
        assert_eq!(
            metrics(&dir.join(&out).join("metrics.jsonl")),
            metrics(&dir.join("ft-ref/metrics.jsonl")),
            "finetune killed at {at:?}"
        );
    }

    // The PPO baselines (their state, metrics and the evaluation they end with): kill,
    // `--resume` from the state if one was left, compare with the uninterrupted run.
    let ppo_like = |name: &str,
                    args: &dyn Fn(&str) -> Vec<String>,
                    kills: usize,
                    rng: &mut rand_chacha::ChaCha8Rng| {
        let reference = format!("{name}-ref");
        let t = timed(&args(&reference));
        let files = ["ppo.state", "eval.json"];
        let want: Vec<Vec<u8>> = files
            .iter()
            .map(|f| bytes(&dir.join(&reference).join(f)))
            .collect();
        for k in 0..kills {
            let out = format!("{name}-{k}");
            let at = t.mul_f64(rng.random_range(0.1..0.9));
            killed(&args(&out), at);
            let mut again = args(&out);
            if dir.join(&out).join("ppo.state").exists() {
                again.push("--resume".to_owned());
            } else {
                let _ = std::fs::remove_dir_all(dir.join(&out));
            }
            run_ok(&again);
            for (f, w) in files.iter().zip(&want) {
                assert!(
                    bytes(&dir.join(&out).join(f)) == *w,
                    "{name} killed at {at:?}: {f} differs"
                );
            }
            assert_eq!(
                metrics(&dir.join(&out).join("metrics.jsonl")),
                metrics(&dir.join(&reference).join("metrics.jsonl")),
                "{name} killed at {at:?}"
            );
        }
    };
    let ppo_args = |kind: &str, extra: &[&str], out: &str| -> Vec<String> {
        let mut v: Vec<String> = ["baseline", kind, "--task", "hatch", "--out", &d(out)]
            .map(str::to_owned)
            .to_vec();
        v.extend(extra.iter().map(|s| (*s).to_owned()));
        v.extend(
            "--iterations 8 --envs 2 --seed 3 --episodes 2"
                .split_whitespace()
                .map(str::to_owned),
        );
        v
    };
    ppo_like("ppo", &|out| ppo_args("ppo", &[], out), 5, &mut rng);

    // GBC has no resume: a kill leaves no checkpoint or a whole one (atomic writes), and
    // training again gives the bytes of the uninterrupted run.
    let gbc = |out: &str| -> Vec<String> {
        let mut v: Vec<String> = [
            "baseline",
            "gbc",
            "--demos",
            &d("hatch.demos"),
            "--out",
            &d(out),
        ]
        .map(str::to_owned)
        .to_vec();
        v.extend(
            "--epochs 40 --seed 4 --episodes 2"
                .split_whitespace()
                .map(str::to_owned),
        );
        v
    };
    let t_gbc = timed(&gbc("gbc-ref"));
    let gbc_files = ["gbc.ckpt", "eval.json"];
    let want: Vec<Vec<u8>> = gbc_files
        .iter()
        .map(|f| bytes(&dir.join("gbc-ref").join(f)))
        .collect();
    for k in 0..3 {
        let out = format!("gbc-{k}");
        let at = t_gbc.mul_f64(rng.random_range(0.1..0.9));
        killed(&gbc(&out), at);
        let ck = dir.join(&out).join("gbc.ckpt");
        let mut again = gbc(&out);
        if ck.exists() {
            train::gbc::GbcCheckpoint::load(&ck)
                .expect("a GBC checkpoint left by a kill reads back whole");
            again.push("--force".to_owned());
        }
        run_ok(&again);
        for (f, w) in gbc_files.iter().zip(&want) {
            assert!(
                bytes(&dir.join(&out).join(f)) == *w,
                "gbc killed at {at:?}: {f} differs"
            );
        }
    }

    // Gaussian PPO from the GBC checkpoint.
    let gbc_ckpt = d("gbc-ref/gbc.ckpt");
    ppo_like(
        "gppo",
        &|out| ppo_args("gppo", &["--gbc", &gbc_ckpt], out),
        3,
        &mut rng,
    );
    let _ = std::fs::remove_dir_all(&dir);
}
