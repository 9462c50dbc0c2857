//! The `extern "C"` entry points: open a blob into a caller-owned handle, ask for the
//! workspace a model needs, run the fixed-point or the f32 chain into caller buffers, and
//! read the operation counts. Each entry point checks its pointers, then calls infer-core's
//! safe API; every failure is a status code, and none of these functions has a panic path
//! of its own (the fuzz tests in `tests.rs` drive them with hostile arguments). Not for any
//! arithmetic: that is infer-core's alone, so C and Rust get the same bits.

use core::ffi::c_char;
use core::fmt::Write as _;
use core::mem::size_of;

use infer_core::spec::MAX_LAYERS;
use infer_core::{
    ActOptions, I16F16, LayerCounts, Model, ModelKind, NoiseMode, Numeric, OpCounts, Workspace, act,
};

use crate::buffers::{Span, check_disjoint, slice_mut, slice_ref};
use crate::handles::{
    LsdppoCounter, LsdppoModel, close_model, counts_mut, counts_ref, load_model, reset_counts,
    store_model,
};
use crate::status::LsdppoStatus;

/// `noise` argument of `lsdppo_act_*`: the deterministic mean path (flight use).
pub const LSDPPO_NOISE_MEAN_PATH: u32 = 0;
/// `noise` argument of `lsdppo_act_*`: DDPM sampling with seeded per-step noise.
pub const LSDPPO_NOISE_DDPM: u32 = 1;
/// Number of per-layer counters (`lsdppo_layer_counts` takes `layer < LSDPPO_MAX_LAYERS`).
pub const LSDPPO_MAX_LAYERS: usize = 14;
const _: () = assert!(LSDPPO_MAX_LAYERS == MAX_LAYERS);

/// What a model is, filled by `lsdppo_model_info`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct LsdppoInfo {
    /// 1 spiking diffusion policy, 2 ANN diffusion MLP.
    pub kind: u32,
    /// Bits of the quantized weights: 8 or 16.
    pub weight_bits: u32,
    /// 1 if the blob carries f32 weights (`lsdppo_act_f32` needs them).
    pub has_f32: u32,
    /// 1 if the blob carries a fine-tuned weight set for the last `k_finetune` steps.
    pub has_finetuned: u32,
    /// 1 if the model uses state-dependent latency injection.
    pub sdli: u32,
    /// Observation length (`obs_len` of `lsdppo_act_*`).
    pub obs_dim: u32,
    /// Action length per step.
    pub action_dim: u32,
    /// Steps per action chunk.
    pub horizon: u32,
    /// `horizon × action_dim` (`out_len` of `lsdppo_act_*`).
    pub chunk_len: u32,
    /// Denoising steps K per chunk.
    pub k_steps: u32,
    /// SNN timesteps T per denoising step.
    pub snn_t: u32,
    /// Spiking residual blocks M (ANN: hidden body layers).
    pub blocks: u32,
    /// Width of the spiking (or body) layers.
    pub hidden: u32,
    /// Weighted layers (indices `0..layer_count` of `lsdppo_layer_counts`).
    pub layer_count: u32,
    /// The blob the model borrows (the address given to `lsdppo_model_open`: no copy).
    pub blob: *const u8,
    /// Bytes of the blob (its stated length, CRC included; padding after it not counted).
    pub blob_len: usize,
}

/// Totals of a counter, filled by `lsdppo_counts`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LsdppoCounts {
    /// Multiply-accumulates of dense layers.
    pub macs: u64,
    /// Spike-triggered accumulates of synaptic layers.
    pub acs: u64,
    /// Spikes emitted.
    pub spikes: u64,
    /// LIF membrane updates.
    pub neuron_updates: u64,
    /// Elements normalised by LayerNorm.
    pub layernorm_elems: u64,
    /// Mish evaluations.
    pub activation_evals: u64,
    /// Sampler multiply-adds.
    pub sampler_ops: u64,
    /// Gaussian samples drawn.
    pub noise_draws: u64,
    /// SDLI gate evaluations.
    pub sdli_gates: u64,
    /// Observation normalisation and action un-normalisation multiply-adds.
    pub normalize_ops: u64,
    /// Denoising steps executed.
    pub denoise_steps: u64,
    /// Action chunks produced.
    pub chunks: u64,
}

impl LsdppoCounts {
    /// The totals of `c` (sums over layers where infer-core counts per layer).
    pub fn of(c: &OpCounts) -> Self {
        let sum = |f: fn(&LayerCounts) -> u64| c.layers.iter().map(f).sum();
        Self {
            macs: c.macs(),
            acs: c.acs(),
            spikes: c.spikes(),
            neuron_updates: c.neuron_updates(),
            layernorm_elems: sum(|l| l.layernorm_elems),
            activation_evals: sum(|l| l.activation_evals),
            sampler_ops: c.sampler_ops,
            noise_draws: c.noise_draws,
            sdli_gates: c.sdli_gates,
            normalize_ops: c.normalize_ops,
            denoise_steps: c.denoise_steps,
            chunks: c.chunks,
        }
    }

    /// The twelve totals in field order (the order of the C struct).
    pub fn to_array(&self) -> [u64; 12] {
        [
            self.macs,
            self.acs,
            self.spikes,
            self.neuron_updates,
            self.layernorm_elems,
            self.activation_evals,
            self.sampler_ops,
            self.noise_draws,
            self.sdli_gates,
            self.normalize_ops,
            self.denoise_steps,
            self.chunks,
        ]
    }
}

/// Counts of one weighted layer, filled by `lsdppo_layer_counts`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LsdppoLayerCounts {
    /// Multiply-accumulates (dense layers).
    pub macs: u64,
    /// Spike-triggered accumulates (synaptic layers).
    pub acs: u64,
    /// Input spike counts received.
    pub spikes_in: u64,
    /// Spikes emitted by the LIF neurons after the layer.
    pub spikes_out: u64,
    /// LIF membrane updates after the layer.
    pub neuron_updates: u64,
    /// Elements normalised by the LayerNorm after the layer.
    pub layernorm_elems: u64,
    /// Mish evaluations after the layer.
    pub activation_evals: u64,
    /// Times the layer ran.
    pub calls: u64,
}

fn status(r: Result<(), LsdppoStatus>) -> LsdppoStatus {
    r.err().unwrap_or(LsdppoStatus::Ok)
}

/// Writes through a non-null, aligned out-pointer.
///
/// # Safety
/// `p` must be null or point to writable memory for a `T` that nothing else uses during
/// the call.
unsafe fn put<T>(p: *mut T, v: T) -> Result<(), LsdppoStatus> {
    if p.is_null() {
        return Err(LsdppoStatus::NullPointer);
    }
    if !p.is_aligned() {
        return Err(LsdppoStatus::Misaligned);
    }
    // SAFETY: non-null and aligned (checked); writable and unshared (caller contract).
    // `write` does not drop the old value, and `T` is a plain `Copy` value here.
    unsafe { p.write(v) };
    Ok(())
}

/// Validates the blob at `bytes` (`len` bytes; bytes past the blob's stated length are
/// ignored) and fills `*model`. The blob is borrowed, not copied: it may sit in flash.
/// On failure `*model` reads as not opened.
///
/// # Safety
/// `bytes` must point to `len` readable bytes that stay alive and unchanged while the
/// handle is used; `model` must point to a writable `lsdppo_model` that does not overlap
/// them.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_model_open(
    bytes: *const u8,
    len: usize,
    model: *mut LsdppoModel,
) -> LsdppoStatus {
    // SAFETY: `model` is forwarded under this function's own contract.
    let r = unsafe { open(bytes, len, model) };
    if r.is_err() {
        // SAFETY: as above.
        unsafe { close_model(model) };
    }
    status(r)
}

/// Validates and stores in one place, so the `Model` is moved into the handle once.
///
/// # Safety
/// As for `lsdppo_model_open`.
unsafe fn open(bytes: *const u8, len: usize, model: *mut LsdppoModel) -> Result<(), LsdppoStatus> {
    if model.is_null() || bytes.is_null() {
        return Err(LsdppoStatus::NullPointer);
    }
    check_disjoint(&[
        Span::of(bytes, len, false),
        Span::of(model.cast_const(), 1, true),
    ])?;
    // SAFETY: the caller promises `len` readable bytes that outlive every use of the
    // handle; the `'static` is confined to the handle (see `handles::load_model`).
    let blob: &'static [u8] = unsafe { slice_ref(bytes, len)? };
    match Model::from_bytes(blob) {
        // SAFETY: `model` under the caller's contract (checked non-null above).
        Ok(m) => unsafe { store_model(model, m) },
        Err(e) => Err(e.into()),
    }
}

/// Writes into `buf` (`cap` bytes, NUL-terminated, truncated if needed) why the blob at
/// `bytes` is rejected — infer-core's full message, with the field or check it names —
/// or "ok", and returns the same status `lsdppo_model_open` would.
///
/// # Safety
/// `bytes` must point to `len` readable bytes and `buf` to `cap` writable bytes, not
/// overlapping.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_explain_blob(
    bytes: *const u8,
    len: usize,
    buf: *mut c_char,
    cap: usize,
) -> LsdppoStatus {
    let run = || -> Result<LsdppoStatus, LsdppoStatus> {
        if bytes.is_null() || buf.is_null() {
            return Err(LsdppoStatus::NullPointer);
        }
        check_disjoint(&[Span::of(bytes, len, false), Span::of(buf, cap, true)])?;
        // SAFETY: `cap` writable bytes at `buf`, disjoint from the blob (checked above,
        // the rest by the caller's contract).
        let out: &mut [u8] = unsafe { slice_mut(buf.cast::<u8>(), cap)? };
        // SAFETY: `len` readable bytes at `bytes` for the call (caller contract).
        let blob: &[u8] = unsafe { slice_ref(bytes, len)? };
        let mut w = Truncating { buf: out, len: 0 };
        let st = match Model::from_bytes(blob) {
            Ok(_) => {
                let _ = w.write_str("ok");
                LsdppoStatus::Ok
            }
            Err(e) => {
                let _ = write!(w, "{e}");
                e.into()
            }
        };
        w.finish();
        Ok(st)
    };
    run().unwrap_or_else(|e| e)
}

/// A `fmt::Write` into a fixed byte buffer that drops what does not fit (at a character
/// boundary, so the text stays UTF-8) and keeps one byte for the terminating NUL.
struct Truncating<'a> {
    buf: &'a mut [u8],
    len: usize,
}

impl core::fmt::Write for Truncating<'_> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let room = self.buf.len().saturating_sub(1).saturating_sub(self.len);
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        let src = s.as_bytes().get(..n).unwrap_or_default();
        if let Some(dst) = self.buf.get_mut(self.len..self.len + n) {
            dst.copy_from_slice(src);
            self.len += n;
        }
        Ok(())
    }
}

impl Truncating<'_> {
    fn finish(self) {
        if let Some(b) = self.buf.get_mut(self.len) {
            *b = 0;
        }
    }
}

/// Fills `*info` with the model's shape and the address and length of its blob.
///
/// # Safety
/// `model` must point to an opened (or zero-filled) handle whose blob is still alive;
/// `info` to a writable `lsdppo_info`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_model_info(
    model: *const LsdppoModel,
    info: *mut LsdppoInfo,
) -> LsdppoStatus {
    // SAFETY: forwarded under this function's contract.
    let run = || unsafe {
        let m = load_model(model)?;
        let blob = m.bytes();
        check_disjoint(&[
            Span::of(blob.as_ptr(), blob.len(), false),
            Span::of(model, 1, false),
            Span::of(info.cast_const(), 1, true),
        ])?;
        let s = m.spec();
        let n = |v: u16| u32::from(v);
        let i = LsdppoInfo {
            kind: u32::from(s.kind.code()),
            weight_bits: u32::from(s.weight_bits),
            has_f32: u32::from(s.has_f32),
            has_finetuned: u32::from(s.has_finetuned),
            sdli: u32::from(s.sdli.is_some() && s.kind == ModelKind::Snn),
            obs_dim: n(s.obs_dim),
            action_dim: n(s.action_dim),
            horizon: n(s.horizon),
            chunk_len: s.chunk_len() as u32,
            k_steps: n(s.k_steps),
            snn_t: n(s.snn_t),
            blocks: n(s.blocks),
            hidden: n(s.hidden),
            layer_count: s.layer_count() as u32,
            blob: m.bytes().as_ptr(),
            blob_len: m.bytes().len(),
        };
        put(info, i)
    };
    status(run())
}

/// Writes the workspace the model needs: `*values` 4-byte entries (`int32_t` for the
/// fixed path, `float` for the f32 path) and `*spikes` bytes.
///
/// # Safety
/// `model` as for `lsdppo_model_info`; `values` and `spikes` must point to writable
/// `size_t`s.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_workspace_size(
    model: *const LsdppoModel,
    values: *mut usize,
    spikes: *mut usize,
) -> LsdppoStatus {
    // SAFETY: forwarded under this function's contract.
    let run = || unsafe {
        let size = load_model(model)?.workspace_size();
        check_disjoint(&[
            Span::of(model, 1, false),
            Span::of(values.cast_const(), 1, true),
            Span::of(spikes.cast_const(), 1, true),
        ])?;
        put(values, size.values)?;
        put(spikes, size.spikes)
    };
    status(run())
}

/// Sets every count of a counter to zero (as a zero-filled counter already is).
///
/// # Safety
/// `counter` must point to a writable `lsdppo_counter`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_counter_reset(counter: *mut LsdppoCounter) -> LsdppoStatus {
    // SAFETY: forwarded under this function's contract.
    status(unsafe { reset_counts(counter) })
}

/// Fills `*totals` with the sums of everything the counter has seen.
///
/// # Safety
/// `counter` must point to a zeroed, reset or used `lsdppo_counter`; `totals` to a
/// writable `lsdppo_counts_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_counts(
    counter: *const LsdppoCounter,
    totals: *mut LsdppoCounts,
) -> LsdppoStatus {
    // SAFETY: forwarded under this function's contract.
    let run = || unsafe {
        let c = counts_ref(counter)?;
        check_disjoint(&[
            Span::of(counter, 1, false),
            Span::of(totals.cast_const(), 1, true),
        ])?;
        put(totals, LsdppoCounts::of(c))
    };
    status(run())
}

/// Fills `*out` with the counts of weighted layer `layer` (execution order: time.fc1,
/// time.fc2, cond.fc1, cond.fc2, input_proj, block fc1/fc2 ..., decoder).
///
/// # Safety
/// As for `lsdppo_counts`, with `out` a writable `lsdppo_layer_counts_t`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_layer_counts(
    counter: *const LsdppoCounter,
    layer: usize,
    out: *mut LsdppoLayerCounts,
) -> LsdppoStatus {
    // SAFETY: forwarded under this function's contract.
    let run = || unsafe {
        let c = counts_ref(counter)?;
        check_disjoint(&[
            Span::of(counter, 1, false),
            Span::of(out.cast_const(), 1, true),
        ])?;
        let l = c.layers.get(layer).ok_or(LsdppoStatus::BadArgument)?;
        let v = LsdppoLayerCounts {
            macs: l.macs,
            acs: l.acs,
            spikes_in: l.spikes_in,
            spikes_out: l.spikes_out,
            neuron_updates: l.neuron_updates,
            layernorm_elems: l.layernorm_elems,
            activation_evals: l.activation_evals,
            calls: l.calls,
        };
        put(out, v)
    };
    status(run())
}

/// Runs one denoising chain on the integer path: `obs` (`obs_len` Q16.16 values, raw
/// observation units) in, `out` (`out_len` = `horizon × action_dim` Q16.16 values,
/// step-major) out, `values`/`spikes` as scratch (`lsdppo_workspace_size`), every executed
/// operation added to `counter`. `noise` is `LSDPPO_NOISE_MEAN_PATH` or
/// `LSDPPO_NOISE_DDPM`; `seed` seeds the initial draw (and the DDPM noise). No
/// floating-point instruction runs on this path. Same bits as infer-core's
/// `act::<I16F16>` on every platform.
///
/// # Safety
/// `model` as for `lsdppo_model_info`; each buffer pointer must point to its stated
/// number of initialised elements (any values) for the call; `counter` to a zeroed, reset
/// or used counter. Buffers that are written must not overlap anything else (checked for
/// the buffers given here and the blob).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_act_fixed(
    model: *const LsdppoModel,
    obs: *const i32,
    obs_len: usize,
    seed: u64,
    noise: u32,
    values: *mut i32,
    values_len: usize,
    spikes: *mut u8,
    spikes_len: usize,
    counter: *mut LsdppoCounter,
    out: *mut i32,
    out_len: usize,
) -> LsdppoStatus {
    // `I16F16` is `#[repr(transparent)]` over `i32` and every i32 is a valid `I16F16`, so
    // the element type changes, not the memory contract.
    let (obs, values, out) = (
        obs.cast::<I16F16>(),
        values.cast::<I16F16>(),
        out.cast::<I16F16>(),
    );
    // SAFETY: forwarded under this function's contract.
    status(unsafe {
        act_with(
            model, obs, obs_len, seed, noise, values, values_len, spikes, spikes_len, counter, out,
            out_len,
        )
    })
}

/// The f32 reference path of `lsdppo_act_fixed` (same arguments, `float` values; the
/// blob must carry f32 weights). Same bits as infer-core's `act::<f32>`.
///
/// # Safety
/// As for `lsdppo_act_fixed`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn lsdppo_act_f32(
    model: *const LsdppoModel,
    obs: *const f32,
    obs_len: usize,
    seed: u64,
    noise: u32,
    values: *mut f32,
    values_len: usize,
    spikes: *mut u8,
    spikes_len: usize,
    counter: *mut LsdppoCounter,
    out: *mut f32,
    out_len: usize,
) -> LsdppoStatus {
    // SAFETY: forwarded under this function's contract.
    status(unsafe {
        act_with(
            model, obs, obs_len, seed, noise, values, values_len, spikes, spikes_len, counter, out,
            out_len,
        )
    })
}

/// The checks and the call shared by both paths.
///
/// # Safety
/// As for `lsdppo_act_fixed`, with `V` the element type the pointers point to.
unsafe fn act_with<V: Numeric>(
    model: *const LsdppoModel,
    obs: *const V,
    obs_len: usize,
    seed: u64,
    noise: u32,
    values: *mut V,
    values_len: usize,
    spikes: *mut u8,
    spikes_len: usize,
    counter: *mut LsdppoCounter,
    out: *mut V,
    out_len: usize,
) -> Result<(), LsdppoStatus> {
    // SAFETY: `model` under the caller's contract.
    let m = unsafe { load_model(model)? };
    let noise = match noise {
        LSDPPO_NOISE_MEAN_PATH => NoiseMode::MeanPath,
        LSDPPO_NOISE_DDPM => NoiseMode::Ddpm,
        _ => return Err(LsdppoStatus::BadArgument),
    };
    if counter.is_null() {
        return Err(LsdppoStatus::NullPointer);
    }
    let blob = m.bytes();
    check_disjoint(&[
        Span::of(blob.as_ptr(), blob.len(), false),
        Span::of(model, 1, false),
        Span::of(obs, obs_len, false),
        Span::of(values.cast_const(), values_len, true),
        Span::of(spikes.cast_const(), spikes_len, true),
        Span::of(out.cast_const(), out_len, true),
        Span::of(counter.cast_const(), 1, true),
    ])?;
    debug_assert!(size_of::<V>() == 4);
    // SAFETY: each pointer and length under the caller's contract; the written ones are
    // disjoint from every other buffer of the call and from the blob (checked above).
    let (obs, values, spikes, out, counts) = unsafe {
        (
            slice_ref(obs, obs_len)?,
            slice_mut(values, values_len)?,
            slice_mut(spikes, spikes_len)?,
            slice_mut(out, out_len)?,
            counts_mut(counter)?,
        )
    };
    let mut ws = Workspace::new(values, spikes);
    let opts = ActOptions { seed, noise };
    act(m, obs, opts, &mut ws, counts, out)?;
    Ok(())
}
