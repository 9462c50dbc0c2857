//! Import tests: the round trip through the exported safetensors file for both network
//! kinds, and one rejection per kind of damage, each naming what is wrong.

use std::collections::HashMap;

use super::*;
use crate::export::{blob, safetensors_bytes};
use crate::sdp::SdliConfig;

fn config(ann: bool) -> SdpConfig {
    let mut cfg = SdpConfig::cpu_default(9, 3);
    (cfg.hidden, cfg.cond_hidden, cfg.k_steps, cfg.k_finetune) = (16, 12, 4, 2);
    (cfg.time_dim, cfg.time_hidden, cfg.time_out, cfg.cond_out) = (8, 12, 8, 8);
    cfg.sdli = Some(SdliConfig::default());
    if ann { cfg.ann_of() } else { cfg }
}

fn network(ann: bool) -> (Sdp, ParamSet, Normalization) {
    let mut ps = ParamSet::new();
    let net = Sdp::new(config(ann), &mut ps, 3);
    for n in &net.norms {
        ps.tensors[n.gain] *= 1.5;
        ps.tensors[n.shift].add_scalar_mut(0.1);
    }
    let norm = Normalization {
        obs_min: (0..9).map(|i| -1.0 - 0.1 * i as f32).collect(),
        obs_max: (0..9).map(|i| 1.0 + 0.05 * i as f32).collect(),
        action_min: vec![-0.5, -1.0, 0.0],
        action_max: vec![0.5, 2.0, 1.0],
    };
    (net, ps, norm)
}

const OPTS: ExportOptions = ExportOptions {
    task: 2,
    weight_bits: 8,
    with_f32: true,
    std_floor: 2e-3,
};

#[test]
fn export_then_import_gives_the_same_blob_and_the_same_safetensors_for_both_kinds() {
    for ann in [false, true] {
        let (net, ps, norm) = network(ann);
        for opts in [OPTS, ExportOptions::default()] {
            let want_blob = blob(&net, &ps, &norm, opts).expect("blob");
            let st = safetensors_bytes(&net, &ps, &norm, opts).expect("safetensors");
            assert_eq!(
                st,
                safetensors_bytes(&net, &ps, &norm, opts).expect("again"),
                "an export is a function of its inputs"
            );
            let imp = read_safetensors(&st).expect("import");
            assert_eq!(imp.options, opts, "ann {ann}");
            assert_eq!(imp.net.config, net.config);
            assert_eq!(imp.norm, norm);
            assert_eq!(
                imp.blob(imp.options).expect("blob of the import"),
                want_blob,
                "ann {ann} {opts:?}: the blob differs"
            );
            assert_eq!(
                imp.safetensors(imp.options).expect("re-export"),
                st,
                "ann {ann} {opts:?}: the re-exported safetensors differs"
            );
        }
    }
}

#[test]
fn expected_tensors_are_the_networks_tensors_in_order() {
    for (ann, blocks) in [(false, 0), (false, 1), (false, 3), (true, 1), (true, 4)] {
        let mut cfg = config(ann);
        cfg.blocks = blocks;
        let mut ps = ParamSet::new();
        Sdp::new(cfg.clone(), &mut ps, 0);
        let want: Vec<(String, Vec<usize>)> = ps
            .names
            .iter()
            .zip(&ps.tensors)
            .map(|(n, t)| {
                let vector = n.ends_with(".bias") || n.ends_with(".norm.weight");
                let shape = if vector {
                    vec![t.nrows()]
                } else {
                    vec![t.nrows(), t.ncols()]
                };
                (n.clone(), shape)
            })
            .collect();
        assert_eq!(
            expected_tensors(&cfg).expect("layout"),
            want,
            "ann {ann} M {blocks}"
        );
    }
}

#[test]
fn a_one_dimensional_observation_keeps_its_weight_two_dimensional() {
    let mut cfg = config(false);
    cfg.obs_dim = 1;
    let mut ps = ParamSet::new();
    let net = Sdp::new(cfg, &mut ps, 1);
    let norm = Normalization {
        obs_min: vec![-1.0],
        obs_max: vec![1.0],
        action_min: vec![-1.0; 3],
        action_max: vec![1.0; 3],
    };
    let st = safetensors_bytes(&net, &ps, &norm, OPTS).expect("safetensors");
    let view = SafeTensors::deserialize(&st).expect("parse");
    assert_eq!(view.tensor("cond.fc1.weight").expect("w").shape(), &[12, 1]);
    let imp = read_safetensors(&st).expect("import");
    assert_eq!(imp.params.tensors, ps.tensors);
}

/// A file taken apart into editable tensors and metadata, and put back together.
struct Parts {
    tensors: Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
    meta: Option<HashMap<String, String>>,
}

impl Parts {
    fn of(bytes: &[u8]) -> Self {
        let st = SafeTensors::deserialize(bytes).expect("parse");
        let (_, header) = SafeTensors::read_metadata(bytes).expect("header");
        let mut tensors: Vec<_> = st
            .iter()
            .map(|(n, v)| {
                (
                    n.to_owned(),
                    v.dtype(),
                    v.shape().to_vec(),
                    v.data().to_vec(),
                )
            })
            .collect();
        tensors.sort_by(|a, b| a.0.cmp(&b.0));
        Self {
            tensors,
            meta: header.metadata().clone(),
        }
    }

    fn exported(ann: bool) -> Self {
        let (net, ps, norm) = network(ann);
        Self::of(&safetensors_bytes(&net, &ps, &norm, OPTS).expect("safetensors"))
    }

    fn bytes(&self) -> Vec<u8> {
        let views: Vec<_> = self
            .tensors
            .iter()
            .map(|(n, d, s, b)| {
                let v = safetensors::tensor::TensorView::new(*d, s.clone(), b).expect("view");
                (n.clone(), v)
            })
            .collect();
        safetensors::serialize(views, self.meta.clone()).expect("serialize")
    }

    fn tensor(&mut self, name: &str) -> &mut (String, Dtype, Vec<usize>, Vec<u8>) {
        self.tensors
            .iter_mut()
            .find(|t| t.0 == name)
            .expect("tensor present")
    }

    fn set_f32(&mut self, name: &str, index: usize, v: f32) {
        self.tensor(name).3[4 * index..4 * index + 4].copy_from_slice(&v.to_le_bytes());
    }

    fn meta(&mut self) -> &mut HashMap<String, String> {
        self.meta.as_mut().expect("metadata")
    }

    fn config(&mut self, edit: impl FnOnce(&mut serde_json::Value)) {
        let mut v: serde_json::Value =
            serde_json::from_str(&self.meta()["sdp_config"]).expect("json");
        edit(&mut v);
        self.meta().insert("sdp_config".into(), v.to_string());
    }

    /// The import error's message (the import must fail).
    fn error(&self) -> String {
        match read_safetensors(&self.bytes()) {
            Ok(_) => panic!("the damaged file was imported"),
            Err(e) => e.to_string(),
        }
    }
}

fn has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "`{p}` not in: {msg}");
    }
}

#[test]
fn the_reassembled_file_imports() {
    for ann in [false, true] {
        read_safetensors(&Parts::exported(ann).bytes()).expect("intact parts import");
    }
}

#[test]
fn a_wrong_shape_names_the_tensor_and_both_shapes() {
    let mut p = Parts::exported(false);
    let t = p.tensor("block0.fc1.weight");
    t.2 = vec![16, 15];
    t.3.truncate(16 * 15 * 4);
    has(
        &p.error(),
        &["block0.fc1.weight", "expected [16, 16]", "[16, 15]"],
    );
    let mut p = Parts::exported(true);
    p.tensor("body.fc2.weight").2 = vec![256, 1];
    has(
        &p.error(),
        &["body.fc2.weight", "expected [16, 16]", "[256, 1]"],
    );
}

#[test]
fn missing_and_unknown_tensors_are_named() {
    let mut p = Parts::exported(false);
    p.tensors.retain(|t| t.0 != "decoder.bias");
    has(&p.error(), &["tensor `decoder.bias` is missing"]);
    let mut p = Parts::exported(false);
    p.tensors.retain(|t| t.0 != "normalization.action_max");
    has(&p.error(), &["`normalization.action_max` is missing"]);
    let mut p = Parts::exported(false);
    p.tensors
        .push(("block7.fc1.weight".into(), Dtype::F32, vec![1], vec![0; 4]));
    has(&p.error(), &["`block7.fc1.weight` is not a tensor"]);
    // An SNN's tensors in a file whose config says ANN.
    let mut p = Parts::exported(false);
    p.config(|c| {
        c["kind"] = "ann".into();
        c["snn_t"] = 1.into();
        c["sdli"] = serde_json::Value::Null;
    });
    has(&p.error(), &["`body.fc1.weight` is missing"]);
}

#[test]
fn a_wrong_dtype_is_refused() {
    let mut p = Parts::exported(false);
    let t = p.tensor("time.fc1.bias");
    t.1 = Dtype::F64;
    t.3 = vec![0; 12 * 8];
    has(&p.error(), &["time.fc1.bias", "dtype F64", "expected F32"]);
}

#[test]
fn non_finite_and_out_of_range_values_are_refused() {
    let mut p = Parts::exported(false);
    p.set_f32("cond.fc1.weight", 5, f32::NAN);
    has(&p.error(), &["cond.fc1.weight", "non-finite", "index 5"]);
    let mut p = Parts::exported(false);
    p.set_f32("input_proj.norm.bias", 0, f32::NEG_INFINITY);
    has(&p.error(), &["input_proj.norm.bias", "non-finite"]);
    let mut p = Parts::exported(false);
    p.set_f32("decoder.weight", 7, 4e4);
    has(
        &p.error(),
        &["decoder.weight", "40000", "index 7", "±32767"],
    );
}

#[test]
fn bad_normalisation_ranges_are_refused() {
    let mut p = Parts::exported(false);
    p.set_f32("normalization.obs_min", 3, 5.0);
    has(
        &p.error(),
        &["observation dimension 3", "minimum 5 above maximum"],
    );
    let mut p = Parts::exported(false);
    p.set_f32("normalization.action_max", 1, f32::INFINITY);
    has(&p.error(), &["normalization.action_max", "non-finite"]);
    let mut p = Parts::exported(false);
    p.set_f32("normalization.obs_max", 0, 1e5);
    has(&p.error(), &["normalization.obs_max", "beyond"]);
    let mut p = Parts::exported(false);
    let t = p.tensor("normalization.action_min");
    t.2 = vec![2];
    t.3.truncate(8);
    has(
        &p.error(),
        &["normalization.action_min", "shape [2], expected [3]"],
    );
}

#[test]
fn missing_or_malformed_metadata_is_refused() {
    let mut p = Parts::exported(false);
    p.meta = None;
    has(&p.error(), &["metadata key `format` is missing"]);
    let mut p = Parts::exported(false);
    p.meta().remove("sdp_config");
    has(&p.error(), &["`sdp_config` is missing"]);
    let mut p = Parts::exported(false);
    p.meta().insert("format".into(), "np".into());
    has(&p.error(), &["`format` is `np`, expected `pt`"]);
    let mut p = Parts::exported(false);
    p.meta()
        .insert("sdp_config".into(), "{\"obs_dim\": 9".into());
    has(&p.error(), &["`sdp_config` is not a network config"]);
    let mut p = Parts::exported(false);
    p.config(|c| c["hidden_width"] = 3.into());
    has(&p.error(), &["unknown field `hidden_width`"]);
    // A config that disagrees with the tensors names the first tensor it changes.
    let mut p = Parts::exported(false);
    p.config(|c| c["hidden"] = 32.into());
    has(
        &p.error(),
        &["input_proj.weight", "expected [32, 28]", "[16, 28]"],
    );
    let mut p = Parts::exported(false);
    p.config(|c| c["blocks"] = 9.into());
    has(&p.error(), &["describes no valid network", "blocks"]);
}

#[test]
fn option_keys_default_when_missing_and_are_checked_when_present() {
    let mut p = Parts::exported(false);
    for (key, _) in OPTION_KEYS {
        p.meta().remove(key);
    }
    let imp = read_safetensors(&p.bytes()).expect("import without option keys");
    assert_eq!(imp.options, ExportOptions::default());
    for (key, value, expected) in [
        ("weight_bits", "12", "8, 16 or 32"),
        ("task", "door", "hatch, stow"),
        ("with_f32", "yes", "true or false"),
        ("std_floor", "NaN", "[0, 1]"),
        ("std_floor", "2", "[0, 1]"),
    ] {
        let mut p = Parts::exported(false);
        p.meta().insert(key.into(), value.into());
        has(&p.error(), &[&format!("`{key}` is `{value}`"), expected]);
    }
}

#[test]
fn bytes_that_are_no_safetensors_file_are_refused() {
    let good = Parts::exported(false).bytes();
    for bytes in [
        &good[..4],
        &good[..good.len() - 1],
        b"not a file at all".as_slice(),
    ] {
        match read_safetensors(bytes) {
            Err(crate::Error::Import(ImportError::Parse(_))) => {}
            other => panic!("{:?}", other.map(|_| ())),
        }
    }
}
