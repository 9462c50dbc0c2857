//! The `lsdppo` binary: a thin shell over [`tools::cli`].

use std::io::ErrorKind;
use std::process::ExitCode;

use clap::Parser;

/// mimalloc instead of the system allocator: the trainer allocates and frees
/// multi-megabyte matrices at every step, which glibc's malloc hands back to the kernel and
/// faults in again (page faults and page zeroing were ≈ 7 % of a paper-width pretraining
/// step in the profile; docs/MATMUL.md, "Allocator").
#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = tools::cli::Cli::parse();
    match tools::cli::run(cli) {
        Ok(code) => code,
        Err(err) => {
            // A closed pipe (`lsdppo … | head`) is a normal way for a reader to stop.
            let broken_pipe = err
                .chain()
                .filter_map(|e| e.downcast_ref::<std::io::Error>())
                .any(|e| e.kind() == ErrorKind::BrokenPipe);
            if broken_pipe {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {}", tools::cli::error_message(&err));
            ExitCode::FAILURE
        }
    }
}
