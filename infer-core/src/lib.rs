//! `infer-core`: the inference core a flight-software team links to run a trained
//! spiking diffusion policy (SDP) of the L-SDPPO method.
//!
//! What it is for: reading and validating a model blob once, then running the denoising
//! chain in integer fixed point (and in `f32` as the reference) with no heap, no `unsafe`
//! and no panics after validation, while counting every multiply-accumulate (MAC) and
//! spike-triggered accumulate (AC) it executes so energy is measured, not estimated. It
//! also runs the ANN diffusion MLP of the baselines from a blob of that kind, so SNN and
//! ANN energy come from one counting kernel.
//!
//! What it is not for: training, file I/O, threads or anything that needs `std` or
//! `alloc`. It depends on no crate of this workspace; only on no_std crates (`fixed`,
//! `libm`). CI proves the no_std claim by linking a bare-metal binary against it.
//!
//! # Use
//!
//! ```
//! use infer_core::{act, blob_len, write_blob, ActOptions, Model, ModelSpec, NoiseMode, OpCounts, Workspace};
//! use infer_core::synthetic::SyntheticSource;
//!
//! // A trainer exports a blob; here a small model with seeded synthetic weights.
//! let mut spec = ModelSpec::cpu_default(9, 7);
//! (spec.hidden, spec.cond_hidden, spec.k_steps, spec.k_finetune) = (32, 32, 4, 2);
//! let mut blob = vec![0u8; blob_len(&spec)?];
//! write_blob(&spec, &SyntheticSource::new(spec, 7), &mut blob)?;
//!
//! let model = Model::from_bytes(&blob)?; // validates once, borrows the weights
//! let size = model.workspace_size();
//! let (mut values, mut spikes) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
//! let mut ws = Workspace::new(&mut values, &mut spikes);
//! let mut counts = OpCounts::default();
//! let obs = [0.1f32; 9];
//! let mut chunk = [0.0f32; 4 * 7];
//! act(&model, &obs, ActOptions { seed: 1, noise: NoiseMode::MeanPath }, &mut ws, &mut counts, &mut chunk)?;
//! assert!(counts.macs() > 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! The same call with `I16F16` observations and output and an `I8F24` workspace runs the
//! fixed path (`act::<I16F16>`); it executes no floating-point instruction. Observations
//! and actions are in raw units, which reach ±32767, hence Q16.16 at the API; everything
//! inside the chain is Q8.24 ([`Numeric::Work`]), which is also what a [`Probe`] sees.
//!
//! # The network (docs/METHOD.md, "The spiking diffusion policy")
//!
//! Per denoising step t: `e_k = TimeMLP(sin_emb(t))` (Linear→Mish→Linear), `e_s =
//! CondMLP(s)` (Linear→Mish→Linear), `c = LN(W_in [x, e_k, e_s] + b)`; for τ = 1..T the
//! encoding LIF turns `c` into spikes `h`, each of the M blocks computes `S1 =
//! LIF(LN(W1 h + b1))`, `S2 = LIF(LN(W2 S1 + b2))`, `h ← h + S2` (multi-level spikes);
//! the one spike rule, on both paths and in the trainer: a neuron spikes iff its membrane
//! `u ≥ threshold` (H(0) = 1), then subtracts the threshold;
//! `z̄ = (1/T) Σ_τ h`, `ε̂ = W_out z̄ + b`. Block synapses only ever see spike counts and
//! are executed spike by spike (ACs); the time, condition and input layers are dense
//! (MACs). Membranes start at 0 every step; soft reset subtracts the threshold.
//!
//! What a chunk executes (the `executed` accounting of [`OpCounts`]): the time MLP and the
//! x and e_k columns of the input projection (with its bias) once per denoising step; the
//! condition MLP and the e_s columns once per chunk and weight set, kept as exact raw
//! accumulators that each step adds to its own before rounding once (so the split product
//! rounds exactly like the whole one); the decoder as accumulations over the summed spike
//! counts `T·z̄` (a count c adds the weight c times, counted as c · fan-out ACs), divided by
//! T once. With SDLI the state entering the condition MLP at timestep τ is `s ⊙ gate_τ`,
//! which depends on the state and τ but not on the step: the cache then holds one slot
//! per τ. [`OpCounts::paper_macs`] and [`OpCounts::paper_acs`] give the same run in the
//! `paper` accounting (every layer at every denoising step, as the paper and DPPO's code run
//! it). The e_k columns are not cached across chunks: a per-k table would cost K × H
//! values (160 KiB at paper widths) of workspace that must survive between calls.
//! An ANN blob replaces everything after the time and condition MLPs by a Mish MLP body
//! (its first body layer split and cached like the input projection).
//!
//! # Sampler
//!
//! DDPM with the blob's tables: `x0 = c0·x − c1·ε̂` clipped to [−1, 1], `x ← m0·x0 +
//! m1·x + σ_t·z` with z ~ N(0, 1) clipped to ±3 (σ_0 = 0: no noise after the last step),
//! the final chunk clipped to [−1, 1] and un-normalised with the action statistics.
//! Noise comes from SplitMix64 through a 256-segment inverse CDF: integer-only, the same
//! bits on every platform, and the same draws for both paths. The initial x^K is drawn the
//! same way (so it is clipped to ±3 too). [`NoiseMode::MeanPath`] drops the per-step noise.
//!
//! # Fixed-point arithmetic
//!
//! Values inside the chain are `I8F24` (Q8.24 in an i32, range ±128): activations,
//! membranes, x^t, ε̂, biases, LayerNorm gains and shifts, the time embedding, and the
//! header's LIF and SDLI constants. Observations come in and actions go out as `I16F16`
//! (Q16.16, raw units), with their minima and the action half-ranges in Q16.16 (and, per
//! observation dimension, the Q16.16 rounding of the minimum in normalised units as a
//! Q8.24 offset, so the normalised state is exact to Q8.24 however narrow the range). Weights
//! are i16 with one power-of-two scale per output row (`frac_o` fractional bits, the most
//! that fit the row's largest weight, at most 24); i8 with the same `frac_o` and a row
//! multiplier m_o in 1 ..= 128, w ≈ q·m_o·2^−(frac_o + 7), m_o the smallest for which the
//! row's largest weight fits (so it lands at 125–127 instead of anywhere in 64–127, which
//! lowers the mean rounding error by about a third; the row's integer sum is multiplied
//! by m_o once, counted as one MAC per row); or — weight bits 32 — two i16
//! planes per weight, the row's i16 rounding q and the residual r = round((w·2^frac_o −
//! q)·2¹⁵), w ≈ (q + r·2⁻¹⁵)·2^−frac_o: 31 significant bits per row, every product run
//! once per plane with the accumulators below, the two sums combined exactly before the
//! one rounding (or in the wide LayerNorm input). The fixed path then agrees with f32 about
//! as closely as a second f32 implementation does (docs/RESULTS.md), at twice the ACs and
//! MACs. The sampler rows carry one
//! fractional-bit count for the table and each observation scale its own (the most that
//! fit, at most 30); LayerNorm's ε is a 32-bit mantissa with its own count.
//!
//! | operation | accumulator | overflow argument | on overflow |
//! |---|---|---|---|
//! | dense (MAC) row | i64 | \|x\| < 2³¹, \|w\| < 2¹⁵, fan-in ≤ 2¹² ⇒ \|Σ\| < 2⁵⁸; bias·2^frac_o < 2⁵⁵ (i8: \|Σ\| < 2⁵⁰, ·m_o < 2⁵⁷, bias·2^(frac_o + 7) < 2⁶²) | cannot; rounded once to Q8.24, saturated (or kept wide for LayerNorm) |
//! | SNN decoder row | i64 | Σ counts·w < fan-in · T(M+1) · 2¹⁵ < 2³⁴, ·2²⁴ < 2⁵⁸ (i8: < 2²⁶, ·m_o·2²⁴ < 2⁵⁷) | cannot; divided by T·2^frac_o (i8: T·2^(frac_o + 7)) once, saturated |
//! | synaptic (AC) row | i32 | counts ≤ M+1 ≤ 5, \|w\| < 2¹⁵, fan-in ≤ 2¹² ⇒ \|Σ\| < 6.8·10⁸ < 2³⁰ (i8: < 2²², widened and multiplied by m_o in i64) | cannot; widened exactly for LayerNorm |
//! | residual plane (weight bits 32) | as its first plane | \|r\| ≤ 2¹⁴: each bound above holds; dense: Σx·r rounded by 2¹⁵ into the row's sum; decoder: (Σ·2¹⁵ + Σr) < 2⁵⁰, ·2⁹ < 2⁵⁹; synaptic: its own i32 sums, added to the wide LayerNorm input as Σr·2^(32 − frac_o − 15) | cannot |
//! | LayerNorm | i64 / u64 | inputs are the wide sums in Q32, clamped to ±2⁵⁰ ⇒ Σ < 2⁶²; deviations rounded to 25 bits for Σd² < 2⁶², to 31 bits for d·rstd < 2⁶² | cannot; output saturated |
//! | LIF membrane | i64 then i32 | β·u rounded once | saturates |
//! | sampler | i64 | coefficients and values are i32 ⇒ each product < 2⁶², x0 = c0·x − c1·ε̂ < 2⁶³ | x0 clipped to [−1, 1] before rounding; x saturates |
//! | Mish, sigmoid | i64 | e^(−\|x\|) in Q2.30 (argument clamped to 32), products < 2⁶² | saturates |
//! | observation normalisation | i64 | \|x − min_q\| < 2³² (Q16.16) times a scale < 2³¹, rounded once to Q8.24, less 1 and the Q8.24 offset | saturates to ±128 |
//! | spike counts | u8 | ≤ M+1 per timestep, ≤ T·(M+1) ≤ 80 summed | saturating add |
//!
//! Mish and the sigmoid are computed from w = e^(−\|x\|) (range reduction by ln 2, an
//! 11-term Taylor series in Q2.30, [`fixed_math::exp_neg`]): Mish(x) = x·w(w+2)/(w(w+2)+2)
//! for x ≤ 0 and x·(1+2w)/(1+2w+2w²) above, measured worst error 1.5 units of the last
//! place of Q8.24 over [−40, 40]; the sigmoid within one unit. LayerNorm takes the layer's
//! sums before any rounding (Q32 in i64), scales the variance up to at least 2⁶⁰ before
//! its integer square root ([`fixed_math::isqrt`]) and uses a 31-bit reciprocal:
//! within 2 units of the last place of an f64 LayerNorm (unit tests).
//!
//! # The model blob (format versions 3 and 4)
//!
//! All integers little-endian. A blob is a 128-byte header, a table of 16-byte tensor
//! descriptors, the tensors (each starting at a 16-byte-aligned offset, zero padding
//! between), and a CRC-32 (ISO-HDLC) of every byte before it.
//!
//! | bytes | type | field |
//! |---|---|---|
//! | 0–7 | `[u8; 8]` | magic `LSDPMODL` |
//! | 8–9 | u16 | format version: 4 for weight bits 8 (the row multipliers), 3 for 16 and 32 (their layout did not change, so their blobs are byte for byte those of earlier builds); any other version, or a version that does not match the weight bits, is refused with `ModelError::UnsupportedVersion`, naming the version |
//! | 10–11 | u16 | header length (128) |
//! | 12–15 | u32 | total blob length, CRC included |
//! | 16 | u8 | model kind: 1 SNN, 2 ANN |
//! | 17 | u8 | task: 0 hatch, 1 stow, 2 cap, 3 panel, 4 drawer, 255 none |
//! | 18 | u8 | weight bits: 8, 16, or 32 (two i16 planes) |
//! | 19 | u8 | flags: bit 0 f32 weights present, bit 1 SDLI, bit 2 inverted SDLI gate, bit 3 fine-tuned weight set present |
//! | 20–45 | 13 × u16 | obs_dim, action_dim, horizon, K, K', T, M (ANN: body layers), time_dim, time_hidden, time_out, cond_hidden, cond_out, hidden |
//! | 46–47 | u16 | number of tensor descriptors |
//! | 48–83 | 9 × f32 | LIF β, LIF threshold, LayerNorm ε, SDLI T_min, T_max, ψ, κ, η, sampler std floor |
//! | 84–95 | i32, i32, u32 | β and threshold in Q8.24, ε's 32-bit mantissa (ε · 2^e) |
//! | 96–115 | 5 × i32 | SDLI T_min, T_max − T_min, ψ, 1/κ, η in Q8.24 |
//! | 116 | u8 | e, the fractional bits of ε's mantissa (the most ≤ 62 that fit) |
//! | 117–127 | | zero |
//!
//! The network a blob describes spikes iff `u ≥ threshold` (H(0) = 1; see "The
//! network"). SDLI fields are zero when flag bit 1 is clear. The fixed-point header constants must
//! equal what [`format::FixedParams::of`] computes from the f32 fields.
//! The reader also requires the blob's two numeric copies to describe one network: every
//! fixed-point table, bias and LayerNorm parameter, every row's fractional bits and every
//! quantized weight must be exactly what the writer derives from the f32 copy (an 8-bit
//! row: its stored fractional bits and multiplier must round every f32 weight of the row to
//! its stored i8 without saturating, so a blob whose f32 copy was put on the weight grid
//! stays valid), the
//! schedule and time-embedding tables what K, the std floor and the widths imply, every
//! normalisation bound and f32 weight must lie within ±32767 and every f32 bias and
//! LayerNorm parameter within ±128 (the fixed path's ranges; the writer refuses others
//! with `WriteError::OutOfRange`).
//!
//! Descriptor (16 bytes): u16 tensor id, u8 dtype (0 f32, 1 i8, 2 i16, 3 i32), u8
//! fractional bits (the fixed-point sampler rows only, ≤ 30; else 0), u32 element count,
//! u32 byte offset from the blob start, u32 zero. The descriptors appear in exactly the order
//! [`format::TensorList::of`] gives, at exactly the offsets it implies:
//!
//! 1. tables: observation min and max (f32, obs_dim), action min and max (f32,
//!    action_dim), sampler rows `[K][5]` = (√(1/ᾱ_t), √(1/ᾱ_t − 1), μ-coefficient of x0,
//!    μ-coefficient of x_t, σ_t) (f32), ᾱ_t and β_t (f32, K), the sinusoidal time
//!    embedding `[K][time_dim]` (f32); then (i32) observation min (Q16.16), observation
//!    scale 2/(max − min + 10⁻⁶) (each with its own fractional bits, see below), action
//!    min and half-range (max − min + 10⁻⁶)/2 (Q16.16), sampler rows (the descriptor's
//!    fractional bits), time embedding (Q8.24); then (i8) the fractional bits of each
//!    observation scale; then (i32, Q8.24) the observation offset (min − min_q)·scale_q
//!    per dimension, with min_q the stored Q16.16 minimum and scale_q the stored scale
//!    (format 3; the fixed path computes (x − min_q)·scale_q − 1 − offset);
//! 2. per weighted layer in execution order (time.fc1, time.fc2, cond.fc1, cond.fc2,
//!    input_proj, block m fc1/fc2 …, decoder; ANN: body.fc1 … instead of input_proj and
//!    blocks): if flag bit 0, f32 weights, f32 bias and (layers followed by LayerNorm) f32
//!    gain and shift; then (i8) the fractional bits of each output row, with weight bits
//!    8 (format 4) the multiplier of each output row (i16, 1 ..= 128), the quantized
//!    weights (i8/i16; the first plane with weight bits 32), with weight bits 32 the
//!    residual plane (i16, same layout), the Q8.24 bias and the Q8.24 gain and shift. Dense weights are `[out][in]`; synaptic (block) weights are `[in][out]` so a
//!    spike reads one contiguous row;
//! 3. if flag bit 3: the same layer tensors again for the fine-tuned weight set, with
//!    layer indices l + 16 in their ids. The sampler runs it for the last K' steps
//!    (t < K') and the first set for the others — DPPO's trainable copy and frozen base.
//!
//! Tensor ids: tables 0x01–0x08 (f32), 0x11–0x15, 0x18 (fixed point), 0x19 (the
//! observation scales' fractional bits) and 0x1A (the observation offset) in the order
//! above; layer l, item j: `0x1000 | l
//! << 4 | j` with j = 0 weight, 1 bias, 2 quantized weight, 3 Q8.24 bias, 4 LN gain, 5 LN
//! shift, 6 Q8.24 LN gain, 7 Q8.24 LN shift, 8 row fractional bits, 9 residual plane, 10
//! row multipliers.
//!
//! [`Model::from_bytes`] checks the magic, version, lengths, CRC, every header range, the
//! whole descriptor table against the header's shape, and the stored values (finite
//! floats, ordered normalisation ranges, positive scales, fractional-bit counts and row
//! multipliers in range),
//! then borrows every tensor in place; bytes past the stated length are ignored.
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
#![cfg_attr(
    not(test),
    deny(clippy::unwrap_used, clippy::expect_used, clippy::panic)
)]

#[cfg(test)]
extern crate std;

mod backend;
pub mod counts;
pub mod crc;
mod decoder;
pub mod error;
pub mod fixed_math;
pub mod format;
mod forward;
mod gauss_table;
mod kernels;
pub mod probe;
pub mod rng;
pub mod schedule;
pub mod simd;
pub mod spec;
pub mod synthetic;
pub mod writer;

#[cfg(test)]
mod tests;

pub use counts::{EnergyModel, LayerCounts, OpCounts};
pub use error::{ActError, ModelError, WriteError};
pub use fixed::types::{I8F24, I16F16};
pub use format::{F32Source, FORMAT_VERSION, MAGIC, Model, set_sdli_psi, snap_f32_to_weight_grid};
pub use forward::{ActOptions, NoiseMode, Workspace, WorkspaceSize};
pub use probe::{NoProbe, Probe};
pub use spec::{LayerGeom, ModelKind, ModelSpec, SdliParams};
pub use writer::{SourceTensor, TensorSource, blob_len, write_blob};

impl Model<'_> {
    /// The caller-owned memory [`act`] needs for this model.
    pub const fn workspace_size(&self) -> WorkspaceSize {
        WorkspaceSize::of(self.spec())
    }
}

/// A number type with an inference path: `f32` (the reference) or `I16F16` (fixed point).
/// It is the type of observations and actions; [`Numeric::Work`] is the type of the
/// workspace and of what a [`Probe`] sees inside the chain (`f32` and `I8F24`: the fixed
/// path computes in Q8.24 and takes and returns raw-unit values in Q16.16).
pub trait Numeric: Copy + Default + sealed::Sealed {
    /// The element type inside the chain: workspace values, x^t and ε̂.
    type Work: Copy + Default;
    #[doc(hidden)]
    fn run_chain(
        model: &Model<'_>,
        obs: &[Self],
        opts: ActOptions,
        ws: &mut Workspace<'_, Self::Work>,
        counts: &mut OpCounts,
        out: &mut [Self],
        probe: &mut dyn Probe<Self::Work>,
    ) -> Result<(), ActError>;
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for fixed::types::I16F16 {}
}

/// Implements [`Numeric`] for a number type by naming its working type and the backend
/// that runs it.
macro_rules! numeric_path {
    ($v:ty, $w:ty => $backend:ty) => {
        impl Numeric for $v {
            type Work = $w;
            fn run_chain(
                model: &Model<'_>,
                obs: &[$v],
                opts: ActOptions,
                ws: &mut Workspace<'_, $w>,
                counts: &mut OpCounts,
                out: &mut [$v],
                probe: &mut dyn Probe<$w>,
            ) -> Result<(), ActError> {
                forward::run::<$backend>(model, obs, opts, ws, counts, out, probe)
            }
        }
    };
}

numeric_path!(f32, f32 => backend::F32);
numeric_path!(I16F16, I8F24 => backend::Fixed);

/// Runs the whole denoising chain for one observation and writes the un-normalised action
/// chunk (`horizon × action_dim`, step-major) into `out`, adding every executed operation
/// to `counts`. `V = f32` runs the reference path, `V = I16F16` the integer path (its
/// workspace holds `I8F24`). Errors only for wrong lengths, a non-finite observation, a
/// short workspace, or the f32 path on a blob without f32 weights; it never panics on a
/// validated model.
pub fn act<V: Numeric>(
    model: &Model<'_>,
    obs: &[V],
    opts: ActOptions,
    ws: &mut Workspace<'_, V::Work>,
    counts: &mut OpCounts,
    out: &mut [V],
) -> Result<(), ActError> {
    V::run_chain(model, obs, opts, ws, counts, out, &mut NoProbe)
}

/// [`act`] with a [`Probe`] called before each denoising step (it may replace x^t), after
/// every LIF layer and after every denoiser call: for comparing the two paths layer by
/// layer. Counts and errors as [`act`].
pub fn act_probed<V: Numeric>(
    model: &Model<'_>,
    obs: &[V],
    opts: ActOptions,
    ws: &mut Workspace<'_, V::Work>,
    counts: &mut OpCounts,
    out: &mut [V],
    probe: &mut dyn Probe<V::Work>,
) -> Result<(), ActError> {
    V::run_chain(model, obs, opts, ws, counts, out, probe)
}
