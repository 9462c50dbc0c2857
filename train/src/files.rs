//! The trainer's state files: an 8-byte magic, the CRC-32 of the body, and a postcard
//! body, written atomically (temporary file, then rename) and refused with a message that
//! names the file when the magic, checksum or encoding is wrong. Not for model blobs
//! (infer-core owns that format).

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::{Error, Result};

/// Writes `value` to `path` under `magic`.
pub fn save<T: Serialize>(path: &Path, magic: &[u8; 8], value: &T) -> Result<()> {
    let body = postcard::to_stdvec(value).map_err(|e| Error::BadFile {
        path: path.to_owned(),
        reason: e.to_string(),
    })?;
    let mut bytes = magic.to_vec();
    bytes.extend_from_slice(&infer_core::crc::crc32(&body).to_le_bytes());
    bytes.extend_from_slice(&body);
    crate::export::write_atomic(path, &bytes)
}

/// Reads a value written by [`save`] with the same `magic`; `what` names the kind of file.
pub fn load<T: DeserializeOwned>(path: &Path, magic: &[u8; 8], what: &str) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })?;
    let bad = |reason: String| Error::BadFile {
        path: path.to_owned(),
        reason,
    };
    if bytes.len() < 12 || &bytes[..8] != magic {
        return Err(bad(format!("not an lsdppo {what} (magic)")));
    }
    let crc = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if infer_core::crc::crc32(&bytes[12..]) != crc {
        return Err(bad(format!(
            "{what} checksum mismatch (corrupted or truncated)"
        )));
    }
    postcard::from_bytes(&bytes[12..]).map_err(|e| bad(format!("{what} does not decode: {e}")))
}
