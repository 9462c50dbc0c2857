//! Command-line definition of `lsdppo` and the dispatcher from parsed arguments to the
//! subcommand implementations. A subcommand is listed here only once it works.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Low-energy spiking diffusion policies for zero-g manipulation (L-SDPPO).
#[derive(Debug, Parser)]
#[command(name = "lsdppo", version, about, long_about = None)]
pub struct Cli {
    /// What to run.
    #[command(subcommand)]
    pub command: Option<Command>,
}

/// The subcommands that exist so far.
#[derive(Debug, Subcommand)]
pub enum Command {}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        None => {
            use clap::CommandFactory;
            Cli::command().print_help()?;
            Ok(ExitCode::SUCCESS)
        }
        Some(command) => match command {},
    }
}
