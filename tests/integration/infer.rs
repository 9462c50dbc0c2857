//! infer-core through the `lsdppo energy` code path: counted MACs against the E_ANN
//! formula, JSON shape, blob files, and clear errors for bad files.

use infer_core::{EnergyModel, ModelKind};
use tools::infer_cmds::{EnergyArgs, Kind, ModelSource, Path, Preset, energy_report, preset_spec};
use train::energy::synthetic_blob;

fn args(random: Option<Preset>, kind: Kind) -> EnergyArgs {
    EnergyArgs {
        source: ModelSource {
            model: None,
            random,
            obs_dim: 23,
            kind,
        },
        seed: 5,
        path: Path::Fixed,
        json: true,
        budget_uj: None,
        preset: "fp32_45nm".into(),
        budget_acs: None,
        budget_macs: None,
    }
}

#[test]
fn ann_macs_equal_the_papers_formula() {
    // Paper accounting, E_ANN = K · Σ_l MACs_l · E_MAC: every dense layer runs once per
    // denoising step.
    let spec = preset_spec(Preset::Cpu, Kind::Ann, 23);
    let full = |l: usize| (spec.layer(l).fan_in * spec.layer(l).fan_out) as u64;
    let per_step: u64 = (0..spec.layer_count()).map(full).sum();
    let k = u64::from(spec.k_steps);
    let report = energy_report(&args(Some(Preset::Cpu), Kind::Ann)).expect("energy");
    let paper = &report.json["paper_accounting"];
    let paper_macs = paper["macs"].as_u64().expect("paper macs");
    assert_eq!(paper_macs, k * per_step);
    assert_eq!(paper["acs"].as_u64(), Some(0));
    let fp32 = paper["energy_uj"]["fp32_45nm"].as_f64().expect("fp32");
    assert!((fp32 - EnergyModel::FP32_45NM.energy_uj(paper_macs, 0)).abs() < 1e-9);
    // Executed: the condition MLP and the e_s columns of the first body layer run once
    // per chunk instead of K times.
    let once = full(2) + full(3) + u64::from(spec.cond_out) * u64::from(spec.hidden);
    let macs = report.json["macs"].as_u64().expect("macs");
    assert_eq!(macs, k * per_step - (k - 1) * once);
    assert_eq!(report.json["acs"].as_u64(), Some(0));
    let fp32 = report.json["energy_uj"]["fp32_45nm"]
        .as_f64()
        .expect("fp32");
    assert!((fp32 - EnergyModel::FP32_45NM.energy_uj(macs, 0)).abs() < 1e-9);
}

#[test]
fn snn_report_shape_and_totals() {
    let report = energy_report(&args(Some(Preset::Cpu), Kind::Snn)).expect("energy");
    let j = &report.json;
    for key in [
        "kind",
        "obs_dim",
        "k_steps",
        "macs",
        "acs",
        "energy_uj",
        "ann_equivalent_energy_uj",
        "layers",
    ] {
        assert!(j.get(key).is_some(), "missing {key}");
    }
    assert_eq!(j["kind"], "snn");
    let paper = &j["paper_accounting"];
    for key in ["macs", "acs", "energy_uj", "ann_equivalent_energy_uj"] {
        assert!(paper.get(key).is_some(), "missing paper_accounting.{key}");
    }
    // The paper accounting runs every dense layer at every step; the block ACs are the
    // same, the decoder's ACs are priced as MACs there.
    let (macs, acs) = (j["macs"].as_u64(), j["acs"].as_u64());
    assert!(paper["macs"].as_u64() > macs && macs > Some(0));
    assert!(paper["acs"].as_u64() < acs && paper["acs"].as_u64() > Some(0));
    let layers = j["layers"].as_array().expect("layers");
    let sum = |k: &str| {
        layers
            .iter()
            .map(|l| l[k].as_u64().unwrap_or(0))
            .sum::<u64>()
    };
    assert_eq!(sum("macs"), j["macs"].as_u64().unwrap_or(0));
    assert_eq!(sum("acs"), j["acs"].as_u64().unwrap_or(0));
    assert!(sum("acs") > 0, "blocks were driven by spikes");
    for l in layers.iter().filter(|l| l["synaptic"] == true) {
        assert_eq!(
            l["acs"].as_u64(),
            Some(l["spikes_in"].as_u64().unwrap_or(0) * l["fan_out"].as_u64().unwrap_or(0))
        );
    }
    assert!(report.text.contains("block1.fc2"));
}

#[test]
fn a_blob_file_counts_like_the_same_synthetic_model() {
    let dir = std::env::temp_dir().join(format!("lsdppo-energy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("m.sdp");
    let spec = preset_spec(Preset::Cpu, Kind::Snn, 23);
    assert_eq!(spec.kind, ModelKind::Snn);
    std::fs::write(&path, synthetic_blob(&spec, 5).expect("blob")).expect("write");
    let from_file = energy_report(&EnergyArgs {
        source: ModelSource {
            model: Some(path.clone()),
            random: None,
            obs_dim: 23,
            kind: Kind::Snn,
        },
        ..args(None, Kind::Snn)
    })
    .expect("file");
    let synthetic = energy_report(&args(Some(Preset::Cpu), Kind::Snn)).expect("random");
    assert_eq!(from_file.json, synthetic.json);
    // A corrupted file is rejected with its name in the message.
    let mut bytes = std::fs::read(&path).expect("read");
    bytes[300] ^= 0x40;
    std::fs::write(&path, &bytes).expect("write");
    let err = energy_report(&EnergyArgs {
        source: ModelSource {
            model: Some(path.clone()),
            random: None,
            obs_dim: 23,
            kind: Kind::Snn,
        },
        ..args(None, Kind::Snn)
    })
    .expect_err("corrupt blob");
    let msg = format!("{err:#}");
    assert!(msg.contains("m.sdp") && msg.contains("checksum"), "{msg}");
    let _ = std::fs::remove_dir_all(&dir);
}
