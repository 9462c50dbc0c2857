//! The validated model: [`Model::from_bytes`] checks a blob once — lengths, checksum,
//! header, every descriptor against the layout tables, every stored value — and keeps
//! borrowed views of its tensors ([`LayerView`] and the tables) for the kernels. Not for
//! the byte layout itself (see `layout` and `header`) or for running the network (see
//! `forward`).

use crate::crc::crc32;
use crate::error::{ModelError, WriteError};
use crate::spec::{LayerGeom, MAX_LAYERS, ModelSpec};

use super::agree;
use super::header::{FORMAT_VERSION, FixedParams, HEADER_LEN, MAGIC, parse_header, version_for};
use super::layout::{
    DESCRIPTOR_LEN, MAX_ROW_MUL, MAX_TABLE_FRAC, MAX_WEIGHT_FRAC, TensorKind, TensorList,
    TensorSlot, layout,
};
use super::{Q, rd_f32, rd_u16, rd_u32};

/// The weights and parameters of one layer, borrowed from the blob.
#[derive(Debug, Clone, Copy, Default)]
pub struct LayerView<'a> {
    /// Fan-in, fan-out and what follows the layer.
    pub geom: LayerGeom,
    /// f32 weights (empty when the blob has none).
    pub w_f32: &'a [u8],
    /// f32 bias.
    pub b_f32: &'a [u8],
    /// LayerNorm gain and shift, f32 (empty without LayerNorm).
    pub ln_f32: (&'a [u8], &'a [u8]),
    /// Quantized weights (i8 or i16 little-endian).
    pub w_q: &'a [u8],
    /// The residual plane of a 32-bit blob (i16; empty otherwise).
    pub w_lo: &'a [u8],
    /// Fractional bits of each output row of `w_q` (one byte per output, 0 ..= 24).
    pub w_frac: &'a [u8],
    /// The multiplier of each output row of an 8-bit blob (i16 little-endian, 1 ..= 128;
    /// empty in 16- and 32-bit blobs): row o's weights are q · m_o · 2^−(frac_o + 7).
    pub w_mul: &'a [u8],
    /// Q8.24 bias.
    pub b_q: &'a [u8],
    /// LayerNorm gain and shift, Q8.24.
    pub ln_q: (&'a [u8], &'a [u8]),
}

impl LayerView<'_> {
    /// The multiplier of output row `o` in an 8-bit blob (validated 1 ..= 128), `None` in
    /// 16- and 32-bit blobs, whose rows have none.
    #[inline]
    pub fn row_mul(&self, o: usize) -> Option<u16> {
        rd_u16(self.w_mul, 2 * o)
    }
}

/// A validated model: the header values and borrowed views of every tensor.
#[derive(Debug, Clone, Copy)]
pub struct Model<'a> {
    spec: ModelSpec,
    pub(crate) fixed: FixedParams,
    bytes: &'a [u8],
    pub(crate) tables: Tables<'a>,
    pub(crate) layers: [LayerView<'a>; MAX_LAYERS],
    /// The fine-tuned set (equal to `layers` when the blob has none).
    pub(crate) layers_ft: [LayerView<'a>; MAX_LAYERS],
}

/// The non-layer tensors, borrowed.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Tables<'a> {
    pub(crate) obs_min: &'a [u8],
    pub(crate) obs_max: &'a [u8],
    pub(crate) act_min: &'a [u8],
    pub(crate) act_max: &'a [u8],
    pub(crate) sched: &'a [u8],
    pub(crate) temb: &'a [u8],
    pub(crate) obs_min_q: &'a [u8],
    pub(crate) obs_scale_q: &'a [u8],
    pub(crate) obs_scale_frac: &'a [u8],
    pub(crate) obs_offset_q: &'a [u8],
    pub(crate) act_min_q: &'a [u8],
    pub(crate) act_scale_q: &'a [u8],
    pub(crate) sched_q: &'a [u8],
    /// Fractional bits of every entry of `sched_q`.
    pub(crate) sched_frac: u32,
    pub(crate) temb_q: &'a [u8],
}

impl<'a> Model<'a> {
    /// Validates `bytes` once — magic, version, lengths, checksum, header ranges, every
    /// tensor descriptor and every stored value — and borrows the tensors without copying.
    /// Bytes after the stated total length (flash padding) are ignored.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Self, ModelError> {
        if bytes.len() < HEADER_LEN + 4 {
            return Err(ModelError::Truncated("shorter than the 128-byte header"));
        }
        if bytes[..8] != MAGIC {
            return Err(ModelError::BadMagic);
        }
        let version = rd_u16(bytes, 8).unwrap_or(0);
        if !(3..=FORMAT_VERSION).contains(&version) {
            return Err(ModelError::UnsupportedVersion(version));
        }
        if rd_u16(bytes, 10) != Some(HEADER_LEN as u16) {
            return Err(ModelError::BadHeader("header length is not 128"));
        }
        let total = rd_u32(bytes, 12).unwrap_or(0) as usize;
        if total > bytes.len() {
            return Err(ModelError::Truncated(
                "fewer bytes than the header's total length",
            ));
        }
        if total < HEADER_LEN + 4 {
            return Err(ModelError::BadHeader(
                "total length smaller than the header",
            ));
        }
        let bytes = &bytes[..total];
        let (body, crc) = bytes.split_at(total - 4);
        if rd_u32(crc, 0) != Some(crc32(body)) {
            return Err(ModelError::ChecksumMismatch);
        }
        let spec = parse_header(bytes)?;
        if version != version_for(&spec) {
            return Err(ModelError::UnsupportedVersion(version));
        }
        spec.check().map_err(|e| match e {
            WriteError::BadSpec(what) => ModelError::BadHeader(what),
            _ => ModelError::BadHeader("spec"),
        })?;
        let list = TensorList::of(&spec);
        let count = rd_u16(bytes, 46).unwrap_or(0) as usize;
        if count != list.as_slice().len() {
            return Err(ModelError::BadTensor(
                "tensor count does not match the header's model shape",
            ));
        }
        let fixed = FixedParams::parse(bytes).ok_or(ModelError::Truncated("header"))?;
        if fixed != FixedParams::of(&spec) {
            return Err(ModelError::BadHeader(
                "fixed-point constants disagree with their f32 values",
            ));
        }
        let mut model = Self {
            spec,
            fixed,
            bytes,
            tables: Tables::default(),
            layers: [LayerView::default(); MAX_LAYERS],
            layers_ft: [LayerView::default(); MAX_LAYERS],
        };
        for i in 0..spec.layer_count() {
            model.layers[i].geom = spec.layer(i);
            model.layers_ft[i].geom = spec.layer(i);
        }
        let expected_total = layout(&list, |_, _| {});
        if expected_total != total {
            return Err(ModelError::BadTensor(
                "total length does not match the tensor layout",
            ));
        }
        let mut err = None;
        let mut idx = 0;
        layout(&list, |off, slot| {
            if err.is_none() {
                err = model.bind(idx, off, slot).err();
            }
            idx += 1;
        });
        if let Some(e) = err {
            return Err(e);
        }
        if !spec.has_finetuned {
            model.layers_ft = model.layers;
        }
        model.check_values()?;
        Ok(model)
    }

    /// Checks descriptor `idx` against the expected `slot` at offset `off` and binds it.
    fn bind(&mut self, idx: usize, off: usize, slot: &TensorSlot) -> Result<(), ModelError> {
        let d = HEADER_LEN + idx * DESCRIPTOR_LEN;
        let b = self.bytes;
        let id = rd_u16(b, d).ok_or(ModelError::Truncated("tensor table"))?;
        let dtype = *b.get(d + 2).ok_or(ModelError::Truncated("tensor table"))?;
        let frac = u32::from(*b.get(d + 3).ok_or(ModelError::Truncated("tensor table"))?);
        let len = rd_u32(b, d + 4).ok_or(ModelError::Truncated("tensor table"))? as usize;
        let at = rd_u32(b, d + 8).ok_or(ModelError::Truncated("tensor table"))? as usize;
        let reserved = rd_u32(b, d + 12).ok_or(ModelError::Truncated("tensor table"))?;
        if id != slot.kind.id() {
            return Err(ModelError::BadTensor("tensor id out of order"));
        }
        if dtype != slot.dtype.code() {
            return Err(ModelError::BadTensor("tensor dtype"));
        }
        if len != slot.len {
            return Err(ModelError::BadTensor(
                "tensor length does not match the header's dimensions",
            ));
        }
        if at != off {
            return Err(ModelError::BadTensor(
                "tensor offset is not the canonical aligned offset",
            ));
        }
        if reserved != 0 {
            return Err(ModelError::BadTensor(
                "reserved descriptor bytes are not zero",
            ));
        }
        let is_sched_q = matches!(slot.kind, TensorKind::SchedQ);
        if (is_sched_q && frac > MAX_TABLE_FRAC) || (!is_sched_q && frac != 0) {
            return Err(ModelError::BadValue("fractional bits of a tensor"));
        }
        let data = b
            .get(at..at + len * slot.dtype.size())
            .ok_or(ModelError::Truncated("tensor data"))?;
        let t = &mut self.tables;
        let (layers, layer): (&mut [LayerView<'a>; MAX_LAYERS], usize) = match slot.kind {
            TensorKind::Weight(l)
            | TensorKind::Bias(l)
            | TensorKind::WeightFracQ(l)
            | TensorKind::WeightMulQ(l)
            | TensorKind::WeightQ(l)
            | TensorKind::WeightLoQ(l)
            | TensorKind::BiasQ(l)
            | TensorKind::LnGain(l)
            | TensorKind::LnShift(l)
            | TensorKind::LnGainQ(l)
            | TensorKind::LnShiftQ(l) => {
                let l = l as usize;
                if l >= MAX_LAYERS {
                    (&mut self.layers_ft, l - MAX_LAYERS)
                } else {
                    (&mut self.layers, l)
                }
            }
            _ => (&mut self.layers, 0),
        };
        let layer = |_: u8| layer;
        match slot.kind {
            TensorKind::ObsMin => t.obs_min = data,
            TensorKind::ObsMax => t.obs_max = data,
            TensorKind::ActMin => t.act_min = data,
            TensorKind::ActMax => t.act_max = data,
            TensorKind::Sched => t.sched = data,
            TensorKind::AlphaBar | TensorKind::Beta => {}
            TensorKind::TimeEmb => t.temb = data,
            TensorKind::ObsMinQ => t.obs_min_q = data,
            TensorKind::ObsScaleQ => t.obs_scale_q = data,
            TensorKind::ActMinQ => t.act_min_q = data,
            TensorKind::ActScaleQ => t.act_scale_q = data,
            TensorKind::SchedQ => {
                t.sched_q = data;
                t.sched_frac = frac;
            }
            TensorKind::TimeEmbQ => t.temb_q = data,
            TensorKind::ObsScaleFracQ => t.obs_scale_frac = data,
            TensorKind::ObsOffsetQ => t.obs_offset_q = data,
            TensorKind::Weight(l) => layers[layer(l)].w_f32 = data,
            TensorKind::Bias(l) => layers[layer(l)].b_f32 = data,
            TensorKind::WeightFracQ(l) => layers[layer(l)].w_frac = data,
            TensorKind::WeightMulQ(l) => layers[layer(l)].w_mul = data,
            TensorKind::WeightQ(l) => layers[layer(l)].w_q = data,
            TensorKind::WeightLoQ(l) => layers[layer(l)].w_lo = data,
            TensorKind::BiasQ(l) => layers[layer(l)].b_q = data,
            TensorKind::LnGain(l) => layers[layer(l)].ln_f32.0 = data,
            TensorKind::LnShift(l) => layers[layer(l)].ln_f32.1 = data,
            TensorKind::LnGainQ(l) => layers[layer(l)].ln_q.0 = data,
            TensorKind::LnShiftQ(l) => layers[layer(l)].ln_q.1 = data,
        }
        Ok(())
    }

    /// Value ranges: floats finite, normalization ranges ordered, fractional-bit counts
    /// in range (so every shift of the fixed path is defined), scales positive.
    fn check_values(&self) -> Result<(), ModelError> {
        let finite = |b: &[u8]| {
            b.chunks_exact(4)
                .all(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite())
        };
        let t = &self.tables;
        let f32_tables = [t.obs_min, t.obs_max, t.act_min, t.act_max, t.sched, t.temb];
        if !f32_tables.iter().all(|b| finite(b)) {
            return Err(ModelError::BadValue(
                "non-finite value in a normalization or schedule table",
            ));
        }
        let n = self.spec.layer_count();
        for layer in self.layers[..n].iter().chain(&self.layers_ft[..n]) {
            if ![layer.w_f32, layer.b_f32, layer.ln_f32.0, layer.ln_f32.1]
                .iter()
                .all(|b| finite(b))
            {
                return Err(ModelError::BadValue("non-finite f32 weight"));
            }
        }
        let ordered = |lo: &[u8], hi: &[u8]| {
            lo.chunks_exact(4).zip(hi.chunks_exact(4)).all(|(a, b)| {
                f32::from_le_bytes([a[0], a[1], a[2], a[3]])
                    <= f32::from_le_bytes([b[0], b[1], b[2], b[3]])
            })
        };
        if !ordered(t.obs_min, t.obs_max) || !ordered(t.act_min, t.act_max) {
            return Err(ModelError::BadValue("normalization minimum above maximum"));
        }
        let q_all = |b: &[u8], ok: fn(i32) -> bool| {
            b.chunks_exact(4)
                .all(|c| ok(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
        };
        let fracs_in = |b: &[u8], max: u32| b.iter().all(|&f| u32::from(f) <= max);
        let rows_ok = self.layers[..n]
            .iter()
            .chain(&self.layers_ft[..n])
            .all(|l| fracs_in(l.w_frac, MAX_WEIGHT_FRAC));
        if !rows_ok || !fracs_in(t.obs_scale_frac, MAX_TABLE_FRAC) {
            return Err(ModelError::BadValue("fractional bits of a row or a scale"));
        }
        let muls_ok = self.layers[..n]
            .iter()
            .chain(&self.layers_ft[..n])
            .all(|l| {
                l.w_mul
                    .chunks_exact(2)
                    .all(|c| (1..=MAX_ROW_MUL).contains(&u16::from_le_bytes([c[0], c[1]])))
            });
        if !muls_ok {
            return Err(ModelError::BadValue("row multiplier outside 1 ..= 128"));
        }
        if !q_all(t.obs_scale_q, |v| v > 0) || !q_all(t.act_scale_q, |v| v >= 0) {
            return Err(ModelError::BadValue("normalization scale not positive"));
        }
        if !q_all(t.temb_q, |v| v.unsigned_abs() <= 1 << Q) {
            return Err(ModelError::BadValue("time embedding beyond ±1"));
        }
        agree::check_normalisation(t)?;
        agree::check_schedule(&self.spec, t)?;
        let sets = if self.spec.has_finetuned { 2 } else { 1 };
        for layer in [&self.layers[..n], &self.layers_ft[..n]][..sets]
            .iter()
            .copied()
            .flatten()
        {
            agree::check_layer(layer, self.spec.weight_bits)?;
        }
        Ok(())
    }

    /// The header values.
    pub const fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    /// The validated bytes (up to the stated total length).
    pub const fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// The observation normalisation range (min, max) of dimension `i` stored in the blob.
    pub fn obs_bounds(&self, i: usize) -> Option<(f32, f32)> {
        Some((
            rd_f32(self.tables.obs_min, 4 * i)?,
            rd_f32(self.tables.obs_max, 4 * i)?,
        ))
    }

    /// The action normalisation range (min, max) of action dimension `i`.
    pub fn action_bounds(&self, i: usize) -> Option<(f32, f32)> {
        Some((
            rd_f32(self.tables.act_min, 4 * i)?,
            rd_f32(self.tables.act_max, 4 * i)?,
        ))
    }

    /// Layer `l` of the base set, or of the fine-tuned set for `l ≥ MAX_LAYERS` (the base
    /// set again when the blob has none). `l` comes from the validated layer count.
    pub(crate) fn layer_view(&self, l: usize) -> &LayerView<'a> {
        if l >= MAX_LAYERS {
            &self.layers_ft[(l - MAX_LAYERS) % MAX_LAYERS]
        } else {
            &self.layers[l]
        }
    }

    /// View of weighted layer `i` (see [`ModelSpec::layer`]); `None` past the last layer.
    pub fn layer(&self, i: usize) -> Option<&LayerView<'a>> {
        self.layers.get(..self.spec.layer_count())?.get(i)
    }
}
