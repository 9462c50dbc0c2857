//! `tests`: helpers shared by the cross-crate integration test binary in
//! `tests/integration/` (one binary, one module per area, so new areas add a module
//! instead of a binary).
//!
//! What it is for: fixtures and small utilities used by several test modules. What it is
//! not for: tests of one crate alone, which live next to that crate's code. It may depend
//! on every crate of the workspace.

/// Path of the workspace root, for tests that read committed golden files.
pub fn workspace_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(std::path::Path::to_path_buf)
        .unwrap_or_else(|| std::path::PathBuf::from("."))
}
