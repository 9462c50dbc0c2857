//! The model blob, in three parts: `header` (the fixed 128-byte header and its codec,
//! including the stored fixed-point constants), `layout` (the tensors a spec implies, in
//! blob order, and their aligned offsets) and `model` (the one-time validation that turns
//! `&[u8]` into a [`Model`] borrowing its weights). The layout is documented byte by byte
//! in the crate docs ("The model blob"). Every public item is re-exported here, so
//! `infer_core::format::X` names it whichever file holds it. Not for running the network
//! (see `forward`) or producing blobs (see `writer`, which uses the same tables).

mod agree;
pub use agree::FIXED_RANGE;
mod header;
mod layout;
mod model;
mod rewrite;

pub(crate) use header::write_header;
pub use header::{
    FORMAT_VERSION, FixedParams, HEADER_LEN, MAGIC, SdliFixed, to_q, to_q16, to_q24, version_for,
};
pub(crate) use layout::layout;
pub use layout::{
    DESCRIPTOR_LEN, DType, MAX_ROW_MUL, MAX_TABLE_FRAC, MAX_TENSORS, MAX_WEIGHT_FRAC, ROW_MUL_BITS,
    SCHED_COLS, TENSOR_ALIGN, TensorKind, TensorList, TensorSlot, align_up,
};
pub use model::{LayerView, Model};
pub use rewrite::{F32Source, set_sdli_psi, snap_f32_to_weight_grid};

/// Fractional bits of every value inside the fixed path (Q8.24: activations, biases,
/// LayerNorm parameters, the time embedding, header constants).
pub const Q: u32 = crate::fixed_math::FRAC;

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
