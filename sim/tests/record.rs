//! Episode recording and dataset files: round trip, atomic write, and a loader that
//! rejects a wrong task, dims, version or checksum with a clear message.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::record::DATASET_VERSION;
use sim::{Dataset, Env, Episode, Params, SimError};

fn episode(task: &str, seed: u64, steps: usize) -> (Env, Episode) {
    let mut env = Env::new(task, Params::default()).unwrap();
    let obs = env.reset(seed);
    let mut ep = Episode::start(&env, &obs);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..steps {
        let a: Vec<f32> = (0..7).map(|_| rng.random_range(-1.0..=1.0)).collect();
        let s = env.step(&a).unwrap();
        ep.push(&a, &s);
    }
    (env, ep)
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("sim-record-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn dataset_round_trips_through_a_file() {
    let (env, a) = episode("hatch", 1, 20);
    let (_, b) = episode("hatch", 2, 15);
    assert_eq!(a.observations.len(), 21);
    assert_eq!(a.ee_poses.len(), 21);
    let d = Dataset::new(env.spec().clone(), vec![a, b]).unwrap();
    let n = &d.normalization;
    assert_eq!(n.obs_min.len(), env.spec().obs_dim);
    assert!(n.obs_min.iter().zip(&n.obs_max).all(|(lo, hi)| lo <= hi));
    let path = tmp("roundtrip.json");
    d.write(&path).unwrap();
    assert!(
        !sim::fsio::temp_path(&path).exists(),
        "temporary file left behind"
    );
    let back = Dataset::read(&path, Some(env.spec())).unwrap();
    assert_eq!(back, d);
}

#[test]
fn reader_rejects_wrong_task_dims_version_and_checksum() {
    let (env, a) = episode("panel", 3, 5);
    let d = Dataset::new(env.spec().clone(), vec![a]).unwrap();
    let path = tmp("reject.json");
    d.write(&path).unwrap();

    let hatch = Env::new("hatch", Params::default()).unwrap();
    let e = Dataset::read(&path, Some(hatch.spec())).unwrap_err();
    assert!(
        e.to_string().contains("task `panel`, expected `hatch`"),
        "{e}"
    );

    let mut other = env.spec().clone();
    other.obs_dim += 1;
    let e = Dataset::read(&path, Some(&other)).unwrap_err();
    assert!(e.to_string().contains("dims"), "{e}");

    let mut v = d.clone();
    v.version = DATASET_VERSION + 1;
    v.write(&path).unwrap();
    let e = Dataset::read(&path, None).unwrap_err();
    assert!(e.to_string().contains("version"), "{e}");

    // Flip one reward: the stored checksum no longer matches.
    let mut c = d.clone();
    c.episodes[0].rewards[0] += 0.25;
    c.write(&path).unwrap();
    let e = Dataset::read(&path, None).unwrap_err();
    assert!(e.to_string().contains("checksum"), "{e}");

    std::fs::write(&path, b"{ not json").unwrap();
    let e = Dataset::read(&path, None).unwrap_err();
    assert!(matches!(e, SimError::BadDataset { .. }), "{e}");
}

#[test]
fn dataset_rejects_an_episode_of_another_task() {
    let (_, a) = episode("hatch", 1, 3);
    let panel = Env::new("panel", Params::default()).unwrap();
    let e = Dataset::new(panel.spec().clone(), vec![a]).unwrap_err();
    assert!(e.to_string().contains("task `hatch`"), "{e}");
}

/// A dataset with a valid checksum but contents no consumer can use is refused when read,
/// with the problem named (each of these files was accepted before and made `pretrain` or
/// `export-npz` panic or train on garbage).
#[test]
fn reader_rejects_sealed_but_inconsistent_datasets() {
    let (env, a) = episode("stow", 4, 6);
    let good = Dataset::new(env.spec().clone(), vec![a]).unwrap();
    let path = tmp("inconsistent.json");
    type Edit = fn(&mut Dataset);
    let cases: [(&str, Edit); 6] = [
        ("entries, the dimension is", |d| {
            d.normalization.obs_min.pop();
        }),
        ("entries, the dimension is", |d| {
            d.normalization.action_max.clear()
        }),
        ("min ≤ max", |d| {
            d.normalization.obs_min[2] = d.normalization.obs_max[2] + 1.0;
        }),
        ("no episodes", |d| d.episodes.clear()),
        ("dimensions must be positive", |d| d.spec.action_dim = 0),
        ("unknown task", |d| d.spec.name = "door".to_owned()),
    ];
    for (want, edit) in cases {
        let mut d = good.clone();
        edit(&mut d);
        d.seal().unwrap();
        d.write(&path).unwrap();
        let e = Dataset::read(&path, None).unwrap_err();
        assert!(e.to_string().contains(want), "{want}: {e}");
    }
}

/// A number beyond f32's range in the file (3.5e38) is refused by the reader, with the
/// position named, whatever other crates of a build enable in serde_json (sim asks for
/// `float_roundtrip` itself); it never reaches training as an infinite observation.
#[test]
fn reader_rejects_an_out_of_range_number() {
    let (env, a) = episode("hatch", 5, 4);
    let mut d = Dataset::new(env.spec().clone(), vec![a]).unwrap();
    d.generator = Some(sim::record::Generator {
        source: "test".into(),
        seed: 0,
        noise: 0.0,
        attempts: 1,
        successes: 1,
        retries: None,
        shard: None,
    });
    // Were it parsed as infinity, the reader would checksum it re-encoded as `null`.
    d.episodes[0].observations[1][0] = f32::INFINITY;
    d.seal().unwrap();
    let text = serde_json::to_string(&d).unwrap();
    assert_eq!(text.matches("null").count(), 1);
    let path = tmp("out-of-range.json");
    std::fs::write(&path, text.replace("null", "3.5e38")).unwrap();
    let e = Dataset::read(&path, None).unwrap_err();
    assert!(e.to_string().contains("number out of range"), "{e}");
}

#[test]
fn shard_ranges_cover_a_run_once_in_order() {
    use sim::record::ShardInfo;
    for episodes in [1usize, 7, 200, 1001] {
        for count in 1..=episodes.min(9) {
            let mut next = 0;
            for index in 0..count {
                let s = ShardInfo::parse(&format!("{index}/{count}"), episodes).expect("parse");
                let r = s.range();
                assert_eq!(r.start, next, "{index}/{count} of {episodes}");
                assert!(!r.is_empty(), "{index}/{count} of {episodes} is empty");
                next = r.end;
            }
            assert_eq!(next, episodes, "{count} shards of {episodes}");
        }
    }
    for bad in ["4/4", "1/0", "x/2", "1", "1/3/4", "-1/3"] {
        assert!(ShardInfo::parse(bad, 10).is_err(), "`{bad}` accepted");
    }
    assert!(
        ShardInfo::parse("0/11", 10).is_err(),
        "an empty shard accepted"
    );
}
