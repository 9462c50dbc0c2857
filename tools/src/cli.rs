//! Command-line definition of `lsdppo` and the dispatcher from parsed arguments to the
//! subcommand implementations. A subcommand is listed here only once it works.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::{
    baseline_cmd, bench_finetune, crosscheck_cmd, demo_cmds, finetune_cmd, import_cmd, infer_cmds,
    probe_cmd, quickstart, report_cmd, sim_cmds, sweep_cmd, train_cmds,
};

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
pub enum Command {
    /// The main job on a small default: demos → pretraining → export → fixed-point evaluation.
    Quickstart(quickstart::QuickstartArgs),
    /// Generate expert demonstrations of a task into a dataset file.
    Demos(demo_cmds::DemosArgs),
    /// Convert a demonstration dataset to DPPO's npz layout (train.npz, normalization.npz).
    ExportNpz(demo_cmds::ExportNpzArgs),
    /// Join the shards of one `demos --shard I/N` run into the dataset the unsharded run writes.
    MergeDemos(demo_cmds::MergeDemosArgs),
    /// Pretrain a spiking diffusion policy on demonstrations (DDPM behaviour cloning).
    Pretrain(train_cmds::PretrainArgs),
    /// Fine-tune a pretrained checkpoint with DPPO in the simulator: sdppo, l-sdppo (SDPPO +
    /// SDLI) or dppo (an ANN checkpoint); flags or --config FILE.toml.
    Finetune(finetune_cmd::FinetuneArgs),
    /// Export a checkpoint's EMA weights as an infer-core blob (and a safetensors file).
    Export(train_cmds::ExportArgs),
    /// Import a safetensors file (from `lsdppo export` or the PyTorch reference) into an
    /// infer-core blob.
    Import(import_cmd::ImportArgs),
    /// Evaluate a checkpoint or blob in the simulator.
    Eval(train_cmds::EvalArgs),
    /// Success against executed energy over models × weight bits × SDLI ψ on the
    /// fixed-point path: point files (resumable), sweep.csv, sweep.json, Pareto plots.
    Sweep(sweep_cmd::SweepArgs),
    /// Count the operations of one action chunk and price them under every energy preset.
    Energy(infer_cmds::EnergyArgs),
    /// Run the f32 and fixed-point paths of a blob on the same inputs: spike agreement per
    /// layer, executed ACs, first diverging spike, action errors.
    Crosscheck(crosscheck_cmd::CrosscheckArgs),
    /// Probe a fine-tuning state's gradient: steps along it per parameter group (decoder,
    /// spiking body, all), measured with the real forward on its rollouts and on fresh ones.
    Probe(probe_cmd::ProbeArgs),
    /// Train and evaluate a Gaussian baseline of the paper's Table II: gbc, ppo or gppo (DP and
    /// DPPO are `pretrain --kind ann` and `finetune --method dppo`).
    #[command(subcommand)]
    Baseline(baseline_cmd::BaselineCommand),
    /// Results tables (paper Tables II and III), learning curves and trajectory plots from run folders.
    Report(report_cmd::ReportArgs),
    /// Draw an episode's end-effector and object paths (three views, SVG).
    PlotEpisode(sim_cmds::PlotEpisodeArgs),
    /// Benchmarks (not timed tests): infer, sim, train.
    #[command(subcommand)]
    Bench(BenchCommand),
}

/// What `lsdppo bench` measures.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Latency of one `act` (all K denoising steps) on the fixed and f32 paths, CPU and paper widths.
    Infer(infer_cmds::BenchInferArgs),
    /// Simulator control steps per second per task (random actions; 1 env and a VecEnv).
    Sim(sim_cmds::BenchSimArgs),
    /// Pretraining samples/s (forward + backward + AdamW, batch 256) at CPU and paper widths.
    Train(quickstart::BenchTrainArgs),
    /// DPPO fine-tuning env steps/s on hatch (rollout + update, 32 envs, both scopes).
    Finetune(bench_finetune::BenchFinetuneArgs),
    /// Reference values for `python -m lsdppo_ref.parity` (diagnostic).
    #[command(hide = true)]
    ParityRef(crate::pytorch::ParityRefArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        None => {
            use clap::CommandFactory;
            Cli::command().print_help()?;
            Ok(ExitCode::SUCCESS)
        }
        Some(Command::Quickstart(args)) => {
            quickstart::quickstart(&args).map(|()| ExitCode::SUCCESS)
        }
        Some(Command::Bench(BenchCommand::Train(args))) => {
            quickstart::bench_train(&args).map(|_| ExitCode::SUCCESS)
        }
        Some(Command::Demos(args)) => demo_cmds::demos(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::ExportNpz(args)) => demo_cmds::export_npz(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::MergeDemos(args)) => {
            demo_cmds::merge_demos(&args).map(|()| ExitCode::SUCCESS)
        }
        Some(Command::Pretrain(args)) => train_cmds::pretrain(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Export(args)) => train_cmds::export(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Import(args)) => import_cmd::import(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Eval(args)) => train_cmds::eval(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Bench(BenchCommand::Finetune(args))) => {
            bench_finetune::bench_finetune(&args).map(|()| ExitCode::SUCCESS)
        }
        Some(Command::Bench(BenchCommand::Sim(args))) => {
            sim_cmds::bench_sim(&args).map(|()| ExitCode::SUCCESS)
        }
        Some(Command::PlotEpisode(args)) => {
            sim_cmds::plot_episode(&args).map(|()| ExitCode::SUCCESS)
        }
        Some(Command::Finetune(args)) => finetune_cmd::finetune(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Baseline(cmd)) => baseline_cmd::baseline(&cmd).map(|()| ExitCode::SUCCESS),
        Some(Command::Report(args)) => report_cmd::report(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Sweep(args)) => sweep_cmd::sweep(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Energy(args)) => infer_cmds::energy(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Crosscheck(args)) => crosscheck_cmd::run(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Probe(args)) => probe_cmd::probe(&args).map(|()| ExitCode::SUCCESS),
        Some(Command::Bench(BenchCommand::ParityRef(args))) => {
            crate::pytorch::parity_ref(&args).map(|()| ExitCode::SUCCESS)
        }
        Some(Command::Bench(BenchCommand::Infer(args))) => {
            infer_cmds::bench_infer(&args).map(|_| ExitCode::SUCCESS)
        }
    }
}

/// The one-line message of a failed command: the error and its causes joined by ": ",
/// leaving out a cause whose text the message already holds (library errors such as
/// `path: No such file or directory` carry their source in their own text, so printing
/// the chain as it is would say the cause twice).
pub fn error_message(err: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if msg.contains(&text) {
            continue;
        }
        if !msg.is_empty() {
            msg.push_str(": ");
        }
        msg.push_str(&text);
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cause_already_in_the_message_is_said_once() {
        let missing = std::path::Path::new("/nonexistent/lsdppo/data.demos");
        let err = anyhow::Error::new(sim::Dataset::read(missing, None).expect_err("missing"))
            .context("loading the demonstrations");
        let msg = error_message(&err);
        assert_eq!(msg.matches("os error 2").count(), 1, "{msg}");
        assert!(
            msg.starts_with("loading the demonstrations: /nonexistent/lsdppo/data.demos"),
            "{msg}"
        );
        // Distinct causes are all kept.
        let err = anyhow::anyhow!("inner").context("middle").context("outer");
        assert_eq!(error_message(&err), "outer: middle: inner");
    }
}
