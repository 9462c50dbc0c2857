//! Where each tensor of a blob sits: the element types, the tensor ids, the list of
//! tensors a spec implies (in blob order) and the aligned offsets that list gives. The
//! reader checks a blob's descriptor table against these tables and the writer fills a
//! blob from them, so both agree by construction. Not for the header fields (see
//! `header`) or for checking stored values (see `model`).

use crate::spec::{MAX_LAYERS, ModelSpec};

use super::header::HEADER_LEN;

/// Bytes of one tensor descriptor.
pub const DESCRIPTOR_LEN: usize = 16;
/// Alignment of every tensor's first byte (from the blob start).
pub const TENSOR_ALIGN: usize = 16;
/// Largest fractional-bit count of one output row of quantized weights.
pub const MAX_WEIGHT_FRAC: u32 = 24;
/// Fractional bits of an 8-bit blob's row multipliers ([`TensorKind::WeightMulQ`]): row o's
/// weights stand for q · m_o · 2^−(frac_o + 7), m_o in 1 ..= 128.
pub const ROW_MUL_BITS: u32 = 7;
/// Largest row multiplier (2^[`ROW_MUL_BITS`], which makes the row's scale a power of two).
pub const MAX_ROW_MUL: u16 = 1 << ROW_MUL_BITS;
/// Largest fractional-bit count of a per-tensor or per-element scaled table (the sampler
/// rows, the observation scales).
pub const MAX_TABLE_FRAC: u32 = 30;

/// Element type of a stored tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DType {
    /// IEEE-754 binary32, little-endian.
    F32,
    /// Two's-complement 8-bit.
    I8,
    /// Two's-complement 16-bit, little-endian.
    I16,
    /// Two's-complement 32-bit, little-endian (Q8.24 unless stated).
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
    /// Observation minimum, Q16.16 (raw units, the format of the observations `act` takes).
    ObsMinQ,
    /// 2 / (max − min + 1e-6) per observation dimension, with the fractional bits of
    /// [`TensorKind::ObsScaleFracQ`] (per dimension).
    ObsScaleQ,
    /// Action minimum, Q16.16 (raw units, the format of the actions `act` returns).
    ActMinQ,
    /// (max − min + 1e-6) / 2 per action dimension, Q16.16.
    ActScaleQ,
    /// [`TensorKind::Sched`] with the descriptor's fractional bits (one count for the table).
    SchedQ,
    /// [`TensorKind::TimeEmb`] in Q8.24.
    TimeEmbQ,
    /// Fractional bits of each observation scale (i8, 0 ..= 30).
    ObsScaleFracQ,
    /// (min − min_q)·scale per observation dimension, Q8.24: the Q16.16 rounding of the
    /// minimum ([`TensorKind::ObsMinQ`]) in normalised units, which the fixed path
    /// subtracts after the scale product, so the normalised state equals
    /// (x − min)·scale up to one Q8.24 rounding (format version 3).
    ObsOffsetQ,
    /// Layer weights, f32, `[out][in]` (dense) or `[in][out]` (synaptic).
    Weight(u8),
    /// Layer bias, f32.
    Bias(u8),
    /// Fractional bits of each output row of the quantized weights (i8, 0 ..= 24, one per
    /// output neuron).
    WeightFracQ(u8),
    /// The multiplier of each output row of an 8-bit blob's quantized weights (i16,
    /// 1 ..= 128; format version 4): row o stands for q · m_o · 2^−(frac_o + 7), so its
    /// scale is not limited to powers of two and its largest weight uses the whole i8
    /// range. Absent from 16- and 32-bit blobs (their rows are q · 2^−frac_o).
    WeightMulQ(u8),
    /// Layer weights quantized (i8/i16; output o has the fractional bits of
    /// [`TensorKind::WeightFracQ`] entry o and, in an 8-bit blob, the multiplier of
    /// [`TensorKind::WeightMulQ`] entry o), same layout as f32.
    WeightQ(u8),
    /// The residual plane of a 32-bit blob's weights (i16, same layout as
    /// [`TensorKind::WeightQ`]): weight ≈ (q + r·2⁻¹⁵)·2^−frac_o.
    WeightLoQ(u8),
    /// Layer bias, Q8.24.
    BiasQ(u8),
    /// LayerNorm gain after layer, f32.
    LnGain(u8),
    /// LayerNorm shift after layer, f32.
    LnShift(u8),
    /// LayerNorm gain, Q8.24.
    LnGainQ(u8),
    /// LayerNorm shift, Q8.24.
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
            Self::ObsScaleFracQ => 0x19,
            Self::ObsOffsetQ => 0x1A,
            Self::Weight(l) => layer(l, 0),
            Self::Bias(l) => layer(l, 1),
            Self::WeightQ(l) => layer(l, 2),
            Self::BiasQ(l) => layer(l, 3),
            Self::LnGain(l) => layer(l, 4),
            Self::LnShift(l) => layer(l, 5),
            Self::LnGainQ(l) => layer(l, 6),
            Self::LnShiftQ(l) => layer(l, 7),
            Self::WeightFracQ(l) => layer(l, 8),
            Self::WeightLoQ(l) => layer(l, 9),
            Self::WeightMulQ(l) => layer(l, 10),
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

/// Most tensors a blob can hold: 16 tables + 10 per layer of two weight sets (a layer has
/// the residual plane or the multipliers, never both).
pub const MAX_TENSORS: usize = 16 + 2 * 10 * MAX_LAYERS;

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
            (TensorKind::ObsScaleFracQ, DType::I8, obs),
            (TensorKind::ObsOffsetQ, DType::I32, obs),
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
            list.push(TensorKind::WeightFracQ(l), DType::I8, g.fan_out);
            if spec.weight_bits == 8 {
                list.push(TensorKind::WeightMulQ(l), DType::I16, g.fan_out);
            }
            list.push(TensorKind::WeightQ(l), wq, g.fan_in * g.fan_out);
            if spec.weight_bits == 32 {
                list.push(TensorKind::WeightLoQ(l), DType::I16, g.fan_in * g.fan_out);
            }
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
