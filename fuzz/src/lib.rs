//! `fuzz`: a seeded mutation fuzzer of every reader that takes an artifact from disk — the
//! model blob (`infer_core::Model::from_bytes`, then `act` on both paths), the dataset
//! (`sim::Dataset::read`), the pretraining checkpoint (`train::pretrain::Checkpoint::load`,
//! then export of its weights into a blob) and the safetensors file of `lsdppo import`
//! (`train::import::read_safetensors`, then its blob on both paths) — on stable Rust, with
//! no instrumentation.
//!
//! Each case takes a valid seed artifact built in-process and applies 1–6 mutations drawn
//! from one seeded stream: byte flips, truncation, insertion, and edits aimed at the header
//! fields (for safetensors also edits of the header JSON: a shape, dtype, offset, tensor
//! name, config field or export option); half of the cases are then resealed with a
//! correct checksum (safetensors: header length) so they reach the validators behind it. A reader may accept or reject a case; it may not panic, abort or
//! return garbage (an accepted blob must give finite actions or a typed error for valid,
//! NaN, infinite and huge observations). Panics are caught, counted and written as
//! reproducers (`<out>/<target>-<case>.bin`) so a fix can be checked on the exact input.
//! The same seed gives the same cases, so a reported case can be rerun alone.
//!
//! Not for coverage-guided fuzzing (cargo-fuzz and AFL++ need nightly or extra tools;
//! this runs in CI as it is).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod targets;

pub use targets::Target;

/// What a run found.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Tally {
    /// Cases run.
    pub cases: u64,
    /// Cases the reader accepted (and that then ran without fault).
    pub loaded: u64,
    /// Cases the reader rejected with an error.
    pub rejected: u64,
    /// Cases that panicked (each written as a reproducer).
    pub panicked: u64,
    /// Accepted cases that then misbehaved without panicking (non-finite actions from
    /// an `Ok`): a bug of its own kind, also written as a reproducer.
    pub misbehaved: u64,
}

/// How one case ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Read and exercised without fault.
    Loaded,
    /// Refused with an error.
    Rejected,
    /// Accepted, then produced something it must not (the message says what).
    Misbehaved(&'static str),
}

/// The mutated input of case `case` of a run seeded `seed` on `target`.
pub fn case_input(target: Target, seed: &[u8], run_seed: u64, case: u64) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(sim::seed::derive(run_seed, case));
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=6) {
        if !target.mutate_structure(&mut b, &mut rng) {
            mutate(&mut b, target.header_len(), &mut rng);
        }
    }
    if rng.random_bool(0.5) {
        target.reseal(&mut b);
    }
    b
}

fn mutate(b: &mut Vec<u8>, header: usize, rng: &mut ChaCha8Rng) {
    if b.is_empty() {
        b.push(rng.random());
        return;
    }
    let n = b.len();
    match rng.random_range(0..6) {
        // Flip bits of one byte.
        0 => {
            let i = rng.random_range(0..n);
            b[i] ^= 1 << rng.random_range(0..8);
        }
        // Overwrite one byte.
        1 => {
            let i = rng.random_range(0..n);
            b[i] = rng.random();
        }
        // Truncate.
        2 => b.truncate(rng.random_range(0..n)),
        // Insert a few bytes.
        3 => {
            let i = rng.random_range(0..=n);
            let k = rng.random_range(1..=8);
            for _ in 0..k {
                b.insert(i, rng.random());
            }
        }
        // An edit aimed at the header: a field set to an extreme value.
        4 => {
            let i = rng.random_range(0..header.min(n));
            let v: [u8; 4] = match rng.random_range(0..5) {
                0 => [0; 4],
                1 => [0xFF; 4],
                2 => f32::NAN.to_le_bytes(),
                3 => 3e38f32.to_le_bytes(),
                _ => rng.random::<u32>().to_le_bytes(),
            };
            let end = (i + 4).min(n);
            b[i..end].copy_from_slice(&v[..end - i]);
        }
        // A 4-byte value anywhere set to an extreme float (weights, tables, numbers).
        _ => {
            let i = rng.random_range(0..n);
            let v = [f32::NAN, f32::INFINITY, -3e38, 3e38, 1e-40][rng.random_range(0..5)];
            let end = (i + 4).min(n);
            b[i..end].copy_from_slice(&v.to_le_bytes()[..end - i]);
        }
    }
}

/// Runs `cases` cases of `target` from `run_seed`, writing reproducers of panics and
/// misbehaviour into `out` (created when the first one is written). `progress` is called
/// every 1,000 cases with the tally so far.
pub fn run(
    target: Target,
    run_seed: u64,
    cases: u64,
    out: &Path,
    mut progress: impl FnMut(&Tally),
) -> anyhow::Result<Tally> {
    let seed = target.seed_artifact()?;
    let scratch = scratch_dir(target)?;
    let mut t = Tally::default();
    // Panics are expected findings here: keep their messages off the terminal.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for case in 0..cases {
        let input = case_input(target, &seed, run_seed, case);
        let result = catch_unwind(AssertUnwindSafe(|| target.exercise(&input, &scratch)));
        t.cases += 1;
        match result {
            Ok(Outcome::Loaded) => t.loaded += 1,
            Ok(Outcome::Rejected) => t.rejected += 1,
            Ok(Outcome::Misbehaved(_)) => {
                t.misbehaved += 1;
                save(out, target, case, &input)?;
            }
            Err(_) => {
                t.panicked += 1;
                save(out, target, case, &input)?;
            }
        }
        if (case + 1) % 1000 == 0 {
            progress(&t);
        }
    }
    std::panic::set_hook(hook);
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(t)
}

fn scratch_dir(target: Target) -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!(
        "lsdppo-fuzz-{}-{}",
        target.name(),
        std::process::id()
    ));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

fn save(out: &Path, target: Target, case: u64, input: &[u8]) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
    let p = out.join(format!("{}-{case}.bin", target.name()));
    sim::fsio::write_atomic(&p, input)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_same_seed_gives_the_same_cases_and_another_seed_others() {
        let seed = Target::Blob.seed_artifact().expect("seed");
        let a = case_input(Target::Blob, &seed, 5, 17);
        assert_eq!(a, case_input(Target::Blob, &seed, 5, 17));
        assert_ne!(a, case_input(Target::Blob, &seed, 6, 17));
        assert_ne!(a, seed, "a case differs from its seed");
    }

    #[test]
    fn the_safetensors_seed_imports_and_resealing_fixes_its_header_length() {
        let seed = Target::Safetensors.seed_artifact().expect("seed");
        let imp = train::import::read_safetensors(&seed).expect("the seed imports");
        assert_eq!(imp.options.task, 0);
        assert!(imp.net.config.sdli.is_some());
        // Two spaces more in the header: the length field no longer matches.
        let n = u64::from_le_bytes(seed[..8].try_into().expect("8 bytes")) as usize;
        let mut b = seed[..8 + n].to_vec();
        b.extend_from_slice(b"        ");
        b.extend_from_slice(&seed[8 + n..]);
        assert!(train::import::read_safetensors(&b).is_err());
        Target::Safetensors.reseal(&mut b);
        train::import::read_safetensors(&b).expect("resealed");
    }

    #[test]
    fn header_edits_of_safetensors_reach_the_import_checks() {
        // Across seeded cases, the header-JSON edits produce each kind of typed refusal
        // (not only parse errors), so they test the checks behind the parser.
        let seed = Target::Safetensors.seed_artifact().expect("seed");
        let mut seen = std::collections::BTreeSet::new();
        for case in 0..400 {
            let mut rng = ChaCha8Rng::seed_from_u64(case);
            let mut b = seed.clone();
            if !targets::mutate_safetensors_header(&mut b, &mut rng) {
                continue;
            }
            if let Err(train::Error::Import(e)) = train::import::read_safetensors(&b) {
                let text = e.to_string();
                seen.insert(
                    text.split_whitespace()
                        .take(2)
                        .collect::<Vec<_>>()
                        .join(" "),
                );
            }
        }
        for want in ["tensor `", "metadata `", "not a"] {
            assert!(seen.iter().any(|s| s.starts_with(want)), "{want}: {seen:?}");
        }
    }

    #[test]
    fn resealing_makes_a_mutated_blob_pass_the_checksum() {
        let mut b = Target::Blob.seed_artifact().expect("seed");
        b[200] ^= 0x40;
        assert_eq!(
            infer_core::Model::from_bytes(&b).err(),
            Some(infer_core::ModelError::ChecksumMismatch)
        );
        Target::Blob.reseal(&mut b);
        assert_ne!(
            infer_core::Model::from_bytes(&b).err(),
            Some(infer_core::ModelError::ChecksumMismatch)
        );
    }
}
