//! Import of a safetensors file in the conventions of [`crate::export::safetensors_bytes`]
//! (the reverse of `lsdppo export`'s sidecar, and what a PyTorch model saved by
//! `python/lsdppo_ref` is): the network config from the `sdp_config` metadata, every
//! parameter tensor by name, the normalisation ranges, and the export options
//! ([`crate::export::OPTION_KEYS`], defaults for keys a file lacks), each checked before
//! anything is allocated from it, so the blob written from it is the one
//! [`crate::export::blob`] would write. Not for checkpoints (optimiser state, EMA) nor
//! for a fine-tuned policy's second weight set (a safetensors file holds one set).

use safetensors::{Dtype, SafeTensors};
use sim::record::Normalization;

use crate::export::{ExportOptions, NORMALIZATION_TENSORS, OPTION_KEYS};
use crate::layers::{Mat, ParamSet};
use crate::sdp::{NetKind, Sdp, SdpConfig};

/// What is wrong with a safetensors file that is imported (each names the key or tensor).
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The bytes are not a safetensors file (header length, header JSON, offsets).
    #[error("not a readable safetensors file: {0}")]
    Parse(#[source] safetensors::SafeTensorError),
    /// A metadata key that must be present is not.
    #[error("metadata key `{0}` is missing (not a file in the lsdppo export conventions)")]
    MissingMetadata(&'static str),
    /// `format` is not `pt`.
    #[error("metadata `format` is `{0}`, expected `pt`")]
    Format(String),
    /// `sdp_config` is not the JSON of a network config.
    #[error("metadata `sdp_config` is not a network config: {0}")]
    ConfigJson(#[source] serde_json::Error),
    /// `sdp_config` parses but describes no network infer-core can hold.
    #[error("metadata `sdp_config` describes no valid network: {0}")]
    Config(String),
    /// An export option key holds a value outside its range.
    #[error("metadata `{key}` is `{value}`, expected {expected}")]
    Option {
        /// The key.
        key: &'static str,
        /// Its value.
        value: String,
        /// What it may be.
        expected: &'static str,
    },
    /// A tensor the network of `sdp_config` needs is not in the file.
    #[error("tensor `{0}` is missing (sdp_config's network has it)")]
    MissingTensor(String),
    /// The file holds a tensor the network does not have.
    #[error("tensor `{0}` is not a tensor of sdp_config's network")]
    UnknownTensor(String),
    /// A tensor is not f32.
    #[error("tensor `{name}` has dtype {found}, expected F32")]
    Dtype {
        /// The tensor.
        name: String,
        /// Its dtype.
        found: String,
    },
    /// A tensor's shape is not the one `sdp_config` implies.
    #[error("tensor `{name}` has shape {found:?}, expected {expected:?} (from sdp_config)")]
    Shape {
        /// The tensor.
        name: String,
        /// The shape the config implies.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A tensor holds NaN or an infinity.
    #[error("tensor `{name}` holds a non-finite value ({value}) at flat index {index}")]
    NonFinite {
        /// The tensor.
        name: String,
        /// Row-major index of the first bad value.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A weight or normalisation bound outside infer-core's fixed-point range.
    #[error(
        "tensor `{name}` holds {value} at flat index {index}, beyond ±{} (infer-core's fixed-point range)",
        infer_core::format::FIXED_RANGE
    )]
    OutOfRange {
        /// The tensor.
        name: String,
        /// Row-major index of the first bad value.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A normalisation minimum above its maximum.
    #[error("normalization of {what} dimension {dim}: minimum {min} above maximum {max}")]
    Range {
        /// `observation` or `action`.
        what: &'static str,
        /// The dimension.
        dim: usize,
        /// Its minimum.
        min: f32,
        /// Its maximum.
        max: f32,
    },
    /// The imported network does not make a blob infer-core accepts (a value the checks
    /// above let through, e.g. a bias beyond the Q16.16 range).
    #[error("the imported network makes no valid blob: {0}")]
    Blob(#[source] Box<crate::Error>),
}

/// A network read from a safetensors file.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The wiring (config from `sdp_config`).
    pub net: Sdp,
    /// Every parameter tensor.
    pub params: ParamSet,
    /// The normalisation ranges (`normalization.*`).
    pub norm: Normalization,
    /// The export options from the metadata (defaults of [`OPTION_KEYS`] for keys the
    /// file lacks).
    pub options: ExportOptions,
}

impl Imported {
    /// The blob of the imported network with `options` (usually [`Self::options`] with
    /// the caller's overrides), checked by infer-core's loader.
    pub fn blob(&self, options: ExportOptions) -> crate::Result<Vec<u8>> {
        let bytes = crate::export::blob(&self.net, &self.params, &self.norm, options)
            .map_err(|e| ImportError::Blob(Box::new(e)))?;
        infer_core::Model::from_bytes(&bytes)
            .map_err(|e| ImportError::Blob(Box::new(crate::Error::Infer(e.to_string()))))?;
        Ok(bytes)
    }

    /// The safetensors file of the imported network with `options`: the bytes of
    /// [`crate::export::safetensors_bytes`].
    pub fn safetensors(&self, options: ExportOptions) -> crate::Result<Vec<u8>> {
        crate::export::safetensors_bytes(&self.net, &self.params, &self.norm, options)
    }
}

/// The parameter tensors of the network of `config` in [`ParamSet`] order, with the
/// shapes a safetensors file holds them in (weights `[out, in]`, vectors `[n]`), from
/// infer-core's layer geometry — nothing the size of the network is allocated.
pub fn expected_tensors(config: &SdpConfig) -> Result<Vec<(String, Vec<usize>)>, ImportError> {
    let spec = config
        .to_spec(255, 1e-3)
        .map_err(|e| ImportError::Config(e.to_string()))?;
    let mut out = Vec::new();
    for i in 0..spec.layer_count() {
        let (g, name) = (spec.layer(i), spec.layer_name(i));
        out.push((format!("{name}.weight"), vec![g.fan_out, g.fan_in]));
        out.push((format!("{name}.bias"), vec![g.fan_out]));
        if g.layer_norm {
            out.push((format!("{name}.norm.weight"), vec![g.fan_out]));
            out.push((format!("{name}.norm.bias"), vec![g.fan_out]));
        }
    }
    Ok(out)
}

fn option<'a>(meta: Option<&'a std::collections::HashMap<String, String>>, key: &str) -> &'a str {
    let default = OPTION_KEYS
        .iter()
        .find(|(k, _)| *k == key)
        .map_or("", |(_, v)| v);
    meta.and_then(|m| m.get(key))
        .map_or(default, String::as_str)
}

/// The export options of the metadata ([`OPTION_KEYS`], their defaults where missing).
fn options(
    meta: Option<&std::collections::HashMap<String, String>>,
) -> Result<ExportOptions, ImportError> {
    let bad = |key: &'static str, expected: &'static str| ImportError::Option {
        key,
        value: option(meta, key).to_owned(),
        expected,
    };
    let task = match option(meta, "task") {
        "none" => 255,
        name => sim::task_index(name)
            .map_err(|_| bad("task", "hatch, stow, cap, panel, drawer or none"))?
            as u8,
    };
    let weight_bits = match option(meta, "weight_bits") {
        "8" => 8,
        "16" => 16,
        "32" => 32,
        _ => return Err(bad("weight_bits", "8, 16 or 32")),
    };
    let with_f32 = match option(meta, "with_f32") {
        "true" => true,
        "false" => false,
        _ => return Err(bad("with_f32", "true or false")),
    };
    let std_floor = option(meta, "std_floor")
        .parse::<f32>()
        .ok()
        .filter(|v| v.is_finite() && (0.0..=1.0).contains(v))
        .ok_or_else(|| bad("std_floor", "a number in [0, 1]"))?;
    Ok(ExportOptions {
        task,
        weight_bits,
        with_f32,
        std_floor,
    })
}

/// The f32 values of tensor `name`, checked for dtype, shape and finite values.
fn values(st: &SafeTensors<'_>, name: &str, shape: &[usize]) -> Result<Vec<f32>, ImportError> {
    let v = st
        .tensor(name)
        .map_err(|_| ImportError::MissingTensor(name.to_owned()))?;
    if v.dtype() != Dtype::F32 {
        return Err(ImportError::Dtype {
            name: name.to_owned(),
            found: format!("{:?}", v.dtype()),
        });
    }
    if v.shape() != shape {
        return Err(ImportError::Shape {
            name: name.to_owned(),
            expected: shape.to_vec(),
            found: v.shape().to_vec(),
        });
    }
    let vals: Vec<f32> = v
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if let Some((index, &value)) = vals.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        return Err(ImportError::NonFinite {
            name: name.to_owned(),
            index,
            value,
        });
    }
    Ok(vals)
}

/// Values of `name` beyond infer-core's fixed range are an error.
fn bounded(name: &str, vals: &[f32]) -> Result<(), ImportError> {
    let limit = infer_core::format::FIXED_RANGE;
    match vals.iter().enumerate().find(|(_, x)| x.abs() > limit) {
        Some((index, &value)) => Err(ImportError::OutOfRange {
            name: name.to_owned(),
            index,
            value,
        }),
        None => Ok(()),
    }
}

/// Reads a safetensors file in the export conventions: metadata `format` = `pt` and
/// `sdp_config` (required), the [`OPTION_KEYS`] (optional, defaults documented there),
/// the tensors of the config's network and the four [`NORMALIZATION_TENSORS`], all F32,
/// of the shapes the config implies, finite, weights and normalisation bounds within
/// ±[`infer_core::format::FIXED_RANGE`], every minimum at most its maximum; no other
/// tensors. Other metadata keys (the conventions text) are ignored.
pub fn read_safetensors(bytes: &[u8]) -> crate::Result<Imported> {
    Ok(read(bytes)?)
}

fn read(bytes: &[u8]) -> Result<Imported, ImportError> {
    let st = SafeTensors::deserialize(bytes).map_err(ImportError::Parse)?;
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(ImportError::Parse)?;
    let meta = header.metadata().as_ref();
    let get = |key: &'static str| {
        meta.and_then(|m| m.get(key))
            .ok_or(ImportError::MissingMetadata(key))
    };
    let format = get("format")?;
    if format != "pt" {
        return Err(ImportError::Format(format.clone()));
    }
    let config: SdpConfig =
        serde_json::from_str(get("sdp_config")?).map_err(ImportError::ConfigJson)?;
    if !config.surrogate.is_finite() {
        return Err(ImportError::Config("surrogate must be finite".into()));
    }
    if config.kind == NetKind::Ann && config.snn_t != 1 {
        // `ann_of` writes T = 1; another T would be silently dropped by the blob.
        return Err(ImportError::Config("an ANN has snn_t 1".into()));
    }
    let options = options(meta)?;
    let expected = expected_tensors(&config)?;
    let norm_shapes = [
        config.obs_dim,
        config.obs_dim,
        config.action_dim,
        config.action_dim,
    ];
    // Names first (missing, then unknown, in a fixed order), then each tensor.
    for (name, _) in &expected {
        if st.tensor(name).is_err() {
            return Err(ImportError::MissingTensor(name.clone()));
        }
    }
    for name in NORMALIZATION_TENSORS {
        if st.tensor(name).is_err() {
            return Err(ImportError::MissingTensor(name.to_owned()));
        }
    }
    let mut names = st.names();
    names.sort_unstable();
    let known =
        |n: &str| expected.iter().any(|(e, _)| e == n) || NORMALIZATION_TENSORS.contains(&n);
    if let Some(n) = names.into_iter().find(|n| !known(n)) {
        return Err(ImportError::UnknownTensor(n.to_owned()));
    }
    let mut tensors = Vec::with_capacity(expected.len());
    for (name, shape) in &expected {
        let vals = values(&st, name, shape)?;
        if shape.len() == 2 {
            bounded(name, &vals)?;
        }
        tensors.push(vals);
    }
    let mut ranges = Vec::with_capacity(4);
    for (name, n) in NORMALIZATION_TENSORS.iter().zip(norm_shapes) {
        let vals = values(&st, name, &[n])?;
        bounded(name, &vals)?;
        ranges.push(vals);
    }
    let [obs_min, obs_max, action_min, action_max]: [Vec<f32>; 4] = ranges
        .try_into()
        .map_err(|_| ImportError::MissingTensor(NORMALIZATION_TENSORS[0].to_owned()))?;
    for (what, lo, hi) in [
        ("observation", &obs_min, &obs_max),
        ("action", &action_min, &action_max),
    ] {
        if let Some((dim, (&min, &max))) = lo.iter().zip(hi).enumerate().find(|(_, (a, b))| a > b) {
            return Err(ImportError::Range {
                what,
                dim,
                min,
                max,
            });
        }
    }
    // Every shape is checked: building the network allocates what the file holds.
    let mut params = ParamSet::new();
    let net = Sdp::new(config, &mut params, 0);
    for ((name, t), ((want, shape), vals)) in params
        .names
        .iter()
        .zip(params.tensors.iter_mut())
        .zip(expected.iter().zip(&tensors))
    {
        debug_assert_eq!(name, want, "expected_tensors follows Sdp::new's order");
        let (r, c) = (shape[0], shape.get(1).copied().unwrap_or(1));
        *t = Mat::from_row_slice(r, c, vals);
    }
    Ok(Imported {
        net,
        params,
        norm: Normalization {
            obs_min,
            obs_max,
            action_min,
            action_max,
        },
        options,
    })
}

#[cfg(test)]
mod tests;
