//! The crate's error values: small `Copy` enums with a `&'static str` context, returned
//! only while loading or writing a blob and when a caller hands `act` bad input. Once a
//! model is validated, the forward pass itself cannot fail.

use core::fmt;

/// Why a blob was rejected by [`crate::Model::from_bytes`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelError {
    /// Fewer bytes than the fixed header, the tensor table or the stated total length.
    Truncated(&'static str),
    /// The first eight bytes are not `LSDPMODL`.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion(u16),
    /// The stored CRC-32 does not match the bytes.
    ChecksumMismatch,
    /// A header field is out of its documented range; the context names the field.
    BadHeader(&'static str),
    /// The tensor table disagrees with what the header implies (id, dtype, length,
    /// offset, alignment or overlap); the context names the check.
    BadTensor(&'static str),
    /// A stored value is out of range (non-finite float, frac bits too large, ...).
    BadValue(&'static str),
}

/// Why [`crate::write_blob`] could not write a blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteError {
    /// The spec's dimensions or parameters are outside what the format allows.
    BadSpec(&'static str),
    /// The output buffer is shorter than [`crate::blob_len`].
    BufferTooSmall {
        /// Bytes the blob needs.
        needed: usize,
        /// Bytes the caller provided.
        got: usize,
    },
    /// A source tensor value is NaN or infinite; the context names the tensor group.
    NonFinite(&'static str),
    /// A weight or normalisation bound beyond ±32767, which the fixed path cannot
    /// represent (the reader would refuse the blob); the context names the tensor group.
    OutOfRange(&'static str),
}

/// Why [`crate::act`] refused to run (the model itself is never the reason).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActError {
    /// The observation slice does not have `obs_dim` entries.
    ObsLength {
        /// `obs_dim` of the model.
        expected: usize,
        /// Length passed in.
        got: usize,
    },
    /// The output slice does not have `horizon × action_dim` entries.
    OutLength {
        /// `horizon × action_dim` of the model.
        expected: usize,
        /// Length passed in.
        got: usize,
    },
    /// An observation entry is NaN or infinite (its index).
    NonFiniteObs(usize),
    /// The workspace is smaller than [`crate::Model::workspace_size`] asks for.
    WorkspaceTooSmall,
    /// The f32 path was asked for but the blob carries only fixed-point weights.
    NoF32Weights,
    /// The f32 path produced a non-finite action entry (its index) from a finite
    /// observation, e.g. one far outside the normalisation range; the contents of the
    /// output buffer are then unspecified and must not be used.
    NonFiniteAction(usize),
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated(what) => write!(f, "model blob truncated: {what}"),
            Self::BadMagic => write!(f, "not a model blob (magic is not LSDPMODL)"),
            Self::UnsupportedVersion(v) => {
                write!(
                    f,
                    "model blob format version {v} is not supported (this build reads version 3 for 16- and 32-bit weights and version {} for 8-bit weights; export the model again from its checkpoint)",
                    crate::FORMAT_VERSION
                )
            }
            Self::ChecksumMismatch => write!(f, "model blob checksum mismatch (corrupted bytes)"),
            Self::BadHeader(what) => write!(f, "model blob header invalid: {what}"),
            Self::BadTensor(what) => write!(f, "model blob tensor table invalid: {what}"),
            Self::BadValue(what) => write!(f, "model blob value out of range: {what}"),
        }
    }
}

impl fmt::Display for WriteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadSpec(what) => write!(f, "model spec invalid: {what}"),
            Self::BufferTooSmall { needed, got } => {
                write!(
                    f,
                    "output buffer too small: blob needs {needed} bytes, got {got}"
                )
            }
            Self::NonFinite(what) => write!(f, "non-finite value in tensor {what}"),
            Self::OutOfRange(what) => write!(
                f,
                "value beyond ±32767 (the fixed path's range) in tensor {what}"
            ),
        }
    }
}

impl fmt::Display for ActError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ObsLength { expected, got } => {
                write!(
                    f,
                    "observation has {got} entries, the model expects {expected}"
                )
            }
            Self::OutLength { expected, got } => {
                write!(
                    f,
                    "action buffer has {got} entries, the model writes {expected}"
                )
            }
            Self::NonFiniteObs(i) => write!(f, "observation entry {i} is NaN or infinite"),
            Self::WorkspaceTooSmall => write!(f, "workspace smaller than Model::workspace_size()"),
            Self::NoF32Weights => write!(f, "blob has no f32 weights; use the fixed path"),
            Self::NonFiniteAction(i) => write!(
                f,
                "the f32 path produced a non-finite action entry {i} (observation far outside the normalization range?)"
            ),
        }
    }
}

impl core::error::Error for ModelError {}
impl core::error::Error for WriteError {}
impl core::error::Error for ActError {}
