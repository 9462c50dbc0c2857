//! `infer-core`: the inference core a flight-software team links to run a trained
//! spiking diffusion policy (SDP) of the L-SDPPO method.
//!
//! What it is for: reading and validating a model blob once, then running the denoising
//! chain in integer fixed point (and in `f32` as the reference) with no heap, no `unsafe`
//! and no panics after validation, while counting every multiply-accumulate (MAC) and
//! spike-triggered accumulate (AC) it executes so energy is measured, not estimated.
//!
//! What it is not for: training, file I/O, threads or anything that needs `std` or
//! `alloc`. It depends on no crate of this workspace; only on no_std crates (`fixed`,
//! `libm`). CI proves the no_std claim by linking a bare-metal binary against it.
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod crc;
