//! Export of a trained SDP into an infer-core model blob (quantized weights, f32 weights
//! optionally kept), through infer-core's own writer so the format has one owner. Not for
//! checkpoints (see `checkpoint`).

use std::path::Path;

use infer_core::{SourceTensor, TensorSource};
use sim::record::Normalization;

use crate::layers::{Mat, ParamSet};
use crate::sdp::Sdp;
use crate::{Error, Result};

/// The trainer's tensors seen through infer-core's [`TensorSource`].
#[derive(Debug)]
pub struct SdpSource<'a> {
    /// Network wiring.
    pub net: &'a Sdp,
    /// Weights to export (usually the EMA copy).
    pub params: &'a ParamSet,
    /// Dataset normalisation statistics.
    pub norm: &'a Normalization,
    /// Fine-tuned weights for the last K' steps (DPPO's trainable copy), if any.
    pub finetuned: Option<&'a ParamSet>,
}

fn torch(m: &Mat, index: usize) -> f32 {
    // PyTorch layout [out][in] row-major; nalgebra stores out × in column-major.
    let cols = m.ncols().max(1);
    m[(index / cols, index % cols)]
}

impl TensorSource for SdpSource<'_> {
    fn get(&self, tensor: SourceTensor, i: usize) -> f32 {
        use infer_core::spec::MAX_LAYERS;
        let ft = |l: usize| l >= MAX_LAYERS;
        let (p, tensor) = match (tensor, self.finetuned) {
            (SourceTensor::Weight(l), Some(f)) if ft(l) => {
                (&f.tensors, SourceTensor::Weight(l - MAX_LAYERS))
            }
            (SourceTensor::Bias(l), Some(f)) if ft(l) => {
                (&f.tensors, SourceTensor::Bias(l - MAX_LAYERS))
            }
            (SourceTensor::LnGain(l), Some(f)) if ft(l) => {
                (&f.tensors, SourceTensor::LnGain(l - MAX_LAYERS))
            }
            (SourceTensor::LnShift(l), Some(f)) if ft(l) => {
                (&f.tensors, SourceTensor::LnShift(l - MAX_LAYERS))
            }
            _ => (&self.params.tensors, tensor),
        };
        let get = |v: &Vec<f32>| v.get(i).copied().unwrap_or(0.0);
        let norm_of = |l: usize| l.checked_sub(4).and_then(|j| self.net.norms.get(j));
        match tensor {
            SourceTensor::ObsMin => get(&self.norm.obs_min),
            SourceTensor::ObsMax => get(&self.norm.obs_max),
            SourceTensor::ActMin => get(&self.norm.action_min),
            SourceTensor::ActMax => get(&self.norm.action_max),
            SourceTensor::Weight(l) => self
                .net
                .linears
                .get(l)
                .map_or(0.0, |lin| torch(&p[lin.w], i)),
            SourceTensor::Bias(l) => self.net.linears.get(l).map_or(0.0, |lin| p[lin.b][i]),
            SourceTensor::LnGain(l) => norm_of(l).map_or(1.0, |n| p[n.gain][i]),
            SourceTensor::LnShift(l) => norm_of(l).map_or(0.0, |n| p[n.shift][i]),
        }
    }
}

/// Options of an export.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportOptions {
    /// Task id (0..=4, 255 none).
    pub task: u8,
    /// Quantized weight bits: 8, 16 or 32 (two i16 planes).
    pub weight_bits: u8,
    /// Keep f32 weights in the blob (needed by infer-core's f32 path).
    pub with_f32: bool,
    /// Sampler std floor (DPPO evaluation: 1e-3).
    pub std_floor: f32,
}

impl Default for ExportOptions {
    fn default() -> Self {
        Self {
            task: 255,
            weight_bits: 16,
            with_f32: true,
            std_floor: 1e-3,
        }
    }
}

/// The blob task id of the task `name`: its index in [`sim::TASK_NAMES`], 255 when it is
/// none of them.
pub fn task_id(name: &str) -> u8 {
    sim::task_index(name).map_or(255, |i| i as u8)
}

impl ExportOptions {
    /// The default options for a model of the task `name` ([`task_id`]).
    pub fn for_task(name: &str) -> Self {
        Self {
            task: task_id(name),
            ..Self::default()
        }
    }
}

/// The blob bytes of `net` with `params` and `norm`.
pub fn blob(
    net: &Sdp,
    params: &ParamSet,
    norm: &Normalization,
    opts: ExportOptions,
) -> Result<Vec<u8>> {
    blob_with(net, params, None, norm, opts)
}

/// The blob of a fine-tuned policy: `params` runs the first K − K' steps, `finetuned`
/// the last K' (both sets are stored; infer-core switches between them).
pub fn blob_with(
    net: &Sdp,
    params: &ParamSet,
    finetuned: Option<&ParamSet>,
    norm: &Normalization,
    opts: ExportOptions,
) -> Result<Vec<u8>> {
    let mut spec = net.config.to_spec(opts.task, opts.std_floor)?;
    spec.weight_bits = opts.weight_bits;
    spec.has_f32 = opts.with_f32;
    spec.has_finetuned = finetuned.is_some();
    let len = infer_core::blob_len(&spec).map_err(|e| Error::Spec(e.to_string()))?;
    let mut out = vec![0u8; len];
    let src = SdpSource {
        net,
        params,
        norm,
        finetuned,
    };
    infer_core::write_blob(&spec, &src, &mut out).map_err(|e| Error::Spec(e.to_string()))?;
    Ok(out)
}

/// Writes `bytes` to `path` atomically ([`sim::fsio::write_atomic`]: nothing half-written
/// in its place, no temporary left behind on failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |source| Error::Io {
        path: path.to_owned(),
        source,
    };
    sim::fsio::write_atomic(path, bytes).map_err(io)
}

/// DPPO's normalisation of one value to [−1, 1] with its dimension's min and max, in the
/// order of operations infer-core's f32 path uses — the one formula training data,
/// rollouts and evaluation share.
pub fn to_unit(x: f32, lo: f32, hi: f32) -> f32 {
    (x - lo) / (hi - lo + 1e-6) * 2.0 - 1.0
}

/// The inverse of [`to_unit`] for actions, clipping to [−1, 1] first.
pub fn from_unit(v: f32, lo: f32, hi: f32) -> f32 {
    (v.clamp(-1.0, 1.0) + 1.0) / 2.0 * (hi - lo + 1e-6) + lo
}

/// Normalises raw observations to [−1, 1] columns as the data pipeline and infer-core do.
pub fn normalize_obs(norm: &Normalization, obs: &[f32]) -> Mat {
    Mat::from_fn(obs.len(), 1, |i, _| {
        to_unit(obs[i], norm.obs_min[i], norm.obs_max[i])
    })
}

/// Un-normalises a normalised chunk (chunk × 1) into raw actions.
pub fn unnormalize_actions(norm: &Normalization, x: &Mat, action_dim: usize) -> Vec<f32> {
    let d = action_dim.max(1);
    x.iter()
        .enumerate()
        .map(|(i, &v)| from_unit(v, norm.action_min[i % d], norm.action_max[i % d]))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::{Noise, Schedule, sample_with};
    use crate::sdp::{SdliConfig, SdpConfig};
    use infer_core::{ActOptions, Model, NoiseMode, OpCounts, Workspace};

    #[test]
    fn task_ids_follow_the_simulators_task_order() {
        assert_eq!(task_id("hatch"), 0);
        assert_eq!(task_id("drawer"), 4);
        assert_eq!(task_id("door"), 255);
        assert_eq!(ExportOptions::for_task("cap").task, 2);
        assert_eq!(ExportOptions::for_task("cap").weight_bits, 16);
    }

    fn norm(obs: usize, act: usize) -> Normalization {
        Normalization {
            obs_min: (0..obs).map(|i| -1.0 - 0.1 * i as f32).collect(),
            obs_max: (0..obs).map(|i| 1.0 + 0.05 * i as f32).collect(),
            action_min: (0..act).map(|i| -0.5 - 0.1 * i as f32).collect(),
            action_max: (0..act).map(|i| 0.7 + 0.1 * i as f32).collect(),
        }
    }

    /// Named tolerance of trainer vs infer-core f32 (the 1e-5, relative to the
    /// action range).
    const PARITY: f32 = 1e-5;

    #[test]
    fn trainer_and_infer_core_f32_agree_on_the_exported_blob() {
        let cases = [
            (false, false, false),
            (false, true, false),
            (false, false, true),
            (false, true, true),
            (true, false, false),
            (true, false, true),
        ];
        for (ann, sdli, ft) in cases {
            let mut cfg = SdpConfig::cpu_default(9, 3);
            (cfg.hidden, cfg.cond_hidden, cfg.k_steps, cfg.k_finetune) = (32, 24, 8, 4);
            cfg.sdli = sdli.then(SdliConfig::default);
            if ann {
                cfg = cfg.ann_of();
            }
            let mut ps = ParamSet::new();
            let net = Sdp::new(cfg.clone(), &mut ps, 7);
            for n in &net.norms {
                ps.tensors[n.gain] *= 1.5;
            }
            // A "fine-tuned" copy: every weight nudged, used for the last K' steps.
            let mut ps_ft = ps.clone();
            for (k, t) in ps_ft.tensors.iter_mut().enumerate() {
                t.iter_mut()
                    .enumerate()
                    .for_each(|(i, v)| *v *= 1.0 + 0.05 * (((i + k) % 7) as f32 - 3.0) / 3.0);
            }
            let ft_set = ft.then_some(&ps_ft);
            let nm = norm(9, 3);
            let bytes = blob_with(&net, &ps, ft_set, &nm, ExportOptions::default()).expect("blob");
            let model = Model::from_bytes(&bytes).expect("valid blob");
            let sched = Schedule::new(cfg.k_steps, 1e-3);
            let size = model.workspace_size();
            let (mut vals, mut spk) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
            let (mut spikes_seen, mut acs_seen) = (0u64, 0u64);
            for seed in 0..4u64 {
                let obs: Vec<f32> = (0..9)
                    .map(|i| ((i as f32 + seed as f32) * 0.37).sin())
                    .collect();
                for (noise, mode) in [
                    (Noise::Ddpm, NoiseMode::Ddpm),
                    (Noise::MeanPath, NoiseMode::MeanPath),
                ] {
                    let x = sample_with(
                        &net,
                        &ps,
                        ft_set,
                        &sched,
                        &normalize_obs(&nm, &obs),
                        &[seed],
                        noise,
                        0.2,
                    );
                    let want = unnormalize_actions(&nm, &x, 3);
                    let mut got = vec![0.0f32; cfg.chunk_len()];
                    let mut counts = OpCounts::default();
                    let mut ws = Workspace::new(&mut vals, &mut spk);
                    infer_core::act(
                        &model,
                        &obs,
                        ActOptions { seed, noise: mode },
                        &mut ws,
                        &mut counts,
                        &mut got,
                    )
                    .expect("act");
                    spikes_seen += counts.spikes();
                    acs_seen += counts.acs();
                    assert!(counts.macs() > 0);
                    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                        let range = nm.action_max[i % 3] - nm.action_min[i % 3];
                        assert!(
                            (g - w).abs() <= PARITY * range,
                            "ann {ann} sdli {sdli} ft {ft} seed {seed} {noise:?} [{i}]: {g} vs {w}"
                        );
                    }
                }
            }
            if ann {
                assert_eq!(model.spec().kind, infer_core::ModelKind::Ann);
                assert_eq!(
                    (spikes_seen, acs_seen),
                    (0, 0),
                    "an ANN has no spikes and no ACs"
                );
            } else {
                assert!(spikes_seen > 0, "the test network spikes");
            }
        }
    }
}

/// Names of the normalisation tensors a safetensors export carries beside the weights.
pub const NORMALIZATION_TENSORS: [&str; 4] = [
    "normalization.obs_min",
    "normalization.obs_max",
    "normalization.action_min",
    "normalization.action_max",
];

/// The metadata keys that carry what the blob needs beyond the tensors and `sdp_config`
/// ([`ExportOptions`]), with the value `train::import` assumes when a file (e.g. one
/// written by PyTorch) lacks the key: the task (`hatch` … `drawer`, or `none` for the
/// blob's task id 255), the quantized weight bits, whether the blob keeps f32 weights,
/// and the sampler's std floor.
pub const OPTION_KEYS: [(&str, &str); 4] = [
    ("task", "none"),
    ("weight_bits", "16"),
    ("with_f32", "true"),
    ("std_floor", "0.001"),
];

/// The name written under the `task` metadata key for a blob task id: the simulator's
/// task name, or `none` for an id that names no task (255).
pub fn task_name(id: u8) -> &'static str {
    sim::TASK_NAMES
        .get(usize::from(id))
        .copied()
        .unwrap_or("none")
}

/// The conventions a PyTorch user needs to run the exported network without reading the
/// Rust code, as safetensors metadata (key, text). `config` is the network config as JSON;
/// `opts` fills the [`OPTION_KEYS`].
fn conventions(net: &Sdp, config: String, opts: ExportOptions) -> Vec<(String, String)> {
    let c = &net.config;
    let k = c.k_steps;
    let sampler = format!(
        "DDPM, eps prediction, K = {k}; cosine schedule abar(i) = cos^2(((i/K + 0.008)/1.008)*pi/2) \
         / abar(0), beta_t = 1 - abar(t+1)/abar(t) clipped to [0, 0.999], the sampler's abar_t = \
         prod_(j<=t) (1 - beta_j); reverse step t = K-1 .. 0: x0 = sqrt(1/abar_t) x - \
         sqrt(1/abar_t - 1) eps_hat clipped to [-1, 1], mu = beta_t sqrt(abar_(t-1))/(1 - abar_t) x0 \
         + (1 - abar_(t-1)) sqrt(1 - beta_t)/(1 - abar_t) x (abar_(-1) = 1), std = \
         sqrt(beta_t (1 - abar_(t-1))/(1 - abar_t)) floored at the export std floor (default 1e-3), noise \
         N(0, 1) clipped to +-3, none at t = 0; x^K ~ N(0, 1) clipped to +-3; the final chunk \
         clipped to [-1, 1]"
    );
    let pairs = [
        ("format", "pt".to_owned()),
        ("sdp_config", config),
        ("task", task_name(opts.task).to_owned()),
        ("weight_bits", opts.weight_bits.to_string()),
        ("with_f32", opts.with_f32.to_string()),
        // `Display` of an f32 is the shortest text that parses back to the same bits.
        ("std_floor", opts.std_floor.to_string()),
        (
            "input_order",
            "input_proj / body.fc1 input = concat([x, e_k, e_s]): x the noisy normalised chunk \
             (horizon*action_dim), e_k = time.fc2(mish(time.fc1(temb(k)))) (time_out), e_s = \
             cond.fc2(mish(cond.fc1(s))) (cond_out) with s the normalised observation"
                .to_owned(),
        ),
        (
            "chunk_layout",
            "step-major: entry i*action_dim + d is action dimension d of chunk step i".to_owned(),
        ),
        (
            "time_embedding",
            "temb(k)[j] = sin(k f_j) for j < dim/2, cos(k f_(j - dim/2)) after, f_j = \
             exp(-j ln(10000)/(dim/2 - 1)); k the 0-based denoising step index"
                .to_owned(),
        ),
        (
            "activations",
            "Mish after time.fc1, cond.fc1 and every ANN body layer; SNN: LayerNorm (population \
             variance, eps ln_eps) after input_proj and every block fc, then LIF; decoder linear"
                .to_owned(),
        ),
        (
            "spike_rule",
            "u = beta*u + I; spike S = 1 iff u >= threshold (H(0) = 1); soft reset u -= S*threshold; \
             membranes 0 at the start of every denoising step; the same current enters all T \
             timesteps (per-timestep SDLI gate on s otherwise); residual h += S2 (multi-level); \
             decoder input zbar = (1/T) sum_tau h"
                .to_owned(),
        ),
        ("sampler", sampler),
        (
            "normalization",
            "tensors normalization.*: s = (obs - obs_min)/(obs_max - obs_min + 1e-6)*2 - 1; \
             action = (x + 1)/2 * (action_max - action_min + 1e-6) + action_min per dimension"
                .to_owned(),
        ),
    ];
    pairs.into_iter().map(|(k, v)| (k.to_owned(), v)).collect()
}

/// The parameters as a safetensors file: every tensor under its PyTorch-style name
/// (`time.fc1.weight` of shape `[out, in]`, `….bias` and LayerNorm `….norm.weight` /
/// `….norm.bias` of shape `[n]`), f32 little-endian, row-major; the normalisation ranges
/// as the tensors [`NORMALIZATION_TENSORS`]; metadata `format: pt`, the network config as
/// JSON under `sdp_config`, the export options under [`OPTION_KEYS`] (`train::import`
/// reads them back to write the same blob), and the conventions (input order, chunk
/// layout, time embedding, activations, spike rule, sampler, normalisation) as text. The
/// bytes depend only on the arguments (the header is written in one canonical order).
pub fn safetensors_bytes(
    net: &Sdp,
    params: &ParamSet,
    norm: &Normalization,
    opts: ExportOptions,
) -> Result<Vec<u8>> {
    use safetensors::tensor::TensorView;
    let le = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let weights: Vec<usize> = net.linears.iter().map(|l| l.w).collect();
    let mut bytes: Vec<(String, Vec<usize>, Vec<u8>)> = params
        .names
        .iter()
        .zip(&params.tensors)
        .enumerate()
        .map(|(k, (name, t))| {
            let (r, c) = t.shape();
            // A weight is [out, in] even when it has one input (cond.fc1 of a 1-D
            // observation), as PyTorch's nn.Linear holds it; vectors are [n].
            let shape = if c == 1 && !weights.contains(&k) {
                vec![r]
            } else {
                vec![r, c]
            };
            let data: Vec<u8> = (0..r)
                .flat_map(|i| (0..c).flat_map(move |j| t[(i, j)].to_le_bytes()))
                .collect();
            (name.clone(), shape, data)
        })
        .collect();
    let ranges = [
        &norm.obs_min,
        &norm.obs_max,
        &norm.action_min,
        &norm.action_max,
    ];
    for (name, v) in NORMALIZATION_TENSORS.iter().zip(ranges) {
        bytes.push(((*name).to_owned(), vec![v.len()], le(v)));
    }
    let views = bytes
        .iter()
        .map(|(n, s, d)| {
            TensorView::new(safetensors::Dtype::F32, s.clone(), d).map(|v| (n.clone(), v))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| Error::Spec(e.to_string()))?;
    let config = serde_json::to_string(&net.config).map_err(|e| Error::Spec(e.to_string()))?;
    let meta: std::collections::HashMap<String, String> =
        conventions(net, config, opts).into_iter().collect();
    let out = safetensors::serialize(views, Some(meta)).map_err(|e| Error::Spec(e.to_string()))?;
    canonical_header(&out).map_err(|e| Error::Spec(e.to_string()))
}

/// `bytes` (a safetensors file) with its header rewritten in one canonical order:
/// `__metadata__` with its keys sorted, then the tensor entries (serde_json's map order,
/// which does not depend on hashing).
/// The safetensors crate writes the metadata map in hash order, which differs from run
/// to run; this makes an export a function of its inputs. The data is kept as it is.
pub fn canonical_header(
    bytes: &[u8],
) -> std::result::Result<Vec<u8>, safetensors::SafeTensorError> {
    use serde_json::{Map, Value};
    let (n, meta) = safetensors::SafeTensors::read_metadata(bytes)?;
    let mut header = Map::new();
    if let Some(m) = meta.metadata() {
        let sorted: std::collections::BTreeMap<&String, &String> = m.iter().collect();
        header.insert("__metadata__".to_owned(), serde_json::to_value(sorted)?);
    }
    for name in meta.offset_keys() {
        if let Some(info) = meta.info(&name) {
            header.insert(name, serde_json::to_value(info)?);
        }
    }
    let mut text = serde_json::to_vec(&Value::Object(header))?;
    // The data that follows starts 8-byte aligned, as the crate's own writer pads it.
    text.resize(text.len().next_multiple_of(8), b' ');
    let mut out = Vec::with_capacity(8 + text.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
}

#[cfg(test)]
mod safetensors_tests {
    use super::*;
    use crate::sdp::SdpConfig;

    #[test]
    fn safetensors_holds_every_tensor_row_major() {
        let mut cfg = SdpConfig::cpu_default(5, 2);
        (cfg.hidden, cfg.cond_hidden) = (8, 6);
        let mut ps = ParamSet::new();
        let net = Sdp::new(cfg, &mut ps, 1);
        let norm = Normalization {
            obs_min: vec![-1.0, -2.0, 0.0, 0.5, -3.0],
            obs_max: vec![1.0, 2.0, 1.0, 0.75, 3.0],
            action_min: vec![-0.5, -1.0],
            action_max: vec![0.5, 2.0],
        };
        let bytes =
            safetensors_bytes(&net, &ps, &norm, ExportOptions::default()).expect("serialize");
        let st = safetensors::SafeTensors::deserialize(&bytes).expect("parse");
        assert_eq!(st.len(), ps.tensors.len() + NORMALIZATION_TENSORS.len());
        let obs_max = st.tensor("normalization.obs_max").expect("obs_max");
        assert_eq!(obs_max.shape(), &[5]);
        assert_eq!(&obs_max.data()[12..16], &0.75f32.to_le_bytes());
        let act_min = st.tensor("normalization.action_min").expect("action_min");
        assert_eq!(act_min.shape(), &[2]);
        assert_eq!(&act_min.data()[4..8], &(-1.0f32).to_le_bytes());
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).expect("metadata");
        let meta = meta.metadata().clone().expect("metadata present");
        assert_eq!(meta.get("format").map(String::as_str), Some("pt"));
        for key in [
            "sdp_config",
            "input_order",
            "chunk_layout",
            "time_embedding",
            "activations",
            "spike_rule",
            "sampler",
            "normalization",
        ] {
            assert!(meta.get(key).is_some_and(|v| !v.is_empty()), "{key}");
        }
        assert!(meta["spike_rule"].contains("u >= threshold"));
        let w = st.tensor("input_proj.weight").expect("input_proj");
        assert_eq!(w.shape(), &[8, 2 * 4 + 32 + 64]);
        let m = &ps.tensors[net.linears[4].w];
        let at = |i: usize, j: usize| {
            let k = 4 * (i * m.ncols() + j);
            f32::from_le_bytes([
                w.data()[k],
                w.data()[k + 1],
                w.data()[k + 2],
                w.data()[k + 3],
            ])
        };
        assert_eq!(at(3, 17).to_bits(), m[(3, 17)].to_bits());
        assert_eq!(
            st.tensor("block1.fc2.norm.weight").expect("ln").shape(),
            &[8]
        );
    }
}
