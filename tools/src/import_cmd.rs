//! `lsdppo import`: a safetensors file in the export conventions (one `lsdppo export`
//! wrote, or a PyTorch model saved by `python -m lsdppo_ref.save`) back into an
//! infer-core blob, through the same blob writer as `lsdppo export`. Not for the reading
//! and its checks (that is `train::import`).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde_json::json;
use train::export::{task_name, write_atomic};

/// Arguments of `lsdppo import`.
#[derive(Debug, Args)]
#[command(after_help = "\
The file must hold the metadata `format` = `pt` and `sdp_config` (the network config as \
JSON), every tensor of that network (`time.fc1.weight` [out, in], `….bias` [out], \
LayerNorm `….norm.weight` / `….norm.bias` [n]) and `normalization.obs_min|obs_max|\
action_min|action_max`, all F32. Optional metadata (defaults when missing): `task` \
(hatch|stow|cap|panel|drawer|none; none), `weight_bits` (8|16|32; 16), `with_f32` \
(true|false; true), `std_floor` (0.001). `lsdppo export` writes all of them, so \
importing its safetensors gives its blob byte for byte.

Example (a PyTorch model to a flight blob):
  python -m lsdppo_ref.save --config cfg.json --out m.safetensors --task hatch
  lsdppo import --safetensors m.safetensors --out m.sdp
  lsdppo eval --model m.sdp --task hatch --backend f32 --episodes 10")]
pub struct ImportArgs {
    /// The safetensors file (written by `lsdppo export` or `python -m lsdppo_ref.save`).
    #[arg(long)]
    pub safetensors: PathBuf,
    /// Output blob.
    #[arg(long)]
    pub out: PathBuf,
    /// Bits of the quantized weights (default: the file's `weight_bits`, else 16).
    #[arg(long, value_parser = crate::train_cmds::parse_bits)]
    pub weight_bits: Option<u8>,
    /// Leave the f32 weights out (a flight blob; infer-core's f32 path then refuses it),
    /// whatever the file's `with_f32` says.
    #[arg(long)]
    pub no_f32: bool,
    /// Replace an existing --out (refused otherwise).
    #[arg(long)]
    pub force: bool,
    /// Print one JSON object as the last line of stdout.
    #[arg(long)]
    pub json: bool,
}

/// `lsdppo import`.
pub fn import(args: &ImportArgs) -> Result<()> {
    if args.out == args.safetensors {
        bail!(
            "--out {} is the input file; name the blob, e.g. {}",
            args.out.display(),
            args.out.with_extension("sdp").display()
        );
    }
    if args.out.exists() && !args.force {
        bail!("{} exists; pass --force to replace it", args.out.display());
    }
    let bytes = std::fs::read(&args.safetensors)
        .with_context(|| format!("reading {}", args.safetensors.display()))?;
    let imported = train::import::read_safetensors(&bytes)
        .with_context(|| args.safetensors.display().to_string())?;
    let mut opts = imported.options;
    if let Some(bits) = args.weight_bits {
        opts.weight_bits = bits;
    }
    if args.no_f32 {
        opts.with_f32 = false;
    }
    let blob = imported
        .blob(opts)
        .with_context(|| args.safetensors.display().to_string())?;
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    write_atomic(&args.out, &blob)?;
    let kind = match imported.net.config.kind {
        train::sdp::NetKind::Snn => "snn",
        train::sdp::NetKind::Ann => "ann",
    };
    println!(
        "{}: {} bytes (i{} weights{}), {kind} network of {} parameters from {}; task {}",
        args.out.display(),
        blob.len(),
        opts.weight_bits,
        if opts.with_f32 { " + f32" } else { "" },
        imported.params.len(),
        args.safetensors.display(),
        task_name(opts.task)
    );
    if args.json {
        println!(
            "{}",
            json!({"out": args.out.display().to_string(), "blob_bytes": blob.len(),
                   "weight_bits": opts.weight_bits, "with_f32": opts.with_f32,
                   "std_floor": opts.std_floor.to_string().parse::<f64>().ok(), "task": task_name(opts.task), "kind": kind,
                   "parameters": imported.params.len(),
                   "safetensors": args.safetensors.display().to_string()})
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests;
