//! End-to-end tests of `lsdppo baseline gbc|ppo|gppo` on tiny hatch runs, and the
//! resume of a PPO run that must not keep stale metrics lines.

use super::*;

/// `baseline gbc` arguments for a tiny run: mean actions, evaluation seed 1.
fn gbc_args(demos: PathBuf, out: PathBuf, epochs: usize, episodes: usize) -> GbcArgs {
    GbcArgs {
        demos: Some(demos),
        out,
        epochs,
        lr: 1e-3,
        seed: 0,
        episodes,
        eval_seed: 1,
        force: false,
        act: ActArg::Mean,
        eval_only: false,
        json: false,
    }
}

#[test]
fn gbc_trains_and_evaluates_end_to_end_on_a_tiny_dataset() {
    let dir = std::env::temp_dir().join(format!("lsdppo-gbc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    // Two random-action episodes of the hatch task stand in for demonstrations.
    let data = crate::test_support::random_hatch_dataset(40);
    let demos = dir.join("d.demos");
    data.write(&demos).expect("write");
    let mut args = gbc_args(demos, dir.join("gbc"), 3, 2);
    gbc(&args).expect("train and evaluate");
    let v: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(args.out.join("eval.json")).expect("eval.json"),
    )
    .expect("json");
    assert_eq!(v["episodes"], 2);
    assert!(v["ann_energy_uj_per_chunk"].is_null());
    let ck = GbcCheckpoint::load(&args.out.join("gbc.ckpt")).expect("checkpoint");
    // Counted energy = the MACs of one forward pass per chunk at 4.6 pJ.
    let e = v["energy_uj_per_chunk"].as_f64().expect("energy");
    let want = ck.net.macs(&ck.params) as f64 * 4.6e-6;
    assert!((e - want).abs() < 1e-9 * want.max(1.0), "{e} vs {want}");
    // The report reads it like any other method.
    let entry = crate::report_cmd::read_entry("hatch", "gbc", &args.out.join("eval.json"))
        .expect("report entry");
    assert!(entry.ec.is_some());
    assert!(
        gbc(&args).is_err(),
        "an existing checkpoint is not overwritten"
    );
    // Re-evaluating the checkpoint with sampled actions: same episodes and energy,
    // different chunks (the mean and a draw differ), the checkpoint untouched.
    let before = std::fs::read(args.out.join("gbc.ckpt")).expect("ckpt");
    (args.eval_only, args.act, args.demos) = (true, ActArg::Sample, None);
    gbc(&args).expect("eval only");
    let s: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(args.out.join("eval.json")).expect("eval.json"),
    )
    .expect("json");
    assert_eq!(s["episodes"], 2);
    assert_eq!(s["energy_uj_per_chunk"], v["energy_uj_per_chunk"]);
    assert_ne!(s["avg_return"], v["avg_return"], "sampled chunks differ");
    assert_eq!(
        before,
        std::fs::read(args.out.join("gbc.ckpt")).expect("ckpt")
    );
    let obs = vec![0.0; ck.net.obs_dim];
    assert_eq!(ck.act_sampled(&obs, 5), ck.act_sampled(&obs, 5), "seeded");
    assert_ne!(ck.act_sampled(&obs, 5), ck.act(&obs));
    let _ = std::fs::remove_dir_all(&dir);
}

/// `baseline ppo|gppo` arguments for a tiny run on hatch: 2 iterations of 2 envs, 2
/// evaluation episodes.
fn ppo_args(out: PathBuf, gbc: Option<PathBuf>) -> PpoArgs {
    PpoArgs {
        task: Some("hatch".into()),
        gbc,
        out: Some(out),
        iterations: Some(2),
        envs: Some(2),
        episodes: Some(2),
        ..Default::default()
    }
}

#[test]
fn a_resumed_ppo_run_drops_metrics_lines_its_state_does_not_hold() {
    let dir = std::env::temp_dir().join(format!("lsdppo-ppo-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut a = ppo_args(dir.clone(), None);
    (a.iterations, a.episodes) = (Some(1), Some(0));
    ppo(&a, false).expect("first run");
    // A line of an iteration the state does not hold, as after a crash between the
    // metrics line and the state save.
    let m = dir.join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&m).expect("metrics");
    text.push_str("{\"iteration\":7,\"success_rate\":0.0,\"avg_return\":0.0}\n");
    std::fs::write(&m, text).expect("write");
    (a.iterations, a.resume) = (Some(2), true);
    ppo(&a, false).expect("resume");
    let its: Vec<u64> = std::fs::read_to_string(&m)
        .expect("metrics")
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("json");
            v["iteration"].as_u64().expect("iteration")
        })
        .collect();
    assert_eq!(its, [1, 2], "no stale lines after a resume");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ppo_and_gppo_train_and_evaluate_end_to_end() {
    let dir = std::env::temp_dir().join(format!("lsdppo-ppo-cmd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    let data = crate::test_support::random_hatch_dataset(40);
    let demos = dir.join("d.demos");
    data.write(&demos).expect("write");
    let g = gbc_args(demos, dir.join("gbc"), 2, 0);
    gbc(&g).expect("gbc");
    let args = |out: &str, gbc: Option<PathBuf>| ppo_args(dir.join(out), gbc);
    let read = |p: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).expect("eval.json")).expect("json")
    };
    let p = args("ppo", None);
    ppo(&p, false).expect("ppo");
    // A GBC that is sure of itself: its log-std head sits at the clamp (std 0.007).
    let mut sure = GbcCheckpoint::load(&dir.join("gbc/gbc.ckpt")).expect("gbc");
    let (c, out_b) = (
        sure.net.chunk_len,
        sure.net.layers.last().expect("layers").b,
    );
    for r in c..2 * c {
        sure.params.tensors[out_b][(r, 0)] = -50.0;
    }
    sure.save(&dir.join("sure.ckpt")).expect("save");
    let gp = args("gppo", Some(dir.join("sure.ckpt")));
    let gp_out = gp.out.clone().expect("out");
    ppo(&gp, true).expect("gppo");
    // GPPO samples and scores with its std floored at GPPO_MIN_STD.
    let st = train::gauss_ppo::GaussPpo::load(&gp_out.join("ppo.state")).expect("state");
    let s = train::layers::Mat::from_fn(data.spec.obs_dim, 8, |i, j| ((i + 3 * j) as f32).sin());
    let floor = train::gauss_ppo::GPPO_MIN_STD.ln();
    let (_, own, _) = sure.net.forward(&sure.params, &s);
    assert!(own.max() < floor, "the GBC's own stds lie below the floor");
    let (_, ls, _) = st.net.forward(&st.params, &s);
    assert!(ls.iter().all(|&l| l >= floor - 1e-6), "min {}", ls.min());
    for (a, name) in [(&p, "ppo"), (&gp, "gppo")] {
        let a_out = a.out.clone().expect("out");
        let metrics = std::fs::read_to_string(a_out.join("metrics.jsonl")).expect("metrics");
        assert_eq!(metrics.lines().count(), 2, "{name}: one line per iteration");
        let v = read(&a_out.join("eval.json"));
        assert_eq!(v["episodes"], 2);
        let entry = crate::report_cmd::read_entry("hatch", name, &a_out.join("eval.json"))
            .expect("report entry");
        assert!(entry.ec.is_some(), "{name}: MACs priced");
    }
    // A second fresh run into the same folder is refused.
    assert!(ppo(&p, false).is_err());
    // Sampled re-evaluation of the saved state: same energy, other chunks.
    let p_out = p.out.clone().expect("out");
    let mean = read(&p_out.join("eval.json"));
    let mut e = args("ppo", None);
    (e.eval_only, e.act) = (true, Some(ActArg::Sample));
    ppo(&e, false).expect("eval only");
    let sampled = read(&p_out.join("eval.json"));
    assert_eq!(sampled["energy_uj_per_chunk"], mean["energy_uj_per_chunk"]);
    assert_ne!(sampled["avg_return"], mean["avg_return"]);
    let _ = std::fs::remove_dir_all(&dir);
}
