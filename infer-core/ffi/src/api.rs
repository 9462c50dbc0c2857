//! The `extern "C"` entry points: open a blob into a caller-owned handle, ask for the
//! workspace a model needs, run the fixed-point or the f32 chain into caller buffers, and
//! read the operation counts. Each entry point checks its pointers, then calls infer-core's
//! safe API; every failure is a status code, and none of these functions has a panic path
//! of its own (the fuzz tests in `tests/fuzz.rs` drive them with hostile arguments). Not
//! for any arithmetic: that is infer-core's alone, so C and Rust get the same bits.

use core::ffi::c_char;
use core::fmt::Write as _;
use core::mem::size_of;

use infer_core::{ActOptions, I8F24, I16F16, Model, ModelKind, NoiseMode, Numeric, Workspace, act};

use crate::buffers::{Span, check_disjoint, slice_mut, slice_ref};
use crate::handles::{
    LsdppoCounter, LsdppoModel, close_model, counts_mut, counts_ref, load_model, reset_counts,
    store_model,
};
use crate::status::LsdppoStatus;
use crate::types::{
    LSDPPO_NOISE_DDPM, LSDPPO_NOISE_MEAN_PATH, LsdppoCounts, LsdppoInfo, LsdppoLayerCounts,
};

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
    // `I16F16` and `I8F24` are `#[repr(transparent)]` over `i32` and every i32 is a valid
    // value of either, so the element type changes, not the memory contract. The
    // workspace holds the path's Q8.24 values; observations and actions are Q16.16.
    let (obs, values, out) = (
        obs.cast::<I16F16>(),
        values.cast::<I8F24>(),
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
    values: *mut V::Work,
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
    debug_assert!(size_of::<V>() == 4 && size_of::<V::Work>() == 4);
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
