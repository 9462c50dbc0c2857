//! Bare-metal probe for the no_std proof: no std, no alloc, no global allocator, its own
//! panic handler and entry point. It writes a small model blob into a stack buffer,
//! validates it and runs the fixed-point denoising chain, so the linker must resolve
//! everything that path pulls in; an `extern crate alloc` (or a std dependency) anywhere
//! below makes this fail to build or link. Built by `.ci/nostd-proof` for
//! thumbv7em-none-eabihf and, with `-nostartfiles`, for the host.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

use infer_core::synthetic::SyntheticSource;
use infer_core::{ActOptions, I8F24, I16F16, Model, ModelSpec, NoiseMode, OpCounts, Workspace, act, write_blob};

#[panic_handler]
fn panic(_info: &PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

/// The host's precompiled `core` is built for unwinding and names this symbol; a
/// panic=abort binary never calls it.
#[cfg(not(target_os = "none"))]
#[unsafe(no_mangle)]
pub extern "C" fn rust_eh_personality() {}

const fn spec() -> ModelSpec {
    let mut s = ModelSpec::cpu_default(9, 7);
    s.hidden = 16;
    s.cond_hidden = 16;
    s.cond_out = 8;
    s.time_hidden = 16;
    s.time_out = 8;
    s.time_dim = 8;
    s.k_steps = 4;
    s.k_finetune = 2;
    s.blocks = 1;
    s.has_f32 = false;
    s
}

const SIZE: infer_core::WorkspaceSize = infer_core::WorkspaceSize::of(&spec());

fn run() -> Option<i32> {
    let mut blob = [0u8; 16 * 1024];
    let n = write_blob(&spec(), &SyntheticSource::new(spec(), 1), &mut blob).ok()?;
    let model = Model::from_bytes(&blob[..n]).ok()?;
    let mut values = [I8F24::ZERO; SIZE.values];
    let mut spikes = [0u8; SIZE.spikes];
    let mut ws = Workspace::new(&mut values, &mut spikes);
    let mut counts = OpCounts::default();
    let obs = [I16F16::from_bits(1 << 14); 9];
    let mut out = [I16F16::ZERO; 28];
    let opts = ActOptions { seed: 3, noise: NoiseMode::MeanPath };
    act(&model, &obs, opts, &mut ws, &mut counts, &mut out).ok()?;
    Some(out[0].to_bits())
}

/// Entry point the linker looks for (`_start` is lld's and ld's default).
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    core::hint::black_box(run());
    loop {
        core::hint::spin_loop();
    }
}
