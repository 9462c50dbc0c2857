//! The blob writer: serialises a spec and f32 tensors into a caller-provided `&mut [u8]`,
//! quantizing weights row by row, converting tables to their fixed-point formats (Q8.24
//! inside the network, Q16.16 for raw-unit bounds, scaled tables with their own
//! fractional bits) and closing with the CRC. It lives
//! beside the reader so the format has one owner. Not for choosing weights (trainers
//! supply them through [`TensorSource`]) or for file I/O.

use crate::crc::crc32;
use crate::error::WriteError;
use crate::format::{
    DESCRIPTOR_LEN, DType, HEADER_LEN, MAX_ROW_MUL, MAX_TABLE_FRAC, MAX_WEIGHT_FRAC, ROW_MUL_BITS,
    SCHED_COLS, TensorKind, TensorList, TensorSlot, layout, to_q, write_header,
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

/// Fractional bits for one output row of weights of largest magnitude `max_abs` in
/// `bits`-bit integers: the most bits for which `max_abs · 2^frac` still fits (0 ..= 24).
/// (A 32-bit blob's first plane is i16: the rule of 16.)
pub fn weight_frac_bits(max_abs: f32, bits: u8) -> u32 {
    let qmax = weight_qmax(bits);
    let mut frac = MAX_WEIGHT_FRAC;
    while frac > 0 && f64::from(max_abs) * f64::from(1u32 << frac) > qmax {
        frac -= 1;
    }
    frac
}

/// The multiplier of an 8-bit row of largest magnitude `max_abs` with `frac` fractional
/// bits (see [`weight_frac_bits`]): the smallest m in 1 ..= 128 with
/// `max_abs · 2^(frac + 7) / m ≤ 127`, so that the row's largest weight lands on the edge
/// of the i8 range instead of anywhere in its upper half (an all-zero row takes 128).
pub fn row_mul(max_abs: f64, frac: u32) -> u16 {
    if max_abs <= 0.0 {
        return MAX_ROW_MUL;
    }
    let scaled = max_abs * libm::ldexp(1.0, (frac + ROW_MUL_BITS) as i32);
    libm::ceil(scaled / 127.0).clamp(1.0, f64::from(MAX_ROW_MUL)) as u16
}

/// The factor an 8-bit row's weights are multiplied by before rounding: 2^(frac + 7) / m.
pub(crate) fn row_scale8(frac: u32, mul: u16) -> f64 {
    libm::ldexp(1.0, (frac.min(MAX_WEIGHT_FRAC) + ROW_MUL_BITS) as i32) / f64::from(mul.max(1))
}

/// Fractional bits of a scaled table entry (or table) of largest magnitude `max_abs` in
/// an i32: the most bits (0 ..= 30) for which its rounding still fits.
pub fn table_frac_bits(max_abs: f64) -> u32 {
    let mut frac = MAX_TABLE_FRAC;
    while frac > 0 && libm::round(max_abs * f64::from(1u32 << frac)) > f64::from(i32::MAX) {
        frac -= 1;
    }
    frac
}

/// Largest |value| (exclusive) of a bias, LayerNorm parameter or other value the fixed
/// path holds in Q8.24.
pub const VALUE_RANGE: f64 = 128.0;

/// The largest |weight| of output `o` of layer `l` (PyTorch layout `[out][in]`).
fn row_max(spec: &ModelSpec, src: &dyn TensorSource, l: usize, o: usize) -> f64 {
    let n = spec.layer(l % crate::spec::MAX_LAYERS).fan_in;
    (0..n).fold(0.0f64, |m, j| {
        m.max(f64::from(src.get(SourceTensor::Weight(l), o * n + j)).abs())
    })
}

/// The observation scale 2/(max − min + 10⁻⁶) of the range [`lo`, `hi`].
pub(crate) fn obs_scale_of(lo: f64, hi: f64) -> f64 {
    2.0 / (hi - lo + 1e-6)
}

/// The observation scale of dimension `i`.
fn obs_scale(src: &dyn TensorSource, i: usize) -> f64 {
    obs_scale_of(
        f64::from(src.get(SourceTensor::ObsMin, i)),
        f64::from(src.get(SourceTensor::ObsMax, i)),
    )
}

/// Largest |quantized weight| of a `bits`-bit blob (its first plane's, for 32).
pub(crate) fn weight_qmax(bits: u8) -> f64 {
    if bits == 8 { 127.0 } else { 32767.0 }
}

/// The quantized weight of `v` in a row scaled by `scale` (= 2^frac_o): round(v·scale),
/// saturated at ±`qmax`.
pub(crate) fn quantize_weight(v: f64, scale: f64, qmax: f64) -> i32 {
    libm::round(v * scale).clamp(-qmax, qmax) as i32
}

/// The residual plane's entry of weight `v` in a row scaled by `scale` (= 2^frac_o): the
/// i16 rounding q = round(v·scale) leaves r = v·scale − q (|r| ≤ ½ inside the i16 range),
/// stored as round(r·2¹⁵) (|·| ≤ 2¹⁴).
pub(crate) fn weight_residual(v: f64, scale: f64) -> i32 {
    let q = f64::from(quantize_weight(v, scale, 32767.0));
    libm::round((v * scale - q) * 32768.0).clamp(-32767.0, 32767.0) as i32
}

/// The Q16.16 rounding of the observation minimum `lo` (with maximum `hi`) in normalised
/// units, (lo − lo_q)·scale_q with the stored scale: what the fixed path subtracts after
/// (x − lo_q)·scale_q so that the result is (x − lo)·scale_q.
pub(crate) fn obs_offset(lo: f64, hi: f64) -> f64 {
    let scale = obs_scale_of(lo, hi);
    let frac = table_frac_bits(scale);
    let scale_q = f64::from(to_q(scale, frac)) / libm::ldexp(1.0, frac as i32);
    let lo_q = f64::from(to_q(lo, 16)) / 65536.0;
    (lo - lo_q) * scale_q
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
    // Where the row fractional bits (and, 8-bit, the row multipliers) of the layer being
    // written start: `WeightFracQ(l)` and `WeightMulQ(l)` precede `WeightQ(l)`, which
    // reads them back.
    let mut rows = RowsAt::default();
    layout(&list, |off, slot| {
        match slot.kind {
            TensorKind::WeightFracQ(_) => {
                rows = RowsAt {
                    frac: off,
                    mul: None,
                }
            }
            TensorKind::WeightMulQ(_) => rows.mul = Some(off),
            _ => {}
        }
        if result.is_ok() {
            result = write_tensor(spec, src, slot, (off, rows), idx, out);
        }
        idx += 1;
    });
    result?;
    let crc = crc32(&out[..needed - 4]);
    out[needed - 4..].copy_from_slice(&crc.to_le_bytes());
    Ok(needed)
}

/// Where the row parameters of the layer being written sit in the blob.
#[derive(Debug, Clone, Copy, Default)]
struct RowsAt {
    /// The layer's `WeightFracQ`.
    frac: usize,
    /// The layer's `WeightMulQ` (8-bit blobs).
    mul: Option<usize>,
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
        TensorKind::ObsScaleQ => obs_scale(src, i),
        TensorKind::ObsScaleFracQ => f64::from(table_frac_bits(obs_scale(src, i))),
        TensorKind::ObsOffsetQ => obs_offset(
            f64::from(src.get(SourceTensor::ObsMin, i)),
            f64::from(src.get(SourceTensor::ObsMax, i)),
        ),
        TensorKind::WeightFracQ(l) => f64::from(weight_frac_bits(
            row_max(spec, src, l as usize, i) as f32,
            spec.weight_bits,
        )),
        TensorKind::WeightMulQ(l) => {
            let max_abs = row_max(spec, src, l as usize, i);
            f64::from(row_mul(max_abs, weight_frac_bits(max_abs as f32, 8)))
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
        TensorKind::Weight(l) | TensorKind::WeightQ(l) | TensorKind::WeightLoQ(l) => {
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
        TensorKind::ObsMin
        | TensorKind::ObsMax
        | TensorKind::ObsMinQ
        | TensorKind::ObsScaleQ
        | TensorKind::ObsOffsetQ => "observation normalization",
        TensorKind::ActMin | TensorKind::ActMax | TensorKind::ActMinQ | TensorKind::ActScaleQ => {
            "action normalization"
        }
        TensorKind::Weight(_) | TensorKind::WeightQ(_) | TensorKind::WeightLoQ(_) => {
            "layer weights"
        }
        TensorKind::Bias(_) | TensorKind::BiasQ(_) => "layer bias",
        TensorKind::WeightFracQ(_) | TensorKind::WeightMulQ(_) => "layer weights",
        _ => "LayerNorm parameters or tables",
    }
}

/// The output neuron of element `i` of layer tensor `kind` in its stored layout.
fn output_of(spec: &ModelSpec, kind: TensorKind, i: usize) -> usize {
    let l = match kind {
        TensorKind::WeightQ(l) | TensorKind::WeightLoQ(l) => l as usize,
        _ => return i,
    };
    let g = spec.layer(l % crate::spec::MAX_LAYERS);
    if g.synaptic {
        i % g.fan_out.max(1)
    } else {
        i / g.fan_in.max(1)
    }
}

/// Fractional bits the I32 tensor `kind` stores element `i` with (`table`: the tensor's
/// own count, for the sampler rows).
fn i32_frac(kind: TensorKind, src: &dyn TensorSource, i: usize, table: u32) -> u32 {
    match kind {
        TensorKind::ObsMinQ | TensorKind::ActMinQ | TensorKind::ActScaleQ => 16,
        TensorKind::ObsScaleQ => table_frac_bits(obs_scale(src, i)),
        TensorKind::SchedQ => table,
        _ => crate::fixed_math::FRAC,
    }
}

fn write_tensor(
    spec: &ModelSpec,
    src: &dyn TensorSource,
    slot: &TensorSlot,
    (off, rows): (usize, RowsAt),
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
                | TensorKind::WeightLoQ(_)
                | TensorKind::ObsMin
                | TensorKind::ObsMax
                | TensorKind::ActMin
                | TensorKind::ActMax
        );
        if bounded && v.abs() > f64::from(crate::format::FIXED_RANGE) {
            return Err(WriteError::OutOfRange(group_name(slot.kind)));
        }
        let q24 = matches!(
            slot.kind,
            TensorKind::Bias(_)
                | TensorKind::LnGain(_)
                | TensorKind::LnShift(_)
                | TensorKind::BiasQ(_)
                | TensorKind::LnGainQ(_)
                | TensorKind::LnShiftQ(_)
        );
        if q24 && v.abs() >= VALUE_RANGE {
            return Err(WriteError::OutOfRange(group_name(slot.kind)));
        }
        max_abs = max_abs.max(v.abs());
    }
    let frac = match slot.kind {
        TensorKind::SchedQ => table_frac_bits(max_abs),
        _ => 0,
    };
    let d = HEADER_LEN + idx * DESCRIPTOR_LEN;
    out[d..d + 2].copy_from_slice(&slot.kind.id().to_le_bytes());
    out[d + 2] = slot.dtype.code();
    out[d + 3] = frac as u8;
    out[d + 4..d + 8].copy_from_slice(&(slot.len as u32).to_le_bytes());
    out[d + 8..d + 12].copy_from_slice(&(off as u32).to_le_bytes());
    let size = slot.dtype.size();
    let is_weight = matches!(slot.kind, TensorKind::WeightQ(_));
    let is_residual = matches!(slot.kind, TensorKind::WeightLoQ(_));
    let is_mul = matches!(slot.kind, TensorKind::WeightMulQ(_));
    for i in 0..slot.len {
        let v = value(spec, src, slot.kind, i);
        let at = off + i * size;
        // A quantized weight takes the fractional bits (and the multiplier) of its output
        // row, written just before this tensor.
        let o = output_of(spec, slot.kind, i);
        let row_f = u32::from(out.get(rows.frac + o).copied().unwrap_or(0)).min(MAX_WEIGHT_FRAC);
        let row_frac = || f64::from(1u32 << row_f);
        let row8 = || {
            let m = rows
                .mul
                .and_then(|at| crate::format::rd_u16(out, at + 2 * o))
                .unwrap_or(MAX_ROW_MUL);
            row_scale8(row_f, m)
        };
        match slot.dtype {
            DType::F32 => out[at..at + 4].copy_from_slice(&(v as f32).to_le_bytes()),
            DType::I32 => {
                let q = to_q(v, i32_frac(slot.kind, src, i, frac));
                out[at..at + 4].copy_from_slice(&q.to_le_bytes());
            }
            DType::I16 if is_residual => {
                let q = weight_residual(v, row_frac()) as i16;
                out[at..at + 2].copy_from_slice(&q.to_le_bytes());
            }
            DType::I16 if is_mul => out[at..at + 2].copy_from_slice(&(v as u16).to_le_bytes()),
            DType::I16 => {
                let q = quantize_weight(v, row_frac(), 32767.0) as i16;
                out[at..at + 2].copy_from_slice(&q.to_le_bytes());
            }
            DType::I8 if is_weight => {
                let q = quantize_weight(v, row8(), 127.0) as i8;
                out[at] = q as u8;
            }
            // The fractional-bit tensors: small non-negative integers.
            DType::I8 => out[at] = v as u8,
        }
    }
    Ok(())
}
