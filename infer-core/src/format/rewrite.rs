//! Rewriting a validated blob into another one: its f32 tensors as a [`TensorSource`]
//! (so the writer can quantize the same network to other weight bits, `lsdppo sweep`),
//! and a header patch of the SDLI gate strength ψ (no tensor depends on it, so a blob
//! without f32 weights can take another ψ too). Not for producing blobs from a trainer
//! (see `writer`) or for validation (see `model`).

use crate::crc::crc32;
use crate::error::ModelError;
use crate::spec::MAX_LAYERS;
use crate::writer::{SourceTensor, TensorSource};

use super::header::{HEADER_LEN, write_header};
use super::layout::{ROW_MUL_BITS, TensorList};
use super::model::Model;
use super::{rd_f32, rd_u16};

/// The f32 copy of a validated model's tensors, in the layouts [`TensorSource`] asks for
/// (weights `[out][in]` row-major; the fine-tuned set from `MAX_LAYERS` on). Writing it
/// back with the model's own spec reproduces the blob byte for byte.
#[derive(Debug, Clone, Copy)]
pub struct F32Source<'m, 'a> {
    model: &'m Model<'a>,
}

impl<'a> Model<'a> {
    /// The f32 tensors as a writer source, or `None` when the blob carries no f32
    /// weights (a flight blob: its quantized weights cannot be re-quantized faithfully).
    pub fn f32_source(&self) -> Option<F32Source<'_, 'a>> {
        self.spec().has_f32.then_some(F32Source { model: self })
    }
}

impl TensorSource for F32Source<'_, '_> {
    fn get(&self, tensor: SourceTensor, i: usize) -> f32 {
        let m = self.model;
        let t = &m.tables;
        let at = |b: &[u8], j: usize| rd_f32(b, 4 * j).unwrap_or(0.0);
        let view = |l: usize| {
            if l >= MAX_LAYERS {
                &m.layers_ft[(l - MAX_LAYERS) % MAX_LAYERS]
            } else {
                &m.layers[l % MAX_LAYERS]
            }
        };
        match tensor {
            SourceTensor::ObsMin => at(t.obs_min, i),
            SourceTensor::ObsMax => at(t.obs_max, i),
            SourceTensor::ActMin => at(t.act_min, i),
            SourceTensor::ActMax => at(t.act_max, i),
            SourceTensor::Weight(l) => {
                let v = view(l);
                let g = v.geom;
                // Synaptic layers are stored input-major (the writer's inverse mapping).
                let stored = if g.synaptic && g.fan_in > 0 {
                    (i % g.fan_in) * g.fan_out + i / g.fan_in
                } else {
                    i
                };
                at(v.w_f32, stored)
            }
            SourceTensor::Bias(l) => at(view(l).b_f32, i),
            SourceTensor::LnGain(l) => at(view(l).ln_f32.0, i),
            SourceTensor::LnShift(l) => at(view(l).ln_f32.1, i),
        }
    }
}

/// Sets the SDLI gate strength ψ of the blob in `bytes` (header value and its Q16.16
/// copy, checksum resealed), leaving every tensor as it is. Errors when `bytes` is not a
/// valid blob, when the model has no SDLI, or when ψ is outside [0, 1].
pub fn set_sdli_psi(bytes: &mut [u8], psi: f32) -> Result<(), ModelError> {
    let (mut spec, total) = {
        let m = Model::from_bytes(bytes)?;
        (*m.spec(), m.bytes().len())
    };
    let Some(sdli) = spec.sdli.as_mut() else {
        return Err(ModelError::BadHeader("the model has no SDLI gate"));
    };
    sdli.psi = psi;
    spec.check()
        .map_err(|_| ModelError::BadHeader("SDLI psi must be in [0, 1]"))?;
    let count = TensorList::of(&spec).as_slice().len();
    write_header(&spec, count, total, &mut bytes[..HEADER_LEN]);
    let crc = crc32(&bytes[..total - 4]);
    bytes[total - 4..total].copy_from_slice(&crc.to_le_bytes());
    Model::from_bytes(bytes).map(|_| ())
}

/// Where one layer's weights sit in a blob: byte offsets of its f32 weights, quantized
/// weights and row fractional bits, with the geometry that maps an element to its row.
#[derive(Debug, Clone, Copy, Default)]
struct WeightPlace {
    f32_at: usize,
    q_at: usize,
    frac_at: usize,
    /// The row multipliers (8-bit blobs; `None` otherwise).
    mul_at: Option<usize>,
    len: usize,
    fan_in: usize,
    fan_out: usize,
    synaptic: bool,
}

/// Replaces every f32 weight of the blob in `bytes` by the value its quantized copy stands
/// for (q · 2^−frac of its output row, times the row's multiplier · 2^−7 in an 8-bit
/// blob; exact in f32), checksum resealed; the quantized
/// weights, biases and everything else stay. Afterwards the f32 path runs the fixed
/// path's weights, so a comparison of the two paths (`lsdppo crosscheck
/// --f32-on-weight-grid`) measures the fixed-point arithmetic alone, without the weight
/// rounding. Errors when `bytes` is not a valid blob or carries no f32 weights.
pub fn snap_f32_to_weight_grid(bytes: &mut [u8]) -> Result<(), ModelError> {
    let mut places = [WeightPlace::default(); 2 * MAX_LAYERS];
    let (bits8, n, total) = {
        let m = Model::from_bytes(bytes)?;
        if !m.spec().has_f32 {
            return Err(ModelError::BadHeader("the model carries no f32 weights"));
        }
        if m.spec().weight_bits == 32 {
            // Two i16 planes hold 31 significant bits per row, more than f32 has: there is
            // no coarser grid to put the f32 weights on.
            return Err(ModelError::BadHeader(
                "a 32-bit blob's weights are finer than f32: nothing to snap",
            ));
        }
        let base = bytes.as_ptr() as usize;
        let at = |s: &[u8]| (s.as_ptr() as usize).wrapping_sub(base);
        let count = m.spec().layer_count();
        let sets = m
            .layers
            .iter()
            .take(count)
            .chain(m.layers_ft.iter().take(count));
        let mut n = 0;
        for (p, v) in places.iter_mut().zip(sets) {
            *p = WeightPlace {
                f32_at: at(v.w_f32),
                q_at: at(v.w_q),
                frac_at: at(v.w_frac),
                mul_at: (!v.w_mul.is_empty()).then(|| at(v.w_mul)),
                len: v.w_f32.len() / 4,
                fan_in: v.geom.fan_in,
                fan_out: v.geom.fan_out,
                synaptic: v.geom.synaptic,
            };
            n += 1;
        }
        (m.spec().weight_bits == 8, n, m.bytes().len())
    };
    let size = if bits8 { 1 } else { 2 };
    for p in places.iter().take(n) {
        for i in 0..p.len {
            // The stored layouts: synaptic layers input-major, the others output-major.
            let o = if p.synaptic {
                i % p.fan_out.max(1)
            } else {
                i / p.fan_in.max(1)
            };
            let frac = bytes
                .get(p.frac_at + o)
                .map_or(0, |&f| u32::from(f))
                .min(24);
            let q = match bytes.get(p.q_at + size * i..p.q_at + size * (i + 1)) {
                Some([b]) => i32::from(*b as i8),
                Some([lo, hi]) => i32::from(i16::from_le_bytes([*lo, *hi])),
                _ => return Err(ModelError::BadHeader("weight tensor out of the blob")),
            };
            // q · m · 2^−(frac + 7) with a multiplier: |q · m| < 2^14, exact in f32.
            let v = match p.mul_at {
                Some(at) => {
                    let m = rd_u16(bytes, at + 2 * o).map_or(1, i32::from);
                    (q * m) as f32 / (1u64 << (frac + ROW_MUL_BITS)) as f32
                }
                None => q as f32 / (1u32 << frac) as f32,
            };
            let dst = bytes
                .get_mut(p.f32_at + 4 * i..p.f32_at + 4 * (i + 1))
                .ok_or(ModelError::BadHeader("weight tensor out of the blob"))?;
            dst.copy_from_slice(&v.to_le_bytes());
        }
    }
    let crc = crc32(&bytes[..total - 4]);
    bytes[total - 4..total].copy_from_slice(&crc.to_le_bytes());
    Model::from_bytes(bytes).map(|_| ())
}
