//! Writing a file so that a crash or a failed write never leaves a half file in its place
//! and never leaves debris beside it: the one atomic writer every crate of the workspace
//! uses for its artifacts (datasets, checkpoints, blobs, plots, npz files).
//!
//! The bytes go to a temporary file in the same folder (a name of its own per process,
//! so two writers never share one), are flushed to disk, and the temporary is renamed
//! over the destination; the folder is then synced so the rename itself survives a power
//! loss. On any failure the temporary is removed and the destination is untouched. Not
//! for deciding whether a destination may be overwritten (the commands refuse or take
//! `--force` before they get here).

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The temporary file [`write_atomic`] uses for `path`: `<path>.<pid>.tmp`.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut tmp = OsString::from(path.as_os_str());
    tmp.push(format!(".{}.tmp", std::process::id()));
    PathBuf::from(tmp)
}

/// Writes `bytes` to `path` atomically (see the module docs). A destination that is a
/// folder, or a folder that does not exist, is an error and leaves nothing behind.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        // Best effort: the temporary may not exist (create failed); its removal failing
        // must not hide the error that matters.
        let _ = std::fs::remove_file(&tmp);
        return written;
    }
    // Persist the rename. Some file systems cannot open or sync a folder; the data is
    // already safe in the file, so that is not an error.
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    if let Some(Ok(d)) = dir.map(std::fs::File::open) {
        let _ = d.sync_all();
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("sim-fsio-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        dir
    }

    #[test]
    fn writes_and_replaces_leaving_no_temporary() {
        let dir = scratch("replace");
        let p = dir.join("a.bin");
        write_atomic(&p, b"one").expect("write");
        write_atomic(&p, b"two").expect("replace");
        assert_eq!(std::fs::read(&p).expect("read"), b"two");
        let names: Vec<_> = std::fs::read_dir(&dir).expect("list").collect();
        assert_eq!(names.len(), 1, "only the destination is left");
    }

    #[test]
    fn a_failed_write_leaves_the_folder_as_it_was() {
        let dir = scratch("fail");
        // The destination is an existing folder: refused, nothing left beside it.
        let sub = dir.join("out");
        std::fs::create_dir(&sub).expect("subdir");
        assert!(write_atomic(&sub, b"x").is_err());
        assert!(!temp_path(&sub).exists());
        // The parent folder does not exist.
        let missing = dir.join("missing").join("a.bin");
        assert!(write_atomic(&missing, b"x").is_err());
        let names: Vec<_> = std::fs::read_dir(&dir).expect("list").collect();
        assert_eq!(names.len(), 1, "only the pre-existing folder");
    }
}
