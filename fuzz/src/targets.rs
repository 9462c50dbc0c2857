//! The three readers under test: how to build each one's valid seed artifact, how to
//! reseal a mutated copy so it passes the checksum, and what to do with what the reader
//! accepts (every accepted artifact is used the way the workspace uses it, because a
//! reader that accepts an inconsistent file moves the panic to its first consumer).

use std::path::Path;

use infer_core::synthetic::SyntheticSource;
use infer_core::{
    ActError, ActOptions, I16F16, Model, ModelSpec, NoiseMode, OpCounts, SdliParams, Workspace,
    blob_len, write_blob,
};

use crate::Outcome;

/// An artifact reader under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// `infer_core::Model::from_bytes`, then `act` on the f32 and fixed paths.
    Blob,
    /// `sim::Dataset::read`, then the training windows of the dataset.
    Dataset,
    /// `train::pretrain::Checkpoint::load`, then export of its EMA weights as a blob.
    Checkpoint,
}

impl Target {
    /// Every target, in the order the command runs them.
    pub const ALL: [Target; 3] = [Target::Blob, Target::Dataset, Target::Checkpoint];

    /// The name on the command line and in reproducer file names.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Blob => "blob",
            Self::Dataset => "dataset",
            Self::Checkpoint => "checkpoint",
        }
    }

    /// The target of a command-line name.
    pub fn of_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Bytes at the start that header-aimed mutations edit.
    pub(crate) const fn header_len(self) -> usize {
        match self {
            Self::Blob => infer_core::format::HEADER_LEN + 64,
            Self::Dataset => 400,
            Self::Checkpoint => 64,
        }
    }

    /// A valid artifact of this kind, small enough that a case takes microseconds.
    pub fn seed_artifact(self) -> anyhow::Result<Vec<u8>> {
        Ok(match self {
            Self::Blob => {
                let spec = tiny_spec();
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
        })
    }

    /// Makes the checksum of a mutated artifact correct again, where it still has the
    /// shape to carry one.
    pub(crate) fn reseal(self, b: &mut Vec<u8>) {
        match self {
            Self::Blob => {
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
        }
    }

    /// Reads `input` with the target's reader and uses what it accepts. `scratch` is a
    /// folder for readers that take a path.
    pub(crate) fn exercise(self, input: &[u8], scratch: &Path) -> Outcome {
        match self {
            Self::Blob => exercise_blob(input),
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

/// A small SNN with SDLI and a fine-tuned weight set, so every part of the format and
/// both weight sets are present.
fn tiny_spec() -> ModelSpec {
    let mut s = ModelSpec::cpu_default(9, 7);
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
            let (mut v, mut s) = (vec![I16F16::ZERO; size.values], vec![0u8; size.spikes]);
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
