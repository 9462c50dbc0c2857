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
use super::layout::TensorList;
use super::model::Model;
use super::rd_f32;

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
