//! The status codes every C entry point returns: one code per error variant of infer-core
//! (the matches below are exhaustive, so a new variant there fails to compile here until
//! it has a code), plus the argument errors only a C caller can make (null or misaligned
//! pointers, overlapping buffers, a handle that was never opened). Also their names as
//! static C strings. Not for the errors of writing blobs: the C API only reads them.

use core::ffi::{CStr, c_char};

use infer_core::{ActError, ModelError};

/// Result of every `lsdppo_*` call. `LSDPPO_STATUS_OK` is 0; every other value is an
/// error, grouped by tens: 1–9 arguments, 10–19 the blob, 20–29 an `act` call.
#[repr(i32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LsdppoStatus {
    /// Success.
    Ok = 0,
    /// A required pointer is null (or a buffer pointer is null with a non-zero length).
    NullPointer = 1,
    /// A pointer is not aligned for its element type.
    Misaligned = 2,
    /// An argument is out of range (noise mode, layer index, a length whose byte size
    /// overflows).
    BadArgument = 3,
    /// Two buffers overlap where one of them is written (or the workspace overlaps the
    /// blob the model borrows).
    Overlap = 4,
    /// The model handle was not filled by a successful `lsdppo_model_open`.
    NotOpen = 5,
    /// The blob is shorter than its header, its tensor table or its stated length.
    Truncated = 10,
    /// The blob does not start with `LSDPMODL`.
    BadMagic = 11,
    /// The blob's format version is not the one this library reads.
    UnsupportedVersion = 12,
    /// The blob's CRC-32 does not match its bytes.
    ChecksumMismatch = 13,
    /// A header field is out of range.
    BadHeader = 14,
    /// The tensor table disagrees with the header.
    BadTensor = 15,
    /// A stored value is out of range (non-finite, too many fractional bits, ...).
    BadValue = 16,
    /// The observation length is not the model's `obs_dim`.
    ObsLength = 20,
    /// The output length is not `horizon × action_dim`.
    OutLength = 21,
    /// An observation entry is NaN or infinite (f32 path).
    NonFiniteObs = 22,
    /// The workspace is smaller than `lsdppo_workspace_size` asks for.
    WorkspaceTooSmall = 23,
    /// `lsdppo_act_f32` on a blob that carries only fixed-point weights.
    NoF32Weights = 24,
    /// `lsdppo_act_f32` produced a non-finite action from a finite observation (one far
    /// outside the normalisation range); the output buffer must not be used.
    NonFiniteAction = 25,
}

impl From<ModelError> for LsdppoStatus {
    fn from(e: ModelError) -> Self {
        match e {
            ModelError::Truncated(_) => Self::Truncated,
            ModelError::BadMagic => Self::BadMagic,
            ModelError::UnsupportedVersion(_) => Self::UnsupportedVersion,
            ModelError::ChecksumMismatch => Self::ChecksumMismatch,
            ModelError::BadHeader(_) => Self::BadHeader,
            ModelError::BadTensor(_) => Self::BadTensor,
            ModelError::BadValue(_) => Self::BadValue,
        }
    }
}

impl From<ActError> for LsdppoStatus {
    fn from(e: ActError) -> Self {
        match e {
            ActError::ObsLength { .. } => Self::ObsLength,
            ActError::OutLength { .. } => Self::OutLength,
            ActError::NonFiniteObs(_) => Self::NonFiniteObs,
            ActError::WorkspaceTooSmall => Self::WorkspaceTooSmall,
            ActError::NoF32Weights => Self::NoF32Weights,
            ActError::NonFiniteAction(_) => Self::NonFiniteAction,
        }
    }
}

/// Every status, for tests and for mapping a raw code back.
pub(crate) const ALL_STATUS: [LsdppoStatus; 19] = [
    LsdppoStatus::Ok,
    LsdppoStatus::NullPointer,
    LsdppoStatus::Misaligned,
    LsdppoStatus::BadArgument,
    LsdppoStatus::Overlap,
    LsdppoStatus::NotOpen,
    LsdppoStatus::Truncated,
    LsdppoStatus::BadMagic,
    LsdppoStatus::UnsupportedVersion,
    LsdppoStatus::ChecksumMismatch,
    LsdppoStatus::BadHeader,
    LsdppoStatus::BadTensor,
    LsdppoStatus::BadValue,
    LsdppoStatus::ObsLength,
    LsdppoStatus::OutLength,
    LsdppoStatus::NonFiniteObs,
    LsdppoStatus::WorkspaceTooSmall,
    LsdppoStatus::NoF32Weights,
    LsdppoStatus::NonFiniteAction,
];

impl LsdppoStatus {
    /// A short English name of the status, as a static NUL-terminated string.
    pub const fn name(self) -> &'static CStr {
        match self {
            Self::Ok => c"ok",
            Self::NullPointer => c"null pointer",
            Self::Misaligned => c"misaligned pointer",
            Self::BadArgument => c"argument out of range",
            Self::Overlap => c"buffers overlap",
            Self::NotOpen => c"model handle not opened",
            Self::Truncated => c"model blob truncated",
            Self::BadMagic => c"not a model blob (bad magic)",
            Self::UnsupportedVersion => c"unsupported model blob version",
            Self::ChecksumMismatch => c"model blob checksum mismatch",
            Self::BadHeader => c"model blob header invalid",
            Self::BadTensor => c"model blob tensor table invalid",
            Self::BadValue => c"model blob value out of range",
            Self::ObsLength => c"observation length differs from obs_dim",
            Self::OutLength => c"output length differs from horizon x action_dim",
            Self::NonFiniteObs => c"observation entry is NaN or infinite",
            Self::WorkspaceTooSmall => c"workspace smaller than lsdppo_workspace_size",
            Self::NoF32Weights => c"blob has no f32 weights",
            Self::NonFiniteAction => c"f32 path produced a non-finite action",
        }
    }
}

/// The name of status code `status` as a static NUL-terminated string (never null; an
/// unknown code gives "unknown status").
#[unsafe(no_mangle)]
pub extern "C" fn lsdppo_status_str(status: i32) -> *const c_char {
    match ALL_STATUS.iter().find(|s| **s as i32 == status) {
        Some(s) => s.name().as_ptr(),
        None => c"unknown status".as_ptr(),
    }
}
