//! The model blob: its byte layout, the list of tensors a spec implies, and the one-time
//! validation that turns `&[u8]` into a [`Model`] borrowing its weights. The layout is
//! documented byte by byte in the crate docs ("The model blob"). Not for running the
//! network (see `forward`) or producing blobs (see `writer`, which uses the same tables).

use crate::crc::crc32;
use crate::error::{ModelError, WriteError};
use crate::spec::{LayerGeom, MAX_LAYERS, ModelKind, ModelSpec, SdliParams};

/// The first eight bytes of every blob.
pub const MAGIC: [u8; 8] = *b"LSDPMODL";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u16 = 1;
/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 128;
/// Bytes of one tensor descriptor.
pub const DESCRIPTOR_LEN: usize = 16;
/// Alignment of every tensor's first byte (from the blob start).
pub const TENSOR_ALIGN: usize = 16;
/// Fractional bits of every Q16.16 value (activations, biases, tables).
pub const Q: u32 = 16;

/// Element type of a stored tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// IEEE-754 binary32, little-endian.
    F32,
    /// Two's-complement 8-bit.
    I8,
    /// Two's-complement 16-bit, little-endian.
    I16,
    /// Two's-complement 32-bit, little-endian (Q16.16 unless stated).
    I32,
}

impl DType {
    /// The code stored in a descriptor.
    pub const fn code(self) -> u8 {
        match self {
            Self::F32 => 0,
            Self::I8 => 1,
            Self::I16 => 2,
            Self::I32 => 3,
        }
    }
    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            Self::F32 | Self::I32 => 4,
            Self::I8 => 1,
            Self::I16 => 2,
        }
    }
}

/// What a tensor holds; `id()` is the 16-bit code stored in its descriptor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TensorKind {
    /// Observation minimum per dimension (f32).
    ObsMin,
    /// Observation maximum per dimension (f32).
    ObsMax,
    /// Action minimum per dimension (f32).
    ActMin,
    /// Action maximum per dimension (f32).
    ActMax,
    /// Sampler coefficients per step, `[K][5]` = (√(1/ᾱ_t), √(1/ᾱ_t − 1), μ-coefficient of
    /// x0, μ-coefficient of x_t, noise std) (f32).
    Sched,
    /// ᾱ_t per step (f32, informational).
    AlphaBar,
    /// β_t per step (f32, informational).
    Beta,
    /// Sinusoidal embedding of k = 0..K−1, `[K][time_dim]` (f32).
    TimeEmb,
    /// Observation minimum, Q16.16.
    ObsMinQ,
    /// 2 / (max − min + 1e-6) per observation dimension, Q16.16 (saturated).
    ObsScaleQ,
    /// Action minimum, Q16.16.
    ActMinQ,
    /// (max − min + 1e-6) / 2 per action dimension, Q16.16.
    ActScaleQ,
    /// [`TensorKind::Sched`] in Q16.16.
    SchedQ,
    /// [`TensorKind::TimeEmb`] in Q16.16.
    TimeEmbQ,
    /// Layer weights, f32, `[out][in]` (dense) or `[in][out]` (synaptic).
    Weight(u8),
    /// Layer bias, f32.
    Bias(u8),
    /// Layer weights quantized (i8/i16, `frac` fractional bits), same layout as f32.
    WeightQ(u8),
    /// Layer bias, Q16.16.
    BiasQ(u8),
    /// LayerNorm gain after layer, f32.
    LnGain(u8),
    /// LayerNorm shift after layer, f32.
    LnShift(u8),
    /// LayerNorm gain, Q16.16.
    LnGainQ(u8),
    /// LayerNorm shift, Q16.16.
    LnShiftQ(u8),
}

impl TensorKind {
    /// The 16-bit id stored in the descriptor.
    pub const fn id(self) -> u16 {
        const fn layer(l: u8, j: u16) -> u16 {
            0x1000 | ((l as u16) << 4) | j
        }
        match self {
            Self::ObsMin => 0x01,
            Self::ObsMax => 0x02,
            Self::ActMin => 0x03,
            Self::ActMax => 0x04,
            Self::Sched => 0x05,
            Self::AlphaBar => 0x06,
            Self::Beta => 0x07,
            Self::TimeEmb => 0x08,
            Self::ObsMinQ => 0x11,
            Self::ObsScaleQ => 0x12,
            Self::ActMinQ => 0x13,
            Self::ActScaleQ => 0x14,
            Self::SchedQ => 0x15,
            Self::TimeEmbQ => 0x18,
            Self::Weight(l) => layer(l, 0),
            Self::Bias(l) => layer(l, 1),
            Self::WeightQ(l) => layer(l, 2),
            Self::BiasQ(l) => layer(l, 3),
            Self::LnGain(l) => layer(l, 4),
            Self::LnShift(l) => layer(l, 5),
            Self::LnGainQ(l) => layer(l, 6),
            Self::LnShiftQ(l) => layer(l, 7),
        }
    }
}

/// Entries per step of the sampler table.
pub const SCHED_COLS: usize = 5;

/// One expected tensor: what it is, its element type and element count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TensorSlot {
    /// What it holds.
    pub kind: TensorKind,
    /// Element type.
    pub dtype: DType,
    /// Element count.
    pub len: usize,
}

/// Most tensors a blob can hold: 14 tables + 8 per layer of two weight sets.
pub const MAX_TENSORS: usize = 14 + 2 * 8 * MAX_LAYERS;

/// The tensors a spec implies, in blob order (fixed capacity, no allocation).
#[derive(Debug, Clone, Copy)]
pub struct TensorList {
    slots: [TensorSlot; MAX_TENSORS],
    len: usize,
}

impl TensorList {
    /// The expected tensors of `spec`, in the order they are stored.
    pub fn of(spec: &ModelSpec) -> Self {
        let empty = TensorSlot {
            kind: TensorKind::ObsMin,
            dtype: DType::F32,
            len: 0,
        };
        let mut list = Self {
            slots: [empty; MAX_TENSORS],
            len: 0,
        };
        let (obs, act, k) = (
            spec.obs_dim as usize,
            spec.action_dim as usize,
            spec.k_steps as usize,
        );
        let temb = k * spec.time_dim as usize;
        let wq = if spec.weight_bits == 8 {
            DType::I8
        } else {
            DType::I16
        };
        let tables = [
            (TensorKind::ObsMin, DType::F32, obs),
            (TensorKind::ObsMax, DType::F32, obs),
            (TensorKind::ActMin, DType::F32, act),
            (TensorKind::ActMax, DType::F32, act),
            (TensorKind::Sched, DType::F32, k * SCHED_COLS),
            (TensorKind::AlphaBar, DType::F32, k),
            (TensorKind::Beta, DType::F32, k),
            (TensorKind::TimeEmb, DType::F32, temb),
            (TensorKind::ObsMinQ, DType::I32, obs),
            (TensorKind::ObsScaleQ, DType::I32, obs),
            (TensorKind::ActMinQ, DType::I32, act),
            (TensorKind::ActScaleQ, DType::I32, act),
            (TensorKind::SchedQ, DType::I32, k * SCHED_COLS),
            (TensorKind::TimeEmbQ, DType::I32, temb),
        ];
        for (kind, dtype, len) in tables {
            list.push(kind, dtype, len);
        }
        let sets = if spec.has_finetuned { 2 } else { 1 };
        for i in
            (0..sets).flat_map(|set| (0..spec.layer_count()).map(move |i| set * MAX_LAYERS + i))
        {
            let g = spec.layer(i % MAX_LAYERS);
            let l = i as u8;
            if spec.has_f32 {
                list.push(TensorKind::Weight(l), DType::F32, g.fan_in * g.fan_out);
                list.push(TensorKind::Bias(l), DType::F32, g.fan_out);
                if g.layer_norm {
                    list.push(TensorKind::LnGain(l), DType::F32, g.fan_out);
                    list.push(TensorKind::LnShift(l), DType::F32, g.fan_out);
                }
            }
            list.push(TensorKind::WeightQ(l), wq, g.fan_in * g.fan_out);
            list.push(TensorKind::BiasQ(l), DType::I32, g.fan_out);
            if g.layer_norm {
                list.push(TensorKind::LnGainQ(l), DType::I32, g.fan_out);
                list.push(TensorKind::LnShiftQ(l), DType::I32, g.fan_out);
            }
        }
        list
    }

    fn push(&mut self, kind: TensorKind, dtype: DType, len: usize) {
        if let Some(slot) = self.slots.get_mut(self.len) {
            *slot = TensorSlot { kind, dtype, len };
            self.len += 1;
        }
    }

    /// The slots in blob order.
    pub fn as_slice(&self) -> &[TensorSlot] {
        &self.slots[..self.len]
    }
}

/// Rounds `n` up to the tensor alignment.
pub const fn align_up(n: usize) -> usize {
    n.div_ceil(TENSOR_ALIGN) * TENSOR_ALIGN
}

/// Byte offset of each tensor of `list` and the total blob length (CRC included).
pub(crate) fn layout(list: &TensorList, mut each: impl FnMut(usize, &TensorSlot)) -> usize {
    let mut off = align_up(HEADER_LEN + DESCRIPTOR_LEN * list.as_slice().len());
    for slot in list.as_slice() {
        each(off, slot);
        off = align_up(off + slot.len * slot.dtype.size());
    }
    off + 4
}

/// Little-endian readers over a byte slice that return `None` past its end.
pub(crate) fn rd_u16(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?))
}
pub(crate) fn rd_u32(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}
pub(crate) fn rd_f32(b: &[u8], at: usize) -> Option<f32> {
    rd_u32(b, at).map(f32::from_bits)
}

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
    /// Fractional bits of `w_q`.
    pub w_frac: u32,
    /// Q16.16 bias.
    pub b_q: &'a [u8],
    /// LayerNorm gain and shift, Q16.16.
    pub ln_q: (&'a [u8], &'a [u8]),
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
    pub(crate) act_min_q: &'a [u8],
    pub(crate) act_scale_q: &'a [u8],
    pub(crate) sched_q: &'a [u8],
    pub(crate) temb_q: &'a [u8],
}

/// Largest |value| of a Q16.16 sampler coefficient the reader accepts (4096.0): keeps
/// every sampler product inside i64 (see the crate docs).
const SCHED_Q_LIMIT: i32 = 4096 << Q;
/// Largest fractional-bit count of quantized weights.
pub const MAX_WEIGHT_FRAC: u32 = 24;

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
        if version != FORMAT_VERSION {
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
        let is_weight_q = matches!(slot.kind, TensorKind::WeightQ(_));
        if (is_weight_q && frac > MAX_WEIGHT_FRAC) || (!is_weight_q && frac != 0) {
            return Err(ModelError::BadValue("fractional bits of a tensor"));
        }
        let data = b
            .get(at..at + len * slot.dtype.size())
            .ok_or(ModelError::Truncated("tensor data"))?;
        let t = &mut self.tables;
        let (layers, layer): (&mut [LayerView<'a>; MAX_LAYERS], usize) = match slot.kind {
            TensorKind::Weight(l)
            | TensorKind::Bias(l)
            | TensorKind::WeightQ(l)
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
            TensorKind::SchedQ => t.sched_q = data,
            TensorKind::TimeEmbQ => t.temb_q = data,
            TensorKind::Weight(l) => layers[layer(l)].w_f32 = data,
            TensorKind::Bias(l) => layers[layer(l)].b_f32 = data,
            TensorKind::WeightQ(l) => {
                layers[layer(l)].w_q = data;
                layers[layer(l)].w_frac = frac;
            }
            TensorKind::BiasQ(l) => layers[layer(l)].b_q = data,
            TensorKind::LnGain(l) => layers[layer(l)].ln_f32.0 = data,
            TensorKind::LnShift(l) => layers[layer(l)].ln_f32.1 = data,
            TensorKind::LnGainQ(l) => layers[layer(l)].ln_q.0 = data,
            TensorKind::LnShiftQ(l) => layers[layer(l)].ln_q.1 = data,
        }
        Ok(())
    }

    /// Value ranges: floats finite, normalization ranges ordered, sampler coefficients
    /// bounded (so the fixed path's products fit their accumulators).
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
        if !q_all(t.sched_q, |v| v.unsigned_abs() <= SCHED_Q_LIMIT as u32) {
            return Err(ModelError::BadValue("sampler coefficient beyond ±4096"));
        }
        if !q_all(t.obs_scale_q, |v| v > 0) || !q_all(t.act_scale_q, |v| v >= 0) {
            return Err(ModelError::BadValue("normalization scale not positive"));
        }
        if !q_all(t.temb_q, |v| v.unsigned_abs() <= 1 << Q) {
            return Err(ModelError::BadValue("time embedding beyond ±1"));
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

/// Reads the header fields into a spec (ranges are checked by `ModelSpec::check`).
fn parse_header(b: &[u8]) -> Result<ModelSpec, ModelError> {
    let u8_at = |i: usize| b.get(i).copied().ok_or(ModelError::Truncated("header"));
    let u16_at = |i: usize| rd_u16(b, i).ok_or(ModelError::Truncated("header"));
    let f32_at = |i: usize| rd_f32(b, i).ok_or(ModelError::Truncated("header"));
    let kind =
        ModelKind::from_code(u8_at(16)?).ok_or(ModelError::BadHeader("unknown model kind"))?;
    let flags = u8_at(19)?;
    if flags & !0b1111 != 0 {
        return Err(ModelError::BadHeader("unknown flag bits"));
    }
    if b.get(120..128).is_none_or(|r| r.iter().any(|&x| x != 0)) {
        return Err(ModelError::BadHeader("reserved header bytes are not zero"));
    }
    let sdli = if flags & 0b10 != 0 {
        Some(SdliParams {
            t_min: f32_at(60)?,
            t_max: f32_at(64)?,
            psi: f32_at(68)?,
            kappa: f32_at(72)?,
            eta: f32_at(76)?,
            inverted: flags & 0b100 != 0,
        })
    } else {
        let unused = b.get(60..80).zip(b.get(96..116));
        if flags & 0b100 != 0 || unused.is_none_or(|(f, q)| f.iter().chain(q).any(|&x| x != 0)) {
            return Err(ModelError::BadHeader(
                "SDLI fields set on a model without SDLI",
            ));
        }
        None
    };
    Ok(ModelSpec {
        kind,
        task: u8_at(17)?,
        weight_bits: u8_at(18)?,
        has_f32: flags & 1 != 0,
        has_finetuned: flags & 0b1000 != 0,
        obs_dim: u16_at(20)?,
        action_dim: u16_at(22)?,
        horizon: u16_at(24)?,
        k_steps: u16_at(26)?,
        k_finetune: u16_at(28)?,
        snn_t: u16_at(30)?,
        blocks: u16_at(32)?,
        time_dim: u16_at(34)?,
        time_hidden: u16_at(36)?,
        time_out: u16_at(38)?,
        cond_hidden: u16_at(40)?,
        cond_out: u16_at(42)?,
        hidden: u16_at(44)?,
        lif_beta: f32_at(48)?,
        lif_threshold: f32_at(52)?,
        ln_eps: f32_at(56)?,
        sdli,
        std_floor: f32_at(80)?,
    })
}

/// Writes the 96 header bytes of `spec` with `tensor_count` and `total` into `out`.
pub(crate) fn write_header(spec: &ModelSpec, tensor_count: usize, total: usize, out: &mut [u8]) {
    let mut put = |at: usize, bytes: &[u8]| {
        if let Some(dst) = out.get_mut(at..at + bytes.len()) {
            dst.copy_from_slice(bytes);
        }
    };
    put(0, &MAGIC);
    put(8, &FORMAT_VERSION.to_le_bytes());
    put(10, &(HEADER_LEN as u16).to_le_bytes());
    put(12, &(total as u32).to_le_bytes());
    let sdli = spec.sdli.unwrap_or(SdliParams {
        t_min: 0.0,
        t_max: 0.0,
        psi: 0.0,
        kappa: 0.0,
        eta: 0.0,
        inverted: false,
    });
    let flags = (u8::from(spec.has_finetuned) << 3)
        | u8::from(spec.has_f32)
        | (u8::from(spec.sdli.is_some()) << 1)
        | (u8::from(sdli.inverted) << 2);
    put(16, &[spec.kind.code(), spec.task, spec.weight_bits, flags]);
    let u16s = [
        spec.obs_dim,
        spec.action_dim,
        spec.horizon,
        spec.k_steps,
        spec.k_finetune,
        spec.snn_t,
        spec.blocks,
        spec.time_dim,
        spec.time_hidden,
        spec.time_out,
        spec.cond_hidden,
        spec.cond_out,
        spec.hidden,
        tensor_count as u16,
    ];
    for (i, v) in u16s.iter().enumerate() {
        put(20 + 2 * i, &v.to_le_bytes());
    }
    let f32s = [
        spec.lif_beta,
        spec.lif_threshold,
        spec.ln_eps,
        sdli.t_min,
        sdli.t_max,
        sdli.psi,
        sdli.kappa,
        sdli.eta,
        spec.std_floor,
    ];
    for (i, v) in f32s.iter().enumerate() {
        put(48 + 4 * i, &v.to_le_bytes());
    }
    let fx = FixedParams::of(spec);
    let i32s = [fx.beta, fx.threshold, fx.ln_eps_q32 as i32];
    for (i, v) in i32s.iter().enumerate() {
        put(84 + 4 * i, &v.to_le_bytes());
    }
    let s = fx.sdli;
    let sdli_q = if spec.sdli.is_some() {
        [s.t_min, s.t_span, s.psi, s.inv_kappa, s.eta]
    } else {
        [0; 5]
    };
    for (i, v) in sdli_q.iter().enumerate() {
        put(96 + 4 * i, &v.to_le_bytes());
    }
    put(116, &[0; 12]);
}

/// Header constants of the fixed path, in Q16.16 unless named otherwise. Stored in the
/// header beside their f32 originals so the fixed path never converts a float.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FixedParams {
    /// LIF decay β.
    pub beta: i32,
    /// LIF threshold.
    pub threshold: i32,
    /// LayerNorm ε in Q0.32 (ε · 2³²).
    pub ln_eps_q32: u32,
    /// SDLI constants (zero without SDLI).
    pub sdli: SdliFixed,
}

/// SDLI constants in Q16.16.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SdliFixed {
    /// T_min.
    pub t_min: i32,
    /// T_max − T_min.
    pub t_span: i32,
    /// ψ.
    pub psi: i32,
    /// 1 / κ.
    pub inv_kappa: i32,
    /// η.
    pub eta: i32,
}

/// Rounds `v · 2^16` to the nearest integer, saturating (the writer's conversion).
pub fn to_q16(v: f64) -> i32 {
    let r = libm::round(v * 65536.0);
    if r >= i32::MAX as f64 {
        i32::MAX
    } else if r <= i32::MIN as f64 {
        i32::MIN
    } else {
        r as i32
    }
}

impl FixedParams {
    /// The fixed-point constants of `spec` (computed by the writer, stored in the header).
    pub fn of(spec: &ModelSpec) -> Self {
        let sdli = spec.sdli.map_or(SdliFixed::default(), |s| SdliFixed {
            t_min: to_q16(f64::from(s.t_min)),
            t_span: to_q16(f64::from(s.t_max) - f64::from(s.t_min)),
            psi: to_q16(f64::from(s.psi)),
            inv_kappa: to_q16(1.0 / f64::from(s.kappa)),
            eta: to_q16(f64::from(s.eta)).max(1),
        });
        let eps = libm::round(f64::from(spec.ln_eps) * 4_294_967_296.0).clamp(1.0, u32::MAX as f64)
            as u32;
        Self {
            beta: to_q16(f64::from(spec.lif_beta)),
            threshold: to_q16(f64::from(spec.lif_threshold)),
            ln_eps_q32: eps,
            sdli,
        }
    }

    fn parse(b: &[u8]) -> Option<Self> {
        let i = |at| rd_u32(b, at).map(|v| v as i32);
        Some(Self {
            beta: i(84)?,
            threshold: i(88)?,
            ln_eps_q32: rd_u32(b, 92)?,
            sdli: SdliFixed {
                t_min: i(96)?,
                t_span: i(100)?,
                psi: i(104)?,
                inv_kappa: i(108)?,
                eta: i(112)?,
            },
        })
    }
}
