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
        !path.with_extension("json.tmp").exists(),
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
