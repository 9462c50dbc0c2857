//! Energy of one action chunk of a synthetic model: the one place that builds a seeded
//! synthetic blob of a shape, draws its seeded observation, and runs infer-core's counting
//! kernel for one chunk on the fixed-point or f32 path.
//!
//! What it is for: `lsdppo energy` and `lsdppo bench infer` (named preset shapes), the ANN
//! reference that evaluation prints beside a model's counted energy, and the paper-width
//! prices of `lsdppo report`. What it is not for: the counting itself (that is
//! `infer-core`, which counts what it executes) or energy of real rollouts (evaluation sums
//! the counts of the chunks it ran).

use infer_core::synthetic::SyntheticSource;
use infer_core::{
    ActOptions, EnergyModel, I16F16, Model, ModelKind, ModelSpec, NoiseMode, Numeric, OpCounts,
    Workspace, act, blob_len, write_blob,
};

use crate::{Error, Result};

/// Named model shapes of synthetic models.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// The project's CPU default: widths 256, M = 2, T = 3, K = 20, condition [256, 64].
    Cpu,
    /// The paper's widths: 2048, M = 1, time 32, condition [512, 64], K = 20.
    Paper,
}

/// Numeric path of infer-core.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    /// Integer fixed point (what flies).
    Fixed,
    /// f32 reference.
    F32,
}

fn infer_err(e: impl std::fmt::Display) -> Error {
    Error::Infer(e.to_string())
}

/// The spec of a preset shape of `kind` (7 action dims), observation length `obs_dim`.
pub fn preset_spec(preset: Preset, kind: ModelKind, obs_dim: u16) -> ModelSpec {
    let snn = match preset {
        Preset::Cpu => ModelSpec::cpu_default(obs_dim, 7),
        Preset::Paper => ModelSpec::paper(obs_dim, 7),
    };
    match kind {
        ModelKind::Snn => snn,
        ModelKind::Ann => snn.ann_equivalent(),
    }
}

/// The paper-width version of `spec`: same kind, chunk, K, K', T and SDLI; widths of the
/// paper preset.
pub fn paper_width_spec(spec: &ModelSpec) -> ModelSpec {
    let wide = ModelSpec::paper(spec.obs_dim, spec.action_dim);
    let snn = ModelSpec {
        horizon: spec.horizon,
        k_steps: spec.k_steps,
        k_finetune: spec.k_finetune,
        snn_t: spec.snn_t,
        sdli: spec.sdli,
        has_finetuned: false,
        task: spec.task,
        ..wide
    };
    match spec.kind {
        ModelKind::Snn => snn,
        ModelKind::Ann => snn.ann_equivalent(),
    }
}

/// The blob of `spec` with infer-core's seeded synthetic weights.
pub fn synthetic_blob(spec: &ModelSpec, seed: u64) -> Result<Vec<u8>> {
    let mut blob = vec![0u8; blob_len(spec).map_err(infer_err)?];
    write_blob(spec, &SyntheticSource::new(*spec, seed), &mut blob).map_err(infer_err)?;
    Ok(blob)
}

/// An observation inside the model's normalisation range, from `seed`.
pub fn observation(model: &Model<'_>, seed: u64) -> Vec<f32> {
    let mut rng = infer_core::rng::SplitMix64::new(seed ^ 0x0b5e_7a7e);
    (0..model.spec().obs_dim as usize)
        .map(|i| {
            let (lo, hi) = model.obs_bounds(i).unwrap_or((-1.0, 1.0));
            let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
            lo + (hi - lo) * u
        })
        .collect()
}

/// Caller-owned buffers for `act` on one model.
#[derive(Debug)]
pub struct Buffers<V: Numeric> {
    values: Vec<V::Work>,
    spikes: Vec<u8>,
    out: Vec<V>,
}

impl<V: Numeric> Buffers<V> {
    /// Buffers sized for `model`.
    pub fn new(model: &Model<'_>) -> Self {
        let size = model.workspace_size();
        Self {
            values: vec![V::Work::default(); size.values],
            spikes: vec![0; size.spikes],
            out: vec![V::default(); model.spec().chunk_len()],
        }
    }

    /// One action chunk; the counts are added to `counts`.
    pub fn act(
        &mut self,
        model: &Model<'_>,
        obs: &[V],
        opts: ActOptions,
        counts: &mut OpCounts,
    ) -> Result<&[V]> {
        let mut ws = Workspace::new(&mut self.values, &mut self.spikes);
        act(model, obs, opts, &mut ws, counts, &mut self.out).map_err(infer_err)?;
        Ok(&self.out)
    }
}

/// The sampler options of every counted chunk: DDPM noise from `seed`.
pub fn act_options(seed: u64) -> ActOptions {
    ActOptions {
        seed,
        noise: NoiseMode::Ddpm,
    }
}

/// The raw observation `obs` in infer-core's fixed-point input type (saturating).
pub fn quantize(obs: &[f32]) -> Vec<I16F16> {
    obs.iter()
        .map(|&v| I16F16::saturating_from_num(v))
        .collect()
}

/// Runs one chunk of `model` on `path` from observation `obs` and sampler seed `seed`, and
/// returns the counts.
pub fn count_chunk(model: &Model<'_>, obs: &[f32], seed: u64, path: Path) -> Result<OpCounts> {
    let mut counts = OpCounts::default();
    let opts = act_options(seed);
    match path {
        Path::F32 => {
            Buffers::<f32>::new(model).act(model, obs, opts, &mut counts)?;
        }
        Path::Fixed => {
            Buffers::<I16F16>::new(model).act(model, &quantize(obs), opts, &mut counts)?;
        }
    }
    Ok(counts)
}

/// The counts of one chunk of the synthetic model of `spec` (weights, observation and
/// sampler all from `seed`) on `path`.
pub fn synthetic_counts(spec: &ModelSpec, seed: u64, path: Path) -> Result<OpCounts> {
    let blob = synthetic_blob(spec, seed)?;
    let model = Model::from_bytes(&blob).map_err(infer_err)?;
    count_chunk(&model, &observation(&model, seed), seed, path)
}

/// FP32 45 nm energy (µJ) of one chunk of the ANN diffusion MLP with the widths of `spec`
/// (synthetic weights of seed 0, zero observation, sampler seed 0, f32 path): the ANN
/// reference evaluation reports beside a model's counted energy. An ANN's MAC count does
/// not depend on the observation.
pub fn ann_reference_energy(spec: &ModelSpec) -> Result<f64> {
    let mut ann_spec = spec.ann_equivalent();
    // The reference runs the f32 path whatever the model's own blob keeps (a flight blob
    // without f32 weights made `lsdppo eval --backend fixed` fail here).
    ann_spec.has_f32 = true;
    let blob = synthetic_blob(&ann_spec, 0)?;
    let ann = Model::from_bytes(&blob).map_err(infer_err)?;
    let obs = vec![0.0f32; usize::from(ann_spec.obs_dim)];
    let counts = count_chunk(&ann, &obs, 0, Path::F32)?;
    Ok(EnergyModel::FP32_45NM.of(&counts))
}

/// FP32 45 nm energy (µJ) of one chunk of the paper-width version of the model in `blob`
/// ([`paper_width_spec`], synthetic weights, observation and sampler of seed 0, fixed-point
/// path), in the executed accounting (what the kernels ran).
pub fn paper_width_energy(blob: &[u8]) -> Result<f64> {
    paper_width_energies(blob).map(|(executed, _)| executed)
}

/// [`paper_width_energy`] in both accountings: (executed, paper — every layer at every
/// denoising step), FP32 45 nm µJ per chunk.
pub fn paper_width_energies(blob: &[u8]) -> Result<(f64, f64)> {
    let model = Model::from_bytes(blob).map_err(infer_err)?;
    let counts = synthetic_counts(&paper_width_spec(model.spec()), 0, Path::Fixed)?;
    let e = EnergyModel::FP32_45NM;
    Ok((e.of(&counts), e.of_paper(&counts)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ann_reference_of_a_blob_without_f32_weights_is_the_same() {
        let mut s = ModelSpec::cpu_default(9, 3);
        (s.hidden, s.cond_hidden, s.k_steps, s.k_finetune) = (16, 12, 4, 2);
        let with = ann_reference_energy(&s).expect("with f32");
        s.has_f32 = false;
        let without = ann_reference_energy(&s).expect("a flight blob's spec");
        assert_eq!(with.to_bits(), without.to_bits());
    }

    #[test]
    fn paper_width_spec_keeps_the_chain_and_widens_the_layers() {
        let s = ModelSpec::cpu_default(30, 7);
        let w = paper_width_spec(&s);
        assert_eq!(
            (w.hidden, w.blocks, w.k_steps, w.horizon),
            (2048, 1, s.k_steps, s.horizon)
        );
        assert_eq!(paper_width_spec(&s.ann_equivalent()).kind, ModelKind::Ann);
    }

    #[test]
    fn both_paths_count_the_same_macs_of_a_synthetic_chunk() {
        let spec = preset_spec(Preset::Cpu, ModelKind::Ann, 23);
        let fixed = synthetic_counts(&spec, 3, Path::Fixed).expect("fixed");
        let f32_ = synthetic_counts(&spec, 3, Path::F32).expect("f32");
        assert_eq!(fixed.macs(), f32_.macs());
        assert!(fixed.macs() > 0 && fixed.acs() == 0);
        // The ANN reference of an SNN is the same MAC count priced at FP32 45 nm.
        let snn = preset_spec(Preset::Cpu, ModelKind::Snn, 23);
        let e = ann_reference_energy(&snn).expect("ann reference");
        // The paper-width price of a blob in both accountings: the paper one runs every
        // layer at every step, so it costs more.
        let blob = synthetic_blob(&snn, 1).expect("blob");
        let (executed, paper) = paper_width_energies(&blob).expect("paper widths");
        assert!(paper > executed && executed > 0.0, "{paper} vs {executed}");
        let again = paper_width_energy(&blob).expect("executed");
        assert_eq!(again.to_bits(), executed.to_bits());
        assert!(
            (e - EnergyModel::FP32_45NM.of(&fixed)).abs() < 1e-12 * e,
            "{e}"
        );
    }
}
