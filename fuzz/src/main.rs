//! `lsdppo-fuzz`: runs the seeded mutation fuzzer of the `fuzz` crate on one reader or all
//! of them and prints what it found (loaded / rejected / panicked / misbehaved). Exits
//! with status 1 when any case panicked or misbehaved; the reproducers are in `--out`.
//!
//! ```sh
//! cargo run --release -p fuzz -- --cases 1000000            # every target, 10⁶ cases each
//! cargo run --release -p fuzz -- --target blob --cases 20000 --seed 7
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use fuzz::Target;

/// Seeded mutation fuzzing of the model blob, dataset, checkpoint and safetensors readers.
#[derive(Debug, Parser)]
#[command(name = "lsdppo-fuzz", version)]
struct Args {
    /// blob, blob8, dataset, checkpoint, safetensors or all.
    #[arg(long, default_value = "all")]
    target: String,
    /// Cases per target (the budget).
    #[arg(long, default_value_t = 10_000)]
    cases: u64,
    /// Seed of the mutations (the same seed gives the same cases).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for reproducers of panicking or misbehaving cases.
    #[arg(long, default_value = "runs/fuzz")]
    out: PathBuf,
}

fn main() -> ExitCode {
    match run(&Args::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> anyhow::Result<bool> {
    let targets: Vec<Target> = if args.target == "all" {
        Target::ALL.to_vec()
    } else {
        vec![Target::of_name(&args.target).ok_or_else(|| {
            anyhow::anyhow!(
                "unknown target `{}`; valid: blob, blob8, dataset, checkpoint, safetensors, all",
                args.target
            )
        })?]
    };
    let mut clean = true;
    for t in targets {
        let started = std::time::Instant::now();
        let tally = fuzz::run(t, args.seed, args.cases, &args.out, |p| {
            eprint!("\r{}: {} cases…", t.name(), p.cases);
        })?;
        eprint!("\r");
        println!(
            "{:<10} cases {:>9}  loaded {:>9}  rejected {:>9}  panicked {}  misbehaved {}  ({:.1} s, seed {})",
            t.name(),
            tally.cases,
            tally.loaded,
            tally.rejected,
            tally.panicked,
            tally.misbehaved,
            started.elapsed().as_secs_f64(),
            args.seed
        );
        if tally.panicked + tally.misbehaved > 0 {
            println!(
                "  reproducers: {}/{}-<case>.bin",
                args.out.display(),
                t.name()
            );
            clean = false;
        }
    }
    Ok(clean)
}
