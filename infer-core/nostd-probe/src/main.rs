//! Bare-metal probe for the no_std proof: no std, no alloc, no global allocator, its own
//! panic handler and entry point. It calls into infer-core so the linker must resolve
//! everything infer-core pulls in; an `extern crate alloc` (or a std dependency) anywhere
//! below makes this fail to build or link. Built by `.ci/nostd-proof` for
//! thumbv7em-none-eabihf and, with `-nostartfiles`, for the host.
#![no_std]
#![no_main]

use core::panic::PanicInfo;

#[panic_handler]
fn panic(_info: &PanicInfo<'_>) -> ! {
    loop {
        core::hint::spin_loop();
    }
}

/// Entry point the linker looks for (`_start` is lld's and ld's default).
#[unsafe(no_mangle)]
pub extern "C" fn _start() -> ! {
    let blob = core::hint::black_box(*b"123456789");
    let crc = infer_core::crc::crc32(&blob);
    core::hint::black_box(crc);
    loop {
        core::hint::spin_loop();
    }
}
