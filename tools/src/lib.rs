//! `tools`: the library behind the `lsdppo` command line, so tests can call what the
//! binary does.
//!
//! What it is for: argument parsing, subcommands that drive the other crates, progress
//! bars, `--json` summaries, reports and plots. What it is not for: any algorithm — those
//! live in the crates it calls. It may depend on every crate of the workspace.

pub mod baseline_cmd;
pub mod cli;
pub mod demo_cmds;
pub mod finetune_cmd;
pub mod infer_cmds;
pub mod quickstart;
pub mod report_cmd;
pub mod sim_cmds;
pub mod train_cmds;
