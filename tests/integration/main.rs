//! The one cross-crate integration test binary. Each area is a module; a new area adds a
//! module here rather than a new test binary (each binary links every dependency again).

mod demos;
mod infer;
mod workspace;
