//! Tests of the whole crate against independent references, one file per area: the blob
//! format and its validation (`blob`), the f32 path against a plain f64 implementation
//! written from the contract (`reference`), the op counters against recounted spikes
//! (`op_counts`), determinism and the golden chunk (`determinism`), the fixed path against
//! the f32 path (`fixed_vs_f32`), the fine-tuned weight set (`finetuned`) and the
//! layer-major spike-driven kernels against one timestep at a time (`layer_major`). Shared specs,
//! blobs and runs live in `fixtures`. Unit tests of single helpers (CRC, fixed-point
//! math, RNG, schedule) stay beside their code. Not for tests that need other crates of
//! the workspace (those are in the `tests` crate).

mod blob;
mod consistency;
mod determinism;
mod finetuned;
mod fixed_vs_f32;
mod fixtures;
mod layer_major;
mod op_counts;
mod reference;
