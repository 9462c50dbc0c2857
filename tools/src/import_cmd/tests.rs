//! `lsdppo import` as a command: the round trip with `lsdppo export` from a checkpoint of
//! each network kind, the overwrite rules, and an error that names the file and tensor.

use super::*;
use crate::train_cmds::{ExportArgs, export};
use train::pretrain::Checkpoint;
use train::sdp::SdpConfig;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("lsdppo-import-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("mkdir");
    dir
}

/// A tiny untrained hatch checkpoint of kind `ann` or SNN, exported with `weight_bits`
/// into `dir/m.sdp` and `dir/m.safetensors`.
fn exported(dir: &std::path::Path, ann: bool, weight_bits: u8) {
    let data = crate::test_support::random_hatch_dataset(8);
    let mut net = SdpConfig::cpu_default(data.spec.obs_dim, data.spec.action_dim);
    (net.hidden, net.cond_hidden, net.k_steps, net.k_finetune) = (16, 16, 4, 2);
    if ann {
        net = net.ann_of();
    }
    let ckpt = dir.join("pretrain.ckpt");
    Checkpoint::new("hatch", net, Default::default(), &data)
        .expect("ckpt")
        .save(&ckpt)
        .expect("save");
    export(&ExportArgs {
        ckpt,
        out: dir.join("m.sdp"),
        weight_bits,
        no_f32: false,
        force: false,
        json: false,
    })
    .expect("export");
}

fn args(dir: &std::path::Path, input: &str, out: &str) -> ImportArgs {
    ImportArgs {
        safetensors: dir.join(input),
        out: dir.join(out),
        weight_bits: None,
        no_f32: false,
        force: false,
        json: true,
    }
}

#[test]
fn import_of_an_export_gives_its_blob_byte_for_byte_for_both_kinds() {
    for (ann, bits) in [(false, 16), (false, 8), (true, 8)] {
        let dir = scratch(&format!("rt-{ann}-{bits}"));
        exported(&dir, ann, bits);
        import(&args(&dir, "m.safetensors", "back.sdp")).expect("import");
        let (want, got) = (
            std::fs::read(dir.join("m.sdp")).expect("exported blob"),
            std::fs::read(dir.join("back.sdp")).expect("imported blob"),
        );
        assert_eq!(got, want, "ann {ann} i{bits}: the imported blob differs");
        // And the imported network exports the same safetensors bytes.
        let st = std::fs::read(dir.join("m.safetensors")).expect("safetensors");
        let imp = train::import::read_safetensors(&st).expect("read");
        assert_eq!(imp.safetensors(imp.options).expect("re-export"), st);
        // --weight-bits and --no-f32 override the file's options.
        let mut a = args(&dir, "m.safetensors", "flight.sdp");
        (a.weight_bits, a.no_f32) = (Some(24 - bits), true);
        import(&a).expect("import with overrides");
        let flight = std::fs::read(dir.join("flight.sdp")).expect("blob");
        let model = infer_core::Model::from_bytes(&flight).expect("valid");
        assert_eq!(model.spec().weight_bits, 24 - bits);
        assert!(!model.spec().has_f32);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn import_refuses_to_overwrite_without_force_and_its_own_input() {
    let dir = scratch("force");
    exported(&dir, false, 16);
    let e = import(&args(&dir, "m.safetensors", "m.safetensors")).expect_err("over its input");
    assert!(e.to_string().contains("is the input file"), "{e}");
    let e = import(&args(&dir, "m.safetensors", "m.sdp")).expect_err("exists");
    assert!(e.to_string().contains("--force"), "{e}");
    let mut a = args(&dir, "m.safetensors", "m.sdp");
    a.force = true;
    import(&a).expect("replaced with --force");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_damaged_file_is_refused_naming_the_file_and_tensor_and_nothing_is_written() {
    let dir = scratch("damaged");
    exported(&dir, false, 16);
    let mut st = std::fs::read(dir.join("m.safetensors")).expect("safetensors");
    // Rename one tensor in the header (same length, so the header still parses).
    let name = b"\"decoder.bias\"";
    let at = st
        .windows(name.len())
        .position(|w| w == name)
        .expect("in the header");
    st[at + 9..at + 13].copy_from_slice(b"bogs");
    std::fs::write(dir.join("bad.safetensors"), &st).expect("write");
    let e = import(&args(&dir, "bad.safetensors", "bad.sdp")).expect_err("damaged");
    let msg = crate::cli::error_message(&e);
    assert!(
        msg.contains("bad.safetensors") && msg.contains("`decoder.bias` is missing"),
        "{msg}"
    );
    assert!(!dir.join("bad.sdp").exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}
