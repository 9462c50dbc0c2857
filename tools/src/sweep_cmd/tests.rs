//! Tests of `lsdppo sweep`: the Pareto flags on handcrafted sets, the JSON and folder of a
//! small sweep, resuming without evaluating, thread-count independence, and the errors.

use super::*;

/// A fresh scratch folder.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lsdppo-sweep-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    dir
}

/// A tiny hatch model with seeded weights (SDLI or not, f32 weights or not), saved as `name`.
fn tiny_model(dir: &Path, name: &str, sdli: bool, with_f32: bool, obs_dim: Option<u16>) -> PathBuf {
    let env = sim::Env::new("hatch", sim::Params::default()).expect("env");
    let od = obs_dim.unwrap_or(env.spec().obs_dim as u16);
    let mut s = infer_core::ModelSpec::cpu_default(od, env.spec().action_dim as u16);
    (
        s.hidden,
        s.cond_hidden,
        s.time_hidden,
        s.k_steps,
        s.k_finetune,
    ) = (16, 16, 16, 4, 2);
    s.task = 0;
    s.sdli = sdli.then_some(infer_core::SdliParams::PAPER);
    s.has_f32 = with_f32;
    let blob = train::energy::synthetic_blob(&s, 11).expect("blob");
    let path = dir.join(name);
    std::fs::write(&path, blob).expect("write");
    path
}

fn args(dir: &Path, models: Vec<PathBuf>) -> SweepArgs {
    SweepArgs {
        task: "hatch".into(),
        models,
        weight_bits: Some("8,16".into()),
        psi: Some("0,0.2".into()),
        episodes: 2,
        seed: 3,
        max_episode_steps: Some(8),
        out: dir.join("out"),
        threads: None,
        json: true,
    }
}

/// Equal points are both on the front; equal success at higher energy, or lower success
/// at equal energy, is dominated; a point better in one and worse in the other is not.
#[test]
fn pareto_flags_on_a_handcrafted_set() {
    let pts = [
        (0.5, 10.0), // front: cheapest
        (0.9, 20.0), // front: best
        (0.9, 25.0), // dominated by (0.9, 20): same success, more energy
        (0.4, 10.0), // dominated by (0.5, 10): same energy, less success
        (0.7, 15.0), // front: between the two
        (0.7, 15.0), // front: its twin does not strictly dominate it
        (0.6, 30.0), // dominated by several
        (f64::NAN, 1.0),
    ];
    assert_eq!(
        pareto_flags(&pts),
        [true, true, false, false, true, true, false, false]
    );
    // A wrong direction of either axis (success lower-is-better or energy higher-is-
    // better) would flip these.
    assert_eq!(pareto_flags(&[(1.0, 1.0), (0.0, 2.0)]), [true, false]);
    assert_eq!(pareto_flags(&[(0.0, 1.0), (1.0, 2.0)]), [true, true]);
}

#[test]
fn lists_are_parsed_strictly() {
    assert_eq!(parse_bits_list("8,16").unwrap(), [8, 16]);
    assert_eq!(parse_psi_list("0, 0.1,0.2").unwrap(), [0.0, 0.1, 0.2]);
    for (bad, want) in [
        ("8,,16", "is not 8, 16 or 32"),
        ("4", "is not 8, 16 or 32"),
        ("8,8", "twice"),
    ] {
        let e = parse_bits_list(bad).unwrap_err().to_string();
        assert!(e.contains(want), "{bad}: {e}");
    }
    for bad in ["1.5", "-0.1", "x", "0;0.1", "NaN"] {
        let e = parse_psi_list(bad).unwrap_err().to_string();
        assert!(e.contains("[0, 1]"), "{bad}: {e}");
    }
}

/// The JSON shape and folder of a small sweep (an SDLI model and a plain one: 4 + 2
/// points), a second run that evaluates nothing and writes the same bytes, and the same
/// summary on one thread.
#[test]
fn a_small_sweep_writes_its_folder_and_resumes_without_evaluating() {
    let dir = scratch("small");
    let a = tiny_model(&dir, "a.sdp", true, true, None);
    let b = tiny_model(&dir, "b.sdp", false, true, None);
    let args = args(&dir, vec![a, b]);
    let first = run(&args, false).expect("sweep");
    assert_eq!((first.evaluated, first.reused), (6, 0));
    assert_eq!(first.notes.len(), 1, "{:?}", first.notes);
    assert!(first.notes[0].contains("no SDLI"), "{:?}", first.notes);
    let s = &first.summary;
    assert_eq!(s["task"], "hatch");
    let points = s["points"].as_array().expect("points");
    assert_eq!(points.len(), 6);
    let presets: Vec<&str> = EnergyModel::PRESETS.iter().map(|p| p.name).collect();
    for p in points {
        for k in [
            "model",
            "weight_bits",
            "psi",
            "episodes",
            "success_rate",
            "success_ci95",
            "pareto",
        ] {
            assert!(p.get(k).is_some(), "{k} missing in {p}");
        }
        assert_eq!(p["episodes"], 2);
        assert_eq!(p["success_ci95"].as_array().map(Vec::len), Some(2));
        for per in ["energy_uj_per_chunk", "energy_uj_per_episode"] {
            for name in &presets {
                let e = p[per][*name].as_f64().expect("energy");
                assert!(e.is_finite() && e > 0.0, "{per} {name}: {e}");
            }
        }
    }
    let combos: Vec<(String, u64, Value)> = points
        .iter()
        .map(|p| {
            let m = p["model"]
                .as_str()
                .unwrap()
                .rsplit('/')
                .next()
                .unwrap()
                .to_string();
            (m, p["weight_bits"].as_u64().unwrap(), p["psi"].clone())
        })
        .collect();
    let want: Vec<(String, u64, Value)> = vec![
        ("a.sdp".into(), 8, json!(0.0)),
        ("a.sdp".into(), 8, json!(0.2)),
        ("a.sdp".into(), 16, json!(0.0)),
        ("a.sdp".into(), 16, json!(0.2)),
        ("b.sdp".into(), 8, Value::Null),
        ("b.sdp".into(), 16, Value::Null),
    ];
    assert_eq!(combos, want);
    // The flags are the front of (success, fp32_45nm energy per chunk).
    let pairs: Vec<(f64, f64)> = points
        .iter()
        .map(|p| {
            (
                p["success_rate"].as_f64().unwrap(),
                p["energy_uj_per_chunk"][DEFAULT_PRESET].as_f64().unwrap(),
            )
        })
        .collect();
    let flags: Vec<bool> = points.iter().map(|p| p["pareto"] == json!(true)).collect();
    assert_eq!(flags, pareto_flags(&pairs));
    assert!(flags.iter().any(|f| *f));
    // 8-bit weights are a different model from 16-bit ones: the counts may match but the
    // blobs differ, so the points are distinct files.
    let out = &args.out;
    let files = |d: &Path| {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(
        files(&out.join("points")),
        [
            "a-w16-psi0.2.json",
            "a-w16-psi0.json",
            "a-w8-psi0.2.json",
            "a-w8-psi0.json",
            "b-w16-psinone.json",
            "b-w8-psinone.json"
        ]
    );
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 7, "{csv}");
    let svg = std::fs::read_to_string(out.join("pareto_fp32_45nm_chunk.svg")).unwrap();
    assert!(report::plot::texts(&svg).contains(&"Pareto front"));
    assert!(out.join("pareto_fp32_45nm_episode.svg").exists());
    let snapshot = |d: &Path| -> Vec<(String, Vec<u8>)> {
        let mut v: Vec<(String, Vec<u8>)> = files(d)
            .into_iter()
            .filter(|n| n != "points")
            .map(|n| (n.clone(), std::fs::read(d.join(&n)).unwrap()))
            .collect();
        for n in files(&d.join("points")) {
            v.push((n.clone(), std::fs::read(d.join("points").join(n)).unwrap()));
        }
        v
    };
    let before = snapshot(out);
    let second = run(&args, false).expect("resume");
    assert_eq!((second.evaluated, second.reused), (0, 6));
    assert_eq!(
        snapshot(out),
        before,
        "a resumed sweep writes the same bytes"
    );
    // A point file removed (a killed sweep) is the only one evaluated again.
    std::fs::remove_file(out.join("points/a-w8-psi0.2.json")).unwrap();
    let third = run(&args, false).expect("resume one");
    assert_eq!((third.evaluated, third.reused), (1, 5));
    assert_eq!(snapshot(out), before, "the re-evaluated point is the same");
    // One thread gives the same summary.
    let one = SweepArgs {
        threads: Some(1),
        out: dir.join("one"),
        ..args.clone()
    };
    run(&one, false).expect("one thread");
    assert_eq!(
        std::fs::read(one.out.join("sweep.json")).unwrap(),
        std::fs::read(out.join("sweep.json")).unwrap()
    );
    // Another configuration in the same folder is refused, naming the setting.
    let other = SweepArgs {
        episodes: 3,
        ..args.clone()
    };
    let e = format!("{:#}", run(&other, false).unwrap_err());
    assert!(
        e.contains("different configuration") && e.contains("episodes"),
        "{e}"
    );
    let other = SweepArgs {
        models: vec![args.models[0].clone()],
        seed: 4,
        ..args.clone()
    };
    let e = format!("{:#}", run(&other, false).unwrap_err());
    assert!(
        e.contains("different configuration") && e.contains("seed"),
        "{e}"
    );
    // A changed model file is noticed by its hash.
    let mut bytes = std::fs::read(&args.models[1]).unwrap();
    let new = train::variant::blob_variant(&bytes, Some(8), None).unwrap();
    bytes.clear();
    std::fs::write(&args.models[1], new).unwrap();
    let e = format!("{:#}", run(&args, false).unwrap_err());
    assert!(
        e.contains("different configuration") && e.contains("model_hash"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn env_obs_dim() -> u16 {
    sim::Env::new("hatch", sim::Params::default())
        .unwrap()
        .spec()
        .obs_dim as u16
}

/// Every refusal names what is wrong.
#[test]
fn bad_inputs_are_refused_with_clear_errors() {
    let dir = scratch("errors");
    let good = tiny_model(&dir, "good.sdp", true, true, None);
    let flight = tiny_model(&dir, "flight.sdp", true, false, None);
    let other_task = tiny_model(&dir, "wide.sdp", false, true, Some(env_obs_dim() + 3));
    let corrupt = dir.join("corrupt.sdp");
    let mut bytes = std::fs::read(&good).unwrap();
    bytes[200] ^= 0xff;
    std::fs::write(&corrupt, bytes).unwrap();
    let base = args(&dir, vec![good.clone()]);
    let cases: Vec<(SweepArgs, &str)> = vec![
        (
            SweepArgs {
                task: "door".into(),
                ..base.clone()
            },
            "door",
        ),
        (
            SweepArgs {
                models: vec![dir.join("missing.sdp")],
                ..base.clone()
            },
            "missing.sdp",
        ),
        (
            SweepArgs {
                models: vec![corrupt],
                ..base.clone()
            },
            "corrupt.sdp",
        ),
        (
            SweepArgs {
                models: vec![other_task],
                ..base.clone()
            },
            "wide.sdp is for observations",
        ),
        (
            SweepArgs {
                models: vec![flight.clone()],
                ..base.clone()
            },
            "flight.sdp",
        ),
        (
            SweepArgs {
                weight_bits: Some("8;16".into()),
                ..base.clone()
            },
            "--weight-bits",
        ),
        (
            SweepArgs {
                psi: Some("0,1.5".into()),
                ..base.clone()
            },
            "[0, 1]",
        ),
        (
            SweepArgs {
                episodes: 0,
                ..base.clone()
            },
            "episodes must be at least 1",
        ),
        (
            SweepArgs {
                models: vec![good.clone(), good.clone()],
                ..base.clone()
            },
            "share the file stem",
        ),
    ];
    for (a, want) in cases {
        let e = format!("{:#}", run(&a, false).unwrap_err());
        assert!(e.contains(want), "want `{want}` in: {e}");
    }
    let e = format!(
        "{:#}",
        run(
            &SweepArgs {
                models: vec![flight.clone()],
                ..base.clone()
            },
            false
        )
        .unwrap_err()
    );
    assert!(e.contains("no f32 weights"), "{e}");
    // A flight blob at its own bits sweeps ψ (a header value).
    let ok = SweepArgs {
        models: vec![flight],
        weight_bits: None,
        psi: Some("0.1".into()),
        episodes: 1,
        max_episode_steps: Some(4),
        ..base
    };
    assert_eq!(run(&ok, false).expect("flight psi").evaluated, 1);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The people's table keeps its columns aligned whatever the model names' lengths, and the
/// CSV prints every number of a row at one precision (enough to tell the Pareto front's
/// neighbours apart).
#[test]
fn table_columns_align_and_csv_keeps_six_decimals() {
    let point = |model: &str, e: f64, pareto: bool| {
        json!({"model": model, "weight_bits": 8, "psi": 0.1, "episodes": 20,
               "success_rate": 0.95, "success_ci95": [0.8388748398148705, 0.99],
               "energy_uj_per_chunk": {DEFAULT_PRESET: e},
               "energy_uj_per_episode": {DEFAULT_PRESET: e * 75.0}, "pareto": pareto})
    };
    let long = "runs/a-rather-long-folder-name/finetuned-with-sdli.sdp";
    let summary = json!({"points": [point("m.sdp", 6.48742, true), point(long, 6.48743, false)]});
    let t = table(&summary);
    let widths: Vec<usize> = t.lines().map(|l| l.chars().count()).collect();
    assert_eq!(widths.len(), 3, "{t}");
    assert!(widths.iter().all(|&w| w == widths[0]), "ragged table:\n{t}");
    assert!(t.lines().nth(2).unwrap().starts_with(long), "{t}");
    let c = csv(summary["points"].as_array().unwrap());
    let row = c.lines().nth(1).unwrap();
    assert!(row.contains(",0.950000,0.838875,0.990000,"), "{row}");
    assert!(row.contains(",6.487420,"), "{row}");
    assert!(c.lines().nth(2).unwrap().contains(",6.487430,"), "{c}");
}
