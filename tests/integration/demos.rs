//! Demonstration data across crates: a dataset recorded from the simulator, exported to
//! DPPO's npz layout by `expert::npz`, checked with Python's numpy when it is installed.

use std::path::Path;
use std::process::Command;

use sim::record::Episode;
use sim::{Dataset, Env, Params};

/// Three short hatch episodes driven by a fixed action pattern.
fn small_dataset() -> Dataset {
    let mut env = Env::new("hatch", Params::default()).expect("hatch");
    let episodes = (0..3u64)
        .map(|seed| {
            let obs = env.reset(seed);
            let mut ep = Episode::start(&env, &obs);
            for t in 0..(4 + seed as usize) {
                let a = [0.3 * (t as f32).sin(), 0.1, -0.2, 0.0, 0.05, 0.0, -1.0];
                let step = env.step(&a).expect("step");
                ep.push(&a, &step);
            }
            ep
        })
        .collect();
    Dataset::new(env.spec().clone(), episodes).expect("dataset")
}

fn python_with_numpy() -> bool {
    Command::new("python3")
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

#[test]
fn dppo_npz_export_has_the_layout_dppo_reads() {
    let data = small_dataset();
    let dir = std::env::temp_dir().join(format!("lsdppo-npz-{}", std::process::id()));
    let (train, norm) = expert::npz::export_dppo(&data, &dir).expect("export");
    assert!(train.ends_with("train.npz") && norm.ends_with("normalization.npz"));
    assert!(std::fs::metadata(&train).expect("train.npz").len() > 0);
    if !python_with_numpy() {
        eprintln!(
            "SKIPPED numpy check: python3 with numpy is not installed (pip install numpy to run it)"
        );
        return;
    }
    let check = r#"
import sys, numpy as np
d = np.load(sys.argv[1]); n = np.load(sys.argv[2])
lens = d["traj_lengths"]; total = int(lens.sum())
assert list(lens) == [4, 5, 6], lens
assert d["states"].shape == (total, 23), d["states"].shape
assert d["actions"].shape == (total, 7)
assert d["rewards"].shape == (total,) and d["terminals"].dtype == np.bool_
assert int(d["terminals"].sum()) == 3 and bool(d["terminals"][3]) and not bool(d["terminals"][0])
for k in ("states", "actions"):
    assert d[k].min() >= -1.0 - 1e-5 and d[k].max() <= 1.0 + 1e-5, k
assert n["obs_min"].shape == (23,) and n["action_max"].shape == (7,)
# Undo the normalisation of the first action and compare with the recorded value 0.0 * sin(0) = 0.
a0 = (d["actions"][0] + 1) / 2 * (n["action_max"] - n["action_min"] + 1e-6) + n["action_min"]
assert abs(a0[0]) < 1e-5 and abs(a0[1] - 0.1) < 1e-5, a0
print("ok")
"#;
    let out = Command::new("python3")
        .args(["-c", check, path_str(&train), path_str(&norm)])
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "numpy check failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}
