//! The blob writer: serialises a spec and f32 tensors into a caller-provided `&mut [u8]`,
//! quantizing weights, converting tables to Q16.16 and closing with the CRC. It lives
//! beside the reader so the format has one owner. Not for choosing weights (trainers
//! supply them through [`TensorSource`]) or for file I/O.

use crate::crc::crc32;
use crate::error::WriteError;
use crate::format::{
    DESCRIPTOR_LEN, DType, HEADER_LEN, MAX_WEIGHT_FRAC, SCHED_COLS, TensorKind, TensorList,
    TensorSlot, layout, to_q16, write_header,
};
use crate::schedule;
use crate::spec::ModelSpec;

/// The f32 tensors a trainer provides, element by element.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SourceTensor {
    /// Observation minimum per dimension (`obs_dim`).
    ObsMin,
    /// Observation maximum per dimension.
    ObsMax,
    /// Action minimum per dimension (`action_dim`).
    ActMin,
    /// Action maximum per dimension.
    ActMax,
    /// Weights of layer `l` in PyTorch layout `[out][in]`, row-major. Indices from
    /// `MAX_LAYERS` on are the fine-tuned set's layer `l − MAX_LAYERS` (only asked for when
    /// `ModelSpec::has_finetuned`); the same holds for the other layer tensors.
    Weight(usize),
    /// Bias of layer `l` (`fan_out`).
    Bias(usize),
    /// LayerNorm gain after layer `l` (`fan_out`; only for layers with LayerNorm).
    LnGain(usize),
    /// LayerNorm shift after layer `l`.
    LnShift(usize),
}

/// Where the writer reads f32 values: `get(t, i)` is element `i` of tensor `t`.
pub trait TensorSource {
    /// Element `index` of `tensor` (see [`SourceTensor`] for the layouts).
    fn get(&self, tensor: SourceTensor, index: usize) -> f32;
}

/// Bytes of the blob `spec` describes, or an error if the spec is out of range.
pub fn blob_len(spec: &ModelSpec) -> Result<usize, WriteError> {
    spec.check()?;
    Ok(layout(&TensorList::of(spec), |_, _| {}))
}

/// Fractional bits for weights of largest magnitude `max_abs` in `bits`-bit integers:
/// the most bits for which `max_abs · 2^frac` still fits (0 ..= 24).
pub fn weight_frac_bits(max_abs: f32, bits: u8) -> u32 {
    let qmax = if bits == 8 { 127.0 } else { 32767.0 };
    let mut frac = MAX_WEIGHT_FRAC;
    while frac > 0 && f64::from(max_abs) * f64::from(1u32 << frac) > qmax {
        frac -= 1;
    }
    frac
}

/// Writes the blob of `spec` with tensors from `src` into `out` and returns its length.
/// `out` must hold at least [`blob_len`] bytes; nothing past that length is touched.
pub fn write_blob(
    spec: &ModelSpec,
    src: &dyn TensorSource,
    out: &mut [u8],
) -> Result<usize, WriteError> {
    let needed = blob_len(spec)?;
    let got = out.len();
    let out = out
        .get_mut(..needed)
        .ok_or(WriteError::BufferTooSmall { needed, got })?;
    out.fill(0);
    let list = TensorList::of(spec);
    write_header(spec, list.as_slice().len(), needed, out);
    let mut result = Ok(());
    let mut idx = 0;
    layout(&list, |off, slot| {
        if result.is_ok() {
            result = write_tensor(spec, src, slot, off, idx, out);
        }
        idx += 1;
    });
    result?;
    let crc = crc32(&out[..needed - 4]);
    out[needed - 4..].copy_from_slice(&crc.to_le_bytes());
    Ok(needed)
}

/// Value `i` of a tensor kind, in f64, before quantization (`None`: the kind is a table
/// computed here rather than read from the source).
fn value(spec: &ModelSpec, src: &dyn TensorSource, kind: TensorKind, i: usize) -> f64 {
    let k = spec.k_steps as usize;
    let td = spec.time_dim as usize;
    let g = |t| f64::from(src.get(t, i));
    match kind {
        TensorKind::ObsMin | TensorKind::ObsMinQ => g(SourceTensor::ObsMin),
        TensorKind::ObsMax => g(SourceTensor::ObsMax),
        TensorKind::ActMin | TensorKind::ActMinQ => g(SourceTensor::ActMin),
        TensorKind::ActMax => g(SourceTensor::ActMax),
        TensorKind::ObsScaleQ => {
            let (lo, hi) = (
                f64::from(src.get(SourceTensor::ObsMin, i)),
                f64::from(src.get(SourceTensor::ObsMax, i)),
            );
            2.0 / (hi - lo + 1e-6)
        }
        TensorKind::ActScaleQ => {
            let (lo, hi) = (
                f64::from(src.get(SourceTensor::ActMin, i)),
                f64::from(src.get(SourceTensor::ActMax, i)),
            );
            (hi - lo + 1e-6) / 2.0
        }
        TensorKind::Sched | TensorKind::SchedQ => {
            schedule::sampler_row(i / SCHED_COLS, k, f64::from(spec.std_floor))[i % SCHED_COLS]
        }
        TensorKind::AlphaBar => schedule::alpha_bar(i, k),
        TensorKind::Beta => schedule::beta(i, k),
        TensorKind::TimeEmb | TensorKind::TimeEmbQ => schedule::time_embedding(i / td, td, i % td),
        TensorKind::Weight(l) | TensorKind::WeightQ(l) => {
            let geom = spec.layer(l as usize % crate::spec::MAX_LAYERS);
            // Synaptic layers are stored input-major: element i = (input j, output o).
            let torch_index = if geom.synaptic {
                (i % geom.fan_out) * geom.fan_in + i / geom.fan_out
            } else {
                i
            };
            f64::from(src.get(SourceTensor::Weight(l as usize), torch_index))
        }
        TensorKind::Bias(l) | TensorKind::BiasQ(l) => g(SourceTensor::Bias(l as usize)),
        TensorKind::LnGain(l) | TensorKind::LnGainQ(l) => g(SourceTensor::LnGain(l as usize)),
        TensorKind::LnShift(l) | TensorKind::LnShiftQ(l) => g(SourceTensor::LnShift(l as usize)),
    }
}

fn group_name(kind: TensorKind) -> &'static str {
    match kind {
        TensorKind::ObsMin | TensorKind::ObsMax | TensorKind::ObsMinQ | TensorKind::ObsScaleQ => {
            "observation normalization"
        }
        TensorKind::ActMin | TensorKind::ActMax | TensorKind::ActMinQ | TensorKind::ActScaleQ => {
            "action normalization"
        }
        TensorKind::Weight(_) | TensorKind::WeightQ(_) => "layer weights",
        TensorKind::Bias(_) | TensorKind::BiasQ(_) => "layer bias",
        _ => "LayerNorm parameters or tables",
    }
}

fn write_tensor(
    spec: &ModelSpec,
    src: &dyn TensorSource,
    slot: &TensorSlot,
    off: usize,
    idx: usize,
    out: &mut [u8],
) -> Result<(), WriteError> {
    let mut max_abs = 0.0f64;
    for i in 0..slot.len {
        let v = value(spec, src, slot.kind, i);
        if !v.is_finite() {
            return Err(WriteError::NonFinite(group_name(slot.kind)));
        }
        let bounded = matches!(
            slot.kind,
            TensorKind::Weight(_)
                | TensorKind::WeightQ(_)
                | TensorKind::ObsMin
                | TensorKind::ObsMax
                | TensorKind::ActMin
                | TensorKind::ActMax
        );
        if bounded && v.abs() > f64::from(crate::format::FIXED_RANGE) {
            return Err(WriteError::OutOfRange(group_name(slot.kind)));
        }
        max_abs = max_abs.max(v.abs());
    }
    let frac = match slot.kind {
        TensorKind::WeightQ(_) => weight_frac_bits(max_abs as f32, spec.weight_bits),
        _ => 0,
    };
    let d = HEADER_LEN + idx * DESCRIPTOR_LEN;
    out[d..d + 2].copy_from_slice(&slot.kind.id().to_le_bytes());
    out[d + 2] = slot.dtype.code();
    out[d + 3] = frac as u8;
    out[d + 4..d + 8].copy_from_slice(&(slot.len as u32).to_le_bytes());
    out[d + 8..d + 12].copy_from_slice(&(off as u32).to_le_bytes());
    let size = slot.dtype.size();
    let scale = f64::from(1u32 << frac);
    for i in 0..slot.len {
        let v = value(spec, src, slot.kind, i);
        let at = off + i * size;
        match slot.dtype {
            DType::F32 => out[at..at + 4].copy_from_slice(&(v as f32).to_le_bytes()),
            DType::I32 => out[at..at + 4].copy_from_slice(&to_q16(v).to_le_bytes()),
            DType::I16 => {
                let q = libm::round(v * scale).clamp(-32767.0, 32767.0) as i16;
                out[at..at + 2].copy_from_slice(&q.to_le_bytes());
            }
            DType::I8 => out[at] = (libm::round(v * scale).clamp(-127.0, 127.0) as i8) as u8,
        }
    }
    Ok(())
}
