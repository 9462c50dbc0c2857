//! `lsdppo baseline gbc`: trains the Gaussian behaviour-cloning baseline on a demonstration
//! file and evaluates it like every other method (same episodes, seeds and `eval.json`
//! shape, MACs priced by infer-core's energy presets), so `lsdppo report` can set it
//! beside the diffusion policies. Not for the GBC mathematics (see `train::gbc`).

use std::io::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use train::eval::{Backend, EvalConfig};
use train::export::write_atomic;
use train::gbc::{GbcCheckpoint, GbcConfig};

/// Which baseline to run.
#[derive(Debug, Subcommand)]
pub enum BaselineCommand {
    /// Gaussian behaviour cloning (MLP mean and log-std of the action chunk).
    Gbc(GbcArgs),
}

/// Arguments of `lsdppo baseline gbc`.
#[derive(Debug, Args)]
pub struct GbcArgs {
    /// Demonstrations (`lsdppo demos`).
    #[arg(long)]
    pub demos: PathBuf,
    /// Run directory (gbc.ckpt, metrics.jsonl, loss.svg, eval.json, episode.demos).
    #[arg(long)]
    pub out: PathBuf,
    /// Training epochs.
    #[arg(long, default_value_t = 100)]
    pub epochs: usize,
    /// Peak learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    /// Seed of initialisation and batching.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Evaluation episodes (0: train only).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Base seed of the evaluation episodes.
    #[arg(long, default_value_t = 1)]
    pub eval_seed: u64,
    /// Replace an existing gbc.ckpt in --out.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object (the evaluation) as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo baseline …`.
pub fn baseline(cmd: &BaselineCommand) -> Result<()> {
    match cmd {
        BaselineCommand::Gbc(args) => gbc(args),
    }
}

fn gbc(args: &GbcArgs) -> Result<()> {
    let ckpt = args.out.join("gbc.ckpt");
    if ckpt.exists() && !args.force {
        bail!("{} exists; pass --force to retrain", ckpt.display());
    }
    let data = sim::Dataset::read(&args.demos, None)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let cfg = GbcConfig {
        epochs: args.epochs,
        lr: args.lr,
        seed: args.seed,
        ..Default::default()
    };
    let pb = ProgressBar::new(args.epochs as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_prefix(format!("gbc {}", data.spec.name));
    let ck = train::gbc::train(&data, &cfg, |e, loss| {
        pb.set_position(e as u64);
        pb.set_message(format!("NLL {loss:.4}"));
    })?;
    pb.finish_and_clear();
    ck.save(&ckpt)?;
    let mut lines = String::new();
    for (e, l) in ck.losses.iter().enumerate() {
        lines.push_str(&serde_json::json!({"epoch": e + 1, "loss": l}).to_string());
        lines.push('\n');
    }
    write_atomic(&args.out.join("metrics.jsonl"), lines.as_bytes())?;
    let svg = crate::quickstart::line_svg("GBC negative log-likelihood", "NLL", &ck.losses);
    write_atomic(&args.out.join("loss.svg"), svg.as_bytes())?;
    println!(
        "{}: GBC trained for {} epochs on {} demonstrations, final NLL {:.4}, {} MACs per chunk; {}",
        ck.task,
        args.epochs,
        data.episodes.len(),
        ck.losses.last().copied().unwrap_or(f32::NAN),
        ck.net.macs(&ck.params),
        ckpt.display()
    );
    if args.episodes == 0 {
        return Ok(());
    }
    let r = evaluate(&ck, args)?;
    let mut f = std::fs::File::create(args.out.join("eval.json.tmp"))?;
    writeln!(f, "{}", crate::train_cmds::eval_json(&r))?;
    std::fs::rename(args.out.join("eval.json.tmp"), args.out.join("eval.json"))?;
    crate::train_cmds::save_success(
        &r,
        &args.out.join("episode.demos"),
        &format!("lsdppo baseline gbc --out {}", args.out.display()),
        args.eval_seed,
    )?;
    println!("{}", crate::train_cmds::eval_line(&r));
    if args.json {
        println!("{}", crate::train_cmds::eval_json(&r));
    }
    Ok(())
}

fn evaluate(ck: &GbcCheckpoint, args: &GbcArgs) -> Result<train::eval::EvalResult> {
    let cfg = EvalConfig {
        task: ck.task.clone(),
        episodes: args.episodes,
        seed: args.eval_seed,
        backend: Backend::F32,
        max_episode_steps: None,
        end_on_success: false,
    };
    eprintln!(
        "evaluating {} episodes of GBC on {}…",
        args.episodes, ck.task
    );
    Ok(train::gbc::evaluate(ck, &cfg)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gbc_trains_and_evaluates_end_to_end_on_a_tiny_dataset() {
        let dir = std::env::temp_dir().join(format!("lsdppo-gbc-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("mkdir");
        // Two random-action episodes of the hatch task stand in for demonstrations.
        let spec = sim::Env::new("hatch", sim::Params::default())
            .expect("env")
            .spec()
            .clone();
        let eps: Vec<sim::Episode> = (0..2)
            .map(|s| {
                sim::bench::random_episode("hatch", &sim::Params::default(), s, 40)
                    .expect("episode")
            })
            .collect();
        let data = sim::Dataset::new(spec, eps).expect("dataset");
        let demos = dir.join("d.demos");
        data.write(&demos).expect("write");
        let args = GbcArgs {
            demos,
            out: dir.join("gbc"),
            epochs: 3,
            lr: 1e-3,
            seed: 0,
            episodes: 2,
            eval_seed: 1,
            force: false,
            json: false,
        };
        gbc(&args).expect("train and evaluate");
        let v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(args.out.join("eval.json")).expect("eval.json"),
        )
        .expect("json");
        assert_eq!(v["episodes"], 2);
        assert!(v["ann_energy_uj_per_chunk"].is_null());
        let ck = GbcCheckpoint::load(&args.out.join("gbc.ckpt")).expect("checkpoint");
        // Counted energy = the MACs of one forward pass per chunk at 4.6 pJ.
        let e = v["energy_uj_per_chunk"].as_f64().expect("energy");
        let want = ck.net.macs(&ck.params) as f64 * 4.6e-6;
        assert!((e - want).abs() < 1e-9 * want.max(1.0), "{e} vs {want}");
        // The report reads it like any other method.
        let entry = crate::report_cmd::read_entry("hatch", "gbc", &args.out.join("eval.json"))
            .expect("report entry");
        assert!(entry.ec.is_some());
        assert!(
            gbc(&args).is_err(),
            "an existing checkpoint is not overwritten"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
