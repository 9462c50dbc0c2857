//! `tools`: the library behind the `lsdppo` command line, so tests can call what the
//! binary does.
//!
//! What it is for: argument parsing, subcommands that drive the other crates, progress
//! bars, printed tables and `--json` summaries. What it is not for: any algorithm — those
//! live in the crates it calls (results tables, run folders and plots in `report`, energy
//! counting in `train::energy`). It may depend on every crate of the workspace.

pub mod baseline_cmd;
pub mod bench_finetune;
pub mod cli;
pub mod cpu;
pub mod crosscheck_cmd;
pub mod demo_cmds;
pub mod energy_budget;
pub mod finetune_cmd;
pub mod import_cmd;
pub mod infer_cmds;
pub mod probe_cmd;
pub mod pytorch;
pub mod quickstart;
pub mod report_cmd;
pub mod sim_cmds;
pub mod sweep_cmd;
pub mod train_cmds;

/// Fixtures shared by the unit tests of the subcommands.
#[cfg(test)]
pub(crate) mod test_support {
    /// A dataset of two random-action hatch episodes of `steps` control steps each.
    pub(crate) fn random_hatch_dataset(steps: usize) -> sim::Dataset {
        let spec = sim::Env::new("hatch", sim::Params::default())
            .expect("env")
            .spec()
            .clone();
        let eps: Vec<sim::Episode> = (0..2)
            .map(|s| {
                sim::bench::random_episode("hatch", &sim::Params::default(), s, steps)
                    .expect("episode")
            })
            .collect();
        sim::Dataset::new(spec, eps).expect("dataset")
    }
}
