//! The four readers under test: how to build each one's valid seed artifact, how to
//! reseal a mutated copy so it passes the checksum (for safetensors, which has none, so
//! that its 8-byte header length is right again), mutations aimed at a format's structure
//! (safetensors: the header JSON), and what to do with what the reader accepts (every accepted artifact is used the way the workspace uses it, because a
//! reader that accepts an inconsistent file moves the panic to its first consumer).

use std::path::Path;

use infer_core::synthetic::SyntheticSource;
use infer_core::{
    ActError, ActOptions, I8F24, I16F16, Model, ModelSpec, NoiseMode, OpCounts, SdliParams,
    Workspace, blob_len, write_blob,
};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::Outcome;

/// An artifact reader under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// `infer_core::Model::from_bytes`, then `act` on the f32 and fixed paths (a blob with
    /// two-plane 32-bit weights).
    Blob,
    /// The same reader on an 8-bit blob (format 4: row multipliers instead of the
    /// residual plane).
    Blob8,
    /// `sim::Dataset::read`, then the training windows of the dataset.
    Dataset,
    /// `train::pretrain::Checkpoint::load`, then export of its EMA weights as a blob.
    Checkpoint,
    /// `train::import::read_safetensors` (what `lsdppo import` reads), then the blob of
    /// the imported network on both paths, and its re-export read back.
    Safetensors,
}

impl Target {
    /// Every target, in the order the command runs them.
    pub const ALL: [Target; 5] = [
        Target::Blob,
        Target::Blob8,
        Target::Dataset,
        Target::Checkpoint,
        Target::Safetensors,
    ];

    /// The name on the command line and in reproducer file names.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Blob => "blob",
            Self::Blob8 => "blob8",
            Self::Dataset => "dataset",
            Self::Checkpoint => "checkpoint",
            Self::Safetensors => "safetensors",
        }
    }

    /// The target of a command-line name.
    pub fn of_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Bytes at the start that header-aimed mutations edit.
    pub(crate) const fn header_len(self) -> usize {
        match self {
            Self::Blob | Self::Blob8 => infer_core::format::HEADER_LEN + 64,
            Self::Dataset => 400,
            Self::Checkpoint => 64,
            // The length field and the start of the header JSON (the whole header is
            // about 4 kB of metadata text and tensor entries).
            Self::Safetensors => 1024,
        }
    }

    /// A valid artifact of this kind, small enough that a case takes microseconds.
    pub fn seed_artifact(self) -> anyhow::Result<Vec<u8>> {
        Ok(match self {
            Self::Blob | Self::Blob8 => {
                let mut spec = tiny_spec();
                if self == Self::Blob8 {
                    spec.weight_bits = 8;
                }
                let mut b = vec![0u8; blob_len(&spec)?];
                write_blob(&spec, &SyntheticSource::new(spec, 11), &mut b)?;
                b
            }
            Self::Dataset => {
                let dir = scratch("seed-dataset")?;
                let p = dir.join("seed.demos");
                tiny_dataset()?.write(&p)?;
                let b = std::fs::read(&p)?;
                let _ = std::fs::remove_dir_all(&dir);
                b
            }
            Self::Checkpoint => {
                let data = tiny_dataset()?;
                let mut net = train::sdp::SdpConfig::cpu_default(data.spec.obs_dim, 7);
                (net.hidden, net.cond_hidden, net.k_steps, net.k_finetune) = (8, 8, 4, 2);
                (net.time_hidden, net.blocks) = (8, 1);
                let ck = train::pretrain::Checkpoint::new("hatch", net, Default::default(), &data)?;
                let dir = scratch("seed-checkpoint")?;
                let p = dir.join("seed.ckpt");
                ck.save(&p)?;
                let b = std::fs::read(&p)?;
                let _ = std::fs::remove_dir_all(&dir);
                b
            }
            Self::Safetensors => {
                let mut ps = train::layers::ParamSet::new();
                let net = train::sdp::Sdp::new(tiny_config(), &mut ps, 11);
                let norm = sim::record::Normalization {
                    obs_min: (0..9).map(|i| -1.0 - 0.25 * i as f32).collect(),
                    obs_max: (0..9).map(|i| 1.0 + 0.5 * i as f32).collect(),
                    action_min: vec![-1.0; 7],
                    action_max: vec![1.0; 7],
                };
                let opts = train::export::ExportOptions::for_task("hatch");
                train::export::safetensors_bytes(&net, &ps, &norm, opts)?
            }
        })
    }

    /// Makes the checksum of a mutated artifact correct again, where it still has the
    /// shape to carry one.
    pub(crate) fn reseal(self, b: &mut Vec<u8>) {
        match self {
            Self::Blob | Self::Blob8 => {
                if b.len() >= 4 {
                    let n = b.len();
                    let crc = infer_core::crc::crc32(&b[..n - 4]);
                    b[n - 4..].copy_from_slice(&crc.to_le_bytes());
                }
            }
            Self::Dataset => {
                // Only a text that still parses can be resealed; it is written back in the
                // crate's own encoding with its checksum recomputed.
                let resealed = serde_json::from_slice::<sim::Dataset>(b)
                    .ok()
                    .and_then(|mut d| d.seal().ok().and(serde_json::to_vec(&d).ok()));
                if let Some(text) = resealed {
                    *b = text;
                }
            }
            Self::Checkpoint => {
                if b.len() >= 12 {
                    let crc = infer_core::crc::crc32(&b[12..]);
                    b[8..12].copy_from_slice(&crc.to_le_bytes());
                }
            }
            Self::Safetensors => {
                // No checksum: the header length is set to the JSON object that starts
                // at byte 8 (and the spaces padding it), where there is one.
                if let Some(end) = b.get(8..).and_then(json_object_end) {
                    let n = 8 + end;
                    let n = n + b[n..].iter().take_while(|&&c| c == b' ').count();
                    b[..8].copy_from_slice(&((n - 8) as u64).to_le_bytes());
                }
            }
        }
    }

    /// A mutation aimed at the format's structure instead of its bytes, if the target has
    /// one (safetensors: an edit of its header JSON, in 40 % of the mutations); false when
    /// none was made (the caller then mutates bytes). Draws nothing from `rng` for the
    /// other targets, so their cases stay those of earlier runs.
    pub(crate) fn mutate_structure(self, b: &mut Vec<u8>, rng: &mut ChaCha8Rng) -> bool {
        match self {
            Self::Safetensors => rng.random_bool(0.4) && mutate_safetensors_header(b, rng),
            _ => false,
        }
    }

    /// Reads `input` with the target's reader and uses what it accepts. `scratch` is a
    /// folder for readers that take a path.
    pub(crate) fn exercise(self, input: &[u8], scratch: &Path) -> Outcome {
        match self {
            Self::Blob | Self::Blob8 => exercise_blob(input),
            Self::Dataset => {
                let p = scratch.join("case.demos");
                if std::fs::write(&p, input).is_err() {
                    return Outcome::Rejected;
                }
                match sim::Dataset::read(&p, None) {
                    Err(_) => Outcome::Rejected,
                    Ok(d) => {
                        // Its training windows: an error is fine, a panic is a finding.
                        let _ = train::pretrain::Windows::of(&d, 4);
                        Outcome::Loaded
                    }
                }
            }
            Self::Safetensors => exercise_safetensors(input),
            Self::Checkpoint => {
                let p = scratch.join("case.ckpt");
                if std::fs::write(&p, input).is_err() {
                    return Outcome::Rejected;
                }
                match train::pretrain::Checkpoint::load(&p) {
                    Err(_) => Outcome::Rejected,
                    Ok(ck) => {
                        let opts = train::export::ExportOptions::for_task(&ck.task);
                        match train::export::blob(&ck.net, &ck.ema, &ck.normalization, opts) {
                            Err(_) => Outcome::Loaded,
                            Ok(b) => match Model::from_bytes(&b) {
                                Ok(_) => Outcome::Loaded,
                                Err(_) => Outcome::Misbehaved(
                                    "an accepted checkpoint exported a blob infer-core refuses",
                                ),
                            },
                        }
                    }
                }
            }
        }
    }
}

/// A small SNN with SDLI, a fine-tuned weight set and two-plane (32-bit) weights, so every
/// part of the format, both weight sets and the residual plane are present.
fn tiny_spec() -> ModelSpec {
    let mut s = ModelSpec::cpu_default(9, 7);
    s.weight_bits = 32;
    s.horizon = 2;
    s.hidden = 16;
    s.cond_hidden = 12;
    s.cond_out = 8;
    s.time_dim = 8;
    s.time_hidden = 12;
    s.time_out = 8;
    s.k_steps = 4;
    s.k_finetune = 2;
    s.blocks = 1;
    s.has_finetuned = true;
    s.sdli = Some(SdliParams::PAPER);
    s
}

/// The trainer's config of [`tiny_spec`]'s network (one weight set: a safetensors file
/// holds one).
fn tiny_config() -> train::sdp::SdpConfig {
    let mut c = train::sdp::SdpConfig::cpu_default(9, 7);
    (c.horizon, c.hidden, c.cond_hidden, c.cond_out) = (2, 16, 12, 8);
    (c.time_dim, c.time_hidden, c.time_out) = (8, 12, 8);
    (c.k_steps, c.k_finetune, c.blocks) = (4, 2, 1);
    let p = SdliParams::PAPER;
    c.sdli = Some(train::sdp::SdliConfig {
        t_min: p.t_min,
        t_max: p.t_max,
        psi_max: p.psi,
        kappa: p.kappa,
        eta: p.eta,
        inverted: p.inverted,
        warmup_iters: 10,
    });
    c
}

/// The length of the JSON object at the start of `b` (up to and with its closing brace),
/// if `b` starts with one.
fn json_object_end(b: &[u8]) -> Option<usize> {
    if b.first() != Some(&b'{') {
        return None;
    }
    let (mut depth, mut in_str, mut esc) = (0usize, false, false);
    for (i, &c) in b.iter().enumerate() {
        if in_str {
            match c {
                _ if esc => esc = false,
                b'\\' => esc = true,
                b'"' => in_str = false,
                _ => {}
            }
            continue;
        }
        match c {
            b'"' => in_str = true,
            b'{' | b'[' => depth += 1,
            b'}' | b']' => {
                depth = depth.checked_sub(1)?;
                if depth == 0 {
                    return Some(i + 1);
                }
            }
            _ => {}
        }
    }
    None
}

/// One edit of a safetensors header's JSON — a tensor's shape, dtype, data offsets or
/// name, a number or the kind in `sdp_config`, an export option — written back with a
/// correct length and padding; false when the header does not parse.
pub(crate) fn mutate_safetensors_header(b: &mut Vec<u8>, rng: &mut ChaCha8Rng) -> bool {
    use serde_json::Value;
    let Some(n) = b
        .get(..8)
        .map(|l| u64::from_le_bytes(l.try_into().unwrap_or([0xFF; 8])))
        .and_then(|n| usize::try_from(n).ok())
        .filter(|&n| n <= b.len() - 8)
    else {
        return false;
    };
    let Ok(Value::Object(mut header)) = serde_json::from_slice::<Value>(&b[8..8 + n]) else {
        return false;
    };
    let names: Vec<String> = header
        .keys()
        .filter(|k| *k != "__metadata__")
        .cloned()
        .collect();
    let pick = |rng: &mut ChaCha8Rng, len: usize| rng.random_range(0..len.max(1));
    let extreme = |rng: &mut ChaCha8Rng, v: u64| -> u64 {
        match rng.random_range(0..6) {
            0 => 0,
            1 => 1,
            2 => v + 1,
            3 => v.saturating_sub(1),
            4 => 1 << rng.random_range(12..62),
            _ => v * 2,
        }
    };
    match rng.random_range(0..6) {
        // A tensor's shape: one dimension changed, one added or one dropped.
        0 if !names.is_empty() => {
            let t = &mut header[&names[pick(rng, names.len())]];
            if let Some(Value::Array(shape)) = t.get_mut("shape") {
                match rng.random_range(0..4) {
                    0 => shape.push(Value::from(1)),
                    1 => {
                        shape.pop();
                    }
                    _ if !shape.is_empty() => {
                        let i = pick(rng, shape.len());
                        let v = shape[i].as_u64().unwrap_or(0);
                        shape[i] = Value::from(extreme(rng, v));
                    }
                    _ => shape.push(Value::from(0)),
                }
            }
        }
        // A tensor's dtype.
        1 if !names.is_empty() => {
            let t = &mut header[&names[pick(rng, names.len())]];
            let dtypes = ["F64", "F16", "BF16", "I32", "U8", "BOOL", "F32", "Q4"];
            t["dtype"] = Value::from(dtypes[pick(rng, dtypes.len())]);
        }
        // A tensor's data offsets.
        2 if !names.is_empty() => {
            let t = &mut header[&names[pick(rng, names.len())]];
            if let Some(Value::Array(off)) = t.get_mut("data_offsets")
                && !off.is_empty()
            {
                let i = pick(rng, off.len());
                let v = off[i].as_u64().unwrap_or(0);
                off[i] = Value::from(match rng.random_range(0..3) {
                    0 => v + 4,
                    1 => v.saturating_sub(4),
                    _ => extreme(rng, v),
                });
            }
        }
        // A tensor renamed (a missing and an unknown tensor at once).
        3 if !names.is_empty() => {
            let name = &names[pick(rng, names.len())];
            if let Some(t) = header.remove(name) {
                header.insert(format!("{name}x"), t);
            }
        }
        // One field of sdp_config.
        4 => {
            let meta = header
                .get_mut("__metadata__")
                .and_then(Value::as_object_mut);
            let Some(meta) = meta else { return false };
            let cfg = meta.get("sdp_config").and_then(Value::as_str);
            let Some(Ok(Value::Object(mut cfg))) = cfg.map(serde_json::from_str::<Value>) else {
                return false;
            };
            let keys: Vec<String> = cfg.keys().cloned().collect();
            let key = &keys[pick(rng, keys.len())];
            let v = match rng.random_range(0..5) {
                0 => Value::from(cfg[key].as_u64().map_or(0, |v| extreme(rng, v))),
                1 => Value::from(-1.0),
                2 => Value::from(1e30),
                3 => Value::from(if rng.random_bool(0.5) { "ann" } else { "snn" }),
                _ => Value::Null,
            };
            cfg.insert(key.clone(), v);
            meta.insert(
                "sdp_config".into(),
                Value::from(Value::Object(cfg).to_string()),
            );
        }
        // An export option (or `format`) set to another value or removed.
        _ => {
            let meta = header
                .get_mut("__metadata__")
                .and_then(Value::as_object_mut);
            let Some(meta) = meta else { return false };
            let keys = ["format", "task", "weight_bits", "with_f32", "std_floor"];
            let key = keys[pick(rng, keys.len())];
            let values = [
                "8", "16", "12", "none", "cap", "door", "true", "0", "NaN", "1e-3", "pt",
            ];
            if rng.random_bool(0.2) {
                meta.remove(key);
            } else {
                meta.insert(key.into(), Value::from(values[pick(rng, values.len())]));
            }
        }
    }
    let Ok(mut text) = serde_json::to_vec(&Value::Object(header)) else {
        return false;
    };
    text.resize(text.len().next_multiple_of(8), b' ');
    let data = b.split_off(8 + n);
    b.clear();
    b.extend_from_slice(&(text.len() as u64).to_le_bytes());
    b.extend_from_slice(&text);
    b.extend_from_slice(&data);
    true
}

/// Imports a safetensors file; an accepted one must make a valid blob (with f32 weights,
/// so both paths run) that acts like any blob ([`exercise_blob`]), and its re-export must
/// import again.
fn exercise_safetensors(input: &[u8]) -> Outcome {
    let Ok(imp) = train::import::read_safetensors(input) else {
        return Outcome::Rejected;
    };
    let opts = train::export::ExportOptions {
        with_f32: true,
        ..imp.options
    };
    // A typed refusal of the blob is the import's own backstop (ImportError::Blob).
    let Ok(blob) = imp.blob(opts) else {
        return Outcome::Rejected;
    };
    match exercise_blob(&blob) {
        Outcome::Loaded => {}
        Outcome::Rejected => {
            return Outcome::Misbehaved("an imported blob that Imported::blob checked is refused");
        }
        m => return m,
    }
    match imp
        .safetensors(opts)
        .map(|b| train::import::read_safetensors(&b))
    {
        Ok(Ok(_)) => Outcome::Loaded,
        _ => Outcome::Misbehaved("the re-export of an imported network does not import"),
    }
}

fn tiny_dataset() -> anyhow::Result<sim::Dataset> {
    let params = sim::Params::default();
    let spec = sim::Env::new("hatch", params.clone())?.spec().clone();
    let eps = (0..2)
        .map(|s| sim::bench::random_episode("hatch", &params, s, 6))
        .collect::<sim::Result<Vec<_>>>()?;
    Ok(sim::Dataset::new(spec, eps)?)
}

fn scratch(what: &str) -> anyhow::Result<std::path::PathBuf> {
    let dir = std::env::temp_dir().join(format!("lsdppo-fuzz-{what}-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// Loads a blob; an accepted one must give finite actions or a typed error on both paths
/// for valid, NaN, infinite and huge observations.
fn exercise_blob(input: &[u8]) -> Outcome {
    let Ok(model) = Model::from_bytes(input) else {
        return Outcome::Rejected;
    };
    let spec = model.spec();
    let n = spec.obs_dim as usize;
    let size = model.workspace_size();
    let observations: [Vec<f32>; 5] = [
        (0..n).map(|i| 0.1 * i as f32 - 0.3).collect(),
        vec![f32::NAN; n],
        vec![f32::INFINITY; n],
        vec![3e38; n],
        vec![-3e38; n],
    ];
    let opts = [NoiseMode::MeanPath, NoiseMode::Ddpm].map(|noise| ActOptions { seed: 3, noise });
    for obs in &observations {
        for &o in &opts {
            if spec.has_f32 {
                let (mut v, mut s) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
                let mut out = vec![0.0f32; spec.chunk_len()];
                let r = infer_core::act(
                    &model,
                    obs,
                    o,
                    &mut Workspace::new(&mut v, &mut s),
                    &mut OpCounts::default(),
                    &mut out,
                );
                if let Err(m) = check(r, || out.iter().all(|x| x.is_finite())) {
                    return m;
                }
            }
            let q: Vec<I16F16> = obs
                .iter()
                .map(|&x| {
                    if x.is_nan() {
                        I16F16::ZERO
                    } else {
                        I16F16::saturating_from_num(x)
                    }
                })
                .collect();
            let (mut v, mut s) = (vec![I8F24::ZERO; size.values], vec![0u8; size.spikes]);
            let mut out = vec![I16F16::ZERO; spec.chunk_len()];
            let r = infer_core::act(
                &model,
                &q,
                o,
                &mut Workspace::new(&mut v, &mut s),
                &mut OpCounts::default(),
                &mut out,
            );
            if let Err(m) = check(r, || true) {
                return m;
            }
        }
    }
    Outcome::Loaded
}

/// An `act` result is fine when it is a typed error or `Ok` with a usable output.
fn check(r: Result<(), ActError>, finite: impl FnOnce() -> bool) -> Result<(), Outcome> {
    match r {
        Ok(()) if !finite() => Err(Outcome::Misbehaved("Ok with a non-finite action")),
        _ => Ok(()),
    }
}
