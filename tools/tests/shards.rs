//! Sharded demonstration generation: `lsdppo demos --shard I/N` slices joined by
//! `lsdppo merge-demos` equal the unsharded run byte for byte, and shards that do not form
//! one run are refused with a message that says why.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_lsdppo");

fn scratch() -> PathBuf {
    let d = std::env::temp_dir().join(format!("lsdppo-shards-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch");
    d
}

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("spawn")
}

fn run_ok(args: &[&str]) {
    let out = run(args);
    assert!(
        out.status.success(),
        "lsdppo {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn path(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// `demos` of 7 hatch episodes under `seed`, whole (`shard` None) or one slice.
fn demos(dir: &Path, seed: &str, shard: Option<&str>) -> PathBuf {
    let name = shard.map_or("whole".to_owned(), |s| s.replace('/', "of"));
    let out = dir.join(format!("{name}-{seed}.demos"));
    let mut args = vec![
        "demos",
        "--task",
        "hatch",
        "--episodes",
        "7",
        "--seed",
        seed,
        "--threads",
        "2",
        "--out",
        path(&out),
    ];
    if let Some(s) = shard {
        args.extend(["--shard", s]);
    }
    run_ok(&args);
    out
}

#[test]
fn merged_shards_equal_the_unsharded_run_byte_for_byte() {
    let dir = scratch();
    let whole = demos(&dir, "5", None);
    let shards: Vec<PathBuf> = ["2/3", "0/3", "1/3"]
        .iter()
        .map(|s| demos(&dir, "5", Some(s)))
        .collect();
    let merged = dir.join("merged.demos");
    let mut args = vec!["merge-demos"];
    args.extend(shards.iter().map(|p| path(p)));
    args.extend(["--out", path(&merged)]);
    run_ok(&args);
    let (a, b) = (
        std::fs::read(&whole).expect("whole"),
        std::fs::read(&merged).expect("merged"),
    );
    assert!(
        a == b,
        "merged shards differ from the unsharded run ({} vs {} bytes)",
        a.len(),
        b.len()
    );

    // A missing shard, a shard given twice, a shard of another seed and a whole run are
    // refused, and the existing output is left as it was.
    let other_seed = demos(&dir, "6", Some("1/3"));
    let cases: [(&[&Path], &str); 4] = [
        (
            &[&shards[0], &shards[1]],
            "2 parts given for a run split into 3 shards",
        ),
        (
            &[&shards[0], &shards[1], &shards[1]],
            "is missing (or another is given twice)",
        ),
        (
            &[&shards[0], &shards[1], &other_seed],
            "generated differently",
        ),
        (
            &[&shards[0], &shards[1], &whole],
            "is a whole run, not a shard",
        ),
    ];
    for (parts, why) in cases {
        let mut args = vec!["merge-demos"];
        args.extend(parts.iter().map(|p| path(p)));
        args.extend(["--out", path(&merged), "--force"]);
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(why),
            "{parts:?}: expected `{why}`, got:\n{err}"
        );
        assert_eq!(
            std::fs::read(&merged).expect("merged"),
            a,
            "a refused merge touched --out"
        );
    }
    for (shard, why) in [
        ("3/3", "0 ≤ I < N"),
        ("1/9", "leave some shard empty"),
        ("1-3", "expected I/N"),
    ] {
        let out = run(&[
            "demos",
            "--task",
            "hatch",
            "--episodes",
            "7",
            "--shard",
            shard,
            "--out",
            path(&dir.join("x")),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(why),
            "--shard {shard}: {err}"
        );
    }
    assert!(!dir.join("x").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
