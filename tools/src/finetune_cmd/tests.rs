//! End-to-end test of `lsdppo finetune` on a tiny untrained hatch checkpoint: resume,
//! metrics trimming, validation, refusals, SDLI adaptation, the DPPO kind check.

use super::*;

fn args(
    ckpt: &std::path::Path,
    out: &std::path::Path,
    method: Method,
    iterations: u32,
) -> FinetuneArgs {
    FinetuneArgs {
        ckpt: Some(ckpt.to_owned()),
        method: Some(method),
        out: Some(out.to_owned()),
        iterations: Some(iterations),
        envs: Some(2),
        max_episode_steps: Some(8),
        update_epochs: Some(1),
        minibatch: Some(16),
        critic_warmup: Some(0),
        train_scope: Some(Scope::Decoder),
        eval_every: Some(1),
        eval_episodes: Some(1),
        ..Default::default()
    }
}

#[test]
fn finetune_resumes_keeps_metrics_consistent_and_refuses_mismatches() {
    let dir = std::env::temp_dir().join(format!("lsdppo-ftcmd-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    // A tiny untrained checkpoint of the hatch task.
    let data = crate::test_support::random_hatch_dataset(12);
    let spec = data.spec.clone();
    let mut net = train::sdp::SdpConfig::cpu_default(spec.obs_dim, spec.action_dim);
    (net.hidden, net.cond_hidden, net.k_steps, net.k_finetune) = (16, 16, 4, 2);
    let ck = Checkpoint::new("hatch", net, Default::default(), &data).expect("ckpt");
    let ckpt = dir.join("pretrain.ckpt");
    ck.save(&ckpt).expect("save");
    let out = dir.join("ft");
    finetune(&args(&ckpt, &out, Method::Sdppo, 1)).expect("first run");
    assert!(
        finetune(&args(&ckpt, &out, Method::Sdppo, 2)).is_err(),
        "no --resume"
    );
    // A line the state does not hold (as after a crash) is dropped on resume.
    let m = out.join("metrics.jsonl");
    let mut text = std::fs::read_to_string(&m).expect("metrics");
    text.push_str("{\"iteration\":7,\"success_rate\":0.0,\"avg_return\":0.0}\n");
    std::fs::write(&m, text).expect("write");
    let mut a = args(&ckpt, &out, Method::Sdppo, 2);
    (a.resume, a.keep_validated) = (true, true);
    finetune(&a).expect("resume");
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&m)
        .expect("metrics")
        .lines()
        .map(|l| serde_json::from_str(l).expect("json"))
        .collect();
    let its: Vec<u64> = lines
        .iter()
        .map(|v| v["iteration"].as_u64().expect("it"))
        .collect();
    assert_eq!(its, [1, 2]);
    // Validation at iterations 0, 1, 2; the best blob and the final blob exist.
    let val = std::fs::read_to_string(out.join("validation.jsonl")).expect("validation");
    assert_eq!(val.lines().count(), 3);
    assert!(out.join("best.sdp").exists() && out.join("finetuned.sdp").exists());
    // --keep-validated (given to the resumed run only) kept iteration 2's policy, which
    // is the final one, and nothing of the iterations validated without it.
    let kept = std::fs::read(out.join(validated_blob(2))).expect("val-002.sdp");
    assert_eq!(
        kept,
        std::fs::read(out.join("finetuned.sdp")).expect("final")
    );
    assert!(!out.join(validated_blob(0)).exists() && !out.join(validated_blob(1)).exists());
    // Resuming with another env count, method or std floor, or with an average the run
    // never kept, is refused with the reason.
    let refused = |edit: fn(&mut FinetuneArgs), want: &str| {
        let mut a = args(&ckpt, &out, Method::Sdppo, 3);
        a.resume = true;
        edit(&mut a);
        let err = finetune(&a).expect_err(want);
        assert!(format!("{err:#}").contains(want), "{err:#}");
    };
    refused(|a| a.envs = Some(3), "--envs 2");
    refused(|a| a.method = Some(Method::LSdppo), "sdppo");
    refused(|a| a.min_std = Some(0.05), "--min-std 0.03, not 0.05");
    refused(
        |a| a.gae_lambda = Some(0.5),
        "--gae-lambda 0.95, not 0.999 and 0.5",
    );
    refused(|a| a.actor_ema = Some(0.5), "started without --actor-ema");
    // SDLI adaptation: L-SDPPO only, with demonstrations; it logs every epoch and saves
    // the adapted state before the first iteration.
    let demos = dir.join("hatch.demos");
    data.write(&demos).expect("demos");
    let mut e = args(&ckpt, &dir.join("a"), Method::Sdppo, 0);
    (e.sdli_adapt_epochs, e.demos) = (Some(2), Some(demos.clone()));
    let err = finetune(&e).expect_err("sdppo");
    assert!(format!("{err:#}").contains("l-sdppo only"), "{err:#}");
    e.method = Some(Method::LSdppo);
    e.demos = None;
    let err = finetune(&e).expect_err("no demos");
    assert!(format!("{err:#}").contains("--demos"), "{err:#}");
    e.demos = Some(demos);
    finetune(&e).expect("adapt");
    let log = std::fs::read_to_string(dir.join("a/sdli_adapt.jsonl")).expect("log");
    assert_eq!(log.lines().count(), 2);
    assert!(dir.join("a/finetune.state").exists());
    // The running average of the actor: validated and exported beside the actor, resumed
    // only with its decay, caught up when the run stopped between the two state files.
    let ema = dir.join("ema");
    let mut g = args(&ckpt, &ema, Method::Sdppo, 1);
    g.actor_ema = Some(0.5);
    finetune(&g).expect("average");
    let avg1 = std::fs::read(ema.join("actor.avg")).expect("actor.avg");
    g.iterations = Some(2);
    g.resume = true;
    finetune(&g).expect("average resumed");
    let avg2 = std::fs::read(ema.join("actor.avg")).expect("actor.avg");
    let val = std::fs::read_to_string(ema.join("validation-ema.jsonl")).expect("val");
    assert_eq!(val.lines().count(), 3);
    // At iteration 0 the average is the actor: the same validation line.
    let actor_val = std::fs::read_to_string(ema.join("validation.jsonl")).expect("val");
    assert_eq!(val.lines().next(), actor_val.lines().next());
    assert!(ema.join("best-ema.sdp").exists());
    let (raw, avg) = (
        std::fs::read(ema.join("finetuned.sdp")).expect("final"),
        std::fs::read(ema.join("finetuned-ema.sdp")).expect("final average"),
    );
    assert_eq!(raw.len(), avg.len());
    assert_ne!(raw, avg, "the average of a moving actor is not the actor");
    std::fs::write(ema.join("actor.avg"), &avg1).expect("write");
    finetune(&g).expect("caught up");
    assert_eq!(
        std::fs::read(ema.join("actor.avg")).expect("actor.avg"),
        avg2
    );
    for (d, what) in [(None, "--actor-ema"), (Some(0.9), "decay 0.5")] {
        g.actor_ema = d;
        let err = finetune(&g).expect_err(what);
        assert!(format!("{err:#}").contains(what), "{err:#}");
    }
    g.actor_ema = Some(1.0);
    assert!(format!("{:#}", finetune(&g).expect_err("1")).contains("(0, 1)"));
    // DPPO needs an ANN checkpoint.
    let err = finetune(&args(&ckpt, &dir.join("d"), Method::Dppo, 1)).expect_err("kind");
    assert!(format!("{err:#}").contains("ANN"), "{err:#}");
    let _ = std::fs::remove_dir_all(&dir);
}
