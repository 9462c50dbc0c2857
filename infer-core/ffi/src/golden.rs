//! The Rust side of the C and Cortex-M checks (host only): the spec, seed and observation
//! of the committed golden blob (`infer-core/ffi/golden/model.bin`), the budget configs a
//! flight team plans with, and a C header of the bits and counts infer-core's Rust API
//! computes for a blob — what the C test and the emulated-target program must reproduce.
//! The reference is computed from a blob the writer regenerates from the spec, never from
//! the file the C side loads, so a changed byte in that file makes the C checks fail.
//! Used by `examples/golden.rs` and the tests; not part of the C API.

use std::fmt::Write as _;
use std::string::String;
use std::vec;
use std::vec::Vec;

use infer_core::synthetic::SyntheticSource;
use infer_core::{
    ActError, ActOptions, I16F16, Model, ModelSpec, NoiseMode, Numeric, OpCounts, SdliParams,
    Workspace, WriteError, act, blob_len, write_blob,
};

/// Seed of the synthetic weights of the golden blob.
pub const GOLDEN_WEIGHT_SEED: u64 = 20;
/// Seed of the `act` calls the checks make.
pub const GOLDEN_ACT_SEED: u64 = 11;

/// The shape of the committed golden blob: a small SNN with SDLI, a fine-tuned weight set
/// and f32 weights, so both numeric paths, the SDLI gate and the weight-set switch run.
pub const fn golden_spec() -> ModelSpec {
    let mut s = ModelSpec::cpu_default(9, 7);
    s.horizon = 2;
    s.hidden = 16;
    s.cond_hidden = 16;
    s.cond_out = 8;
    s.time_dim = 8;
    s.time_hidden = 16;
    s.time_out = 8;
    s.k_steps = 6;
    s.k_finetune = 3;
    s.blocks = 2;
    s.has_finetuned = true;
    s.sdli = Some(SdliParams::PAPER);
    s
}

/// A flight configuration of the budget table.
#[derive(Debug, Clone, Copy)]
pub struct BudgetConfig {
    /// Short name, also the firmware and file stem ("cpu-i16", ...).
    pub name: &'static str,
    /// Its spec (fixed-point weights only: what flies).
    pub spec: ModelSpec,
}

/// The committed network configurations, as flown: 34 observations (the largest cabin
/// task, cap: 9 robot + 25 object) and 7 actions, fixed-point weights only, 16- and 8-bit
/// weights.
pub const fn budget_configs() -> [BudgetConfig; 4] {
    const fn flight(mut s: ModelSpec, bits: u8) -> ModelSpec {
        s.has_f32 = false;
        s.weight_bits = bits;
        s
    }
    [
        BudgetConfig {
            name: "cpu-i16",
            spec: flight(ModelSpec::cpu_default(34, 7), 16),
        },
        BudgetConfig {
            name: "cpu-i8",
            spec: flight(ModelSpec::cpu_default(34, 7), 8),
        },
        BudgetConfig {
            name: "paper-i16",
            spec: flight(ModelSpec::paper(34, 7), 16),
        },
        BudgetConfig {
            name: "paper-i8",
            spec: flight(ModelSpec::paper(34, 7), 8),
        },
    ]
}

/// The config called `name`: "golden" or one of [`budget_configs`].
pub fn config(name: &str) -> Option<ModelSpec> {
    if name == "golden" {
        return Some(golden_spec());
    }
    budget_configs()
        .iter()
        .find(|c| c.name == name)
        .map(|c| c.spec)
}

/// The blob of `spec` with the golden synthetic weights.
pub fn blob(spec: &ModelSpec) -> Result<Vec<u8>, WriteError> {
    let mut b = vec![0u8; blob_len(spec)?];
    let n = write_blob(
        spec,
        &SyntheticSource::new(*spec, GOLDEN_WEIGHT_SEED),
        &mut b,
    )?;
    b.truncate(n);
    Ok(b)
}

/// The observation of the checks, in Q16.16: values in [−1.5, 1.5] on a 1/64 grid (so
/// the f32 path sees exactly the same numbers).
pub fn observation(obs_dim: usize) -> Vec<I16F16> {
    (0..obs_dim)
        .map(|i| I16F16::from_bits(((i as i32 * 37) % 193 - 96) << 10))
        .collect()
}

/// One chunk and its counts.
#[derive(Debug, Clone)]
pub struct Chunk<V> {
    /// The action chunk.
    pub out: Vec<V>,
    /// What ran.
    pub counts: OpCounts,
}

/// Runs one chunk of `model` from the check observation with DDPM noise and the golden
/// seed, on path `V`.
pub fn run<V: Numeric>(model: &Model<'_>, obs: &[V]) -> Result<Chunk<V>, ActError> {
    let size = model.workspace_size();
    let mut values = vec![V::Work::default(); size.values];
    let mut spikes = vec![0u8; size.spikes];
    let mut ws = Workspace::new(&mut values, &mut spikes);
    let mut counts = OpCounts::default();
    let mut out = vec![V::default(); model.spec().chunk_len()];
    let opts = ActOptions {
        seed: GOLDEN_ACT_SEED,
        noise: NoiseMode::Ddpm,
    };
    act(model, obs, opts, &mut ws, &mut counts, &mut out)?;
    Ok(Chunk { out, counts })
}

/// The twelve totals in the order of the C struct `lsdppo_counts_t`.
pub fn totals(c: &OpCounts) -> [u64; 12] {
    crate::LsdppoCounts::of(c).to_array()
}

fn list<T: core::fmt::Display>(items: impl IntoIterator<Item = T>) -> String {
    let mut s = String::new();
    for (i, v) in items.into_iter().enumerate() {
        let sep = if i % 6 == 0 { "\n    " } else { " " };
        let _ = write!(s, "{sep}{v},");
    }
    s
}

/// A C header with the check inputs and what infer-core's Rust API computes for `spec`
/// (fixed path always; the f32 path too when the blob has f32 weights).
pub fn reference_header(name: &str, spec: &ModelSpec) -> Result<String, String> {
    let bytes = blob(spec).map_err(|e| std::format!("{e}"))?;
    let model = Model::from_bytes(&bytes).map_err(|e| std::format!("{e}"))?;
    let obs = observation(spec.obs_dim as usize);
    let fixed = run::<I16F16>(&model, &obs).map_err(|e| std::format!("{e}"))?;
    let mut h = String::new();
    let _ = writeln!(
        h,
        "/* Reference of config \"{name}\": computed by infer-core's Rust API on the host\n \
         * (cargo run -p infer-core-ffi --example golden -- header {name}). Generated; do not edit. */"
    );
    let _ = writeln!(h, "#include <stdint.h>");
    let _ = writeln!(h, "#define REF_NAME \"{name}\"");
    let _ = writeln!(h, "#define REF_BLOB_LEN {}u", bytes.len());
    let crc = infer_core::crc::crc32(&bytes[..bytes.len().saturating_sub(4)]);
    let _ = writeln!(h, "#define REF_BLOB_CRC 0x{crc:08x}u");
    let _ = writeln!(h, "#define REF_SEED {}u", GOLDEN_ACT_SEED);
    let _ = writeln!(h, "#define REF_OBS_LEN {}u", obs.len());
    let _ = writeln!(h, "#define REF_CHUNK_LEN {}u", fixed.out.len());
    let ws = model.workspace_size();
    let _ = writeln!(h, "#define REF_WS_VALUES {}u", ws.values);
    let _ = writeln!(h, "#define REF_WS_SPIKES {}u", ws.spikes);
    let _ = writeln!(
        h,
        "static const int32_t ref_obs_q16[REF_OBS_LEN] = {{{}\n}};",
        list(obs.iter().map(|v| v.to_bits()))
    );
    let _ = writeln!(
        h,
        "static const int32_t ref_chunk_fixed[REF_CHUNK_LEN] = {{{}\n}};",
        list(fixed.out.iter().map(|v| v.to_bits()))
    );
    let _ = writeln!(
        h,
        "static const uint64_t ref_counts_fixed[12] = {{{}\n}};",
        list(totals(&fixed.counts).iter().map(|v| std::format!("{v}u")))
    );
    if spec.has_f32 {
        let obs_f: Vec<f32> = obs.iter().map(|v| v.to_num::<f32>()).collect();
        let f = run::<f32>(&model, &obs_f).map_err(|e| std::format!("{e}"))?;
        let _ = writeln!(h, "#define REF_HAS_F32 1");
        let _ = writeln!(
            h,
            "static const uint32_t ref_obs_f32_bits[REF_OBS_LEN] = {{{}\n}};",
            list(obs_f.iter().map(|v| std::format!("0x{:08x}u", v.to_bits())))
        );
        let _ = writeln!(
            h,
            "static const uint32_t ref_chunk_f32_bits[REF_CHUNK_LEN] = {{{}\n}};",
            list(f.out.iter().map(|v| std::format!("0x{:08x}u", v.to_bits())))
        );
        let _ = writeln!(
            h,
            "static const uint64_t ref_counts_f32[12] = {{{}\n}};",
            list(totals(&f.counts).iter().map(|v| std::format!("{v}u")))
        );
    } else {
        let _ = writeln!(h, "#define REF_HAS_F32 0");
    }
    Ok(h)
}
