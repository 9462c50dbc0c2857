//! The `lsdppo` binary: a thin shell over [`tools::cli`].

use std::io::ErrorKind;
use std::process::ExitCode;

use clap::Parser;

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
