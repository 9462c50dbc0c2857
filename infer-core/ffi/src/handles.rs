//! The caller-owned storage behind the two opaque C types, and the only code that
//! reinterprets it: `lsdppo_model` holds a tag word and a validated `infer_core::Model`
//! (which borrows the caller's blob), `lsdppo_counter` holds an `infer_core::OpCounts`.
//! Sizes are fixed in the header so C can place both in a `static` or on the stack; the
//! const assertions below fail the build if infer-core's types ever outgrow them. Not for
//! pointer checks of plain buffers (see `buffers`).

use core::mem::{align_of, size_of};

use infer_core::{Model, OpCounts};

use crate::status::LsdppoStatus;

/// 64-bit words of a model handle (8 KiB): room for the tag and an `infer_core::Model`
/// on 32- and 64-bit targets, with headroom for infer-core to grow.
pub const LSDPPO_MODEL_WORDS: usize = 1024;

/// 64-bit words of an operation counter (4 KiB): room for an `infer_core::OpCounts`.
pub const LSDPPO_COUNTER_WORDS: usize = 512;

/// A validated model, filled by `lsdppo_model_open`. Opaque to C: allocate it (static,
/// stack or heap, 8-byte aligned — the `uint64_t` array guarantees it) and pass its
/// address. It borrows the blob: keep the blob's bytes alive and unchanged while the
/// handle is used. A zero-filled handle reads as "not opened".
#[repr(C)]
#[derive(Debug)]
pub struct LsdppoModel {
    /// Tag word and the model; not to be read or written by C.
    pub opaque: [u64; LSDPPO_MODEL_WORDS],
}

/// Operation counts (MACs, ACs, spikes, ...) that `lsdppo_act_*` add to. Opaque to C:
/// zero it or call `lsdppo_counter_reset` before first use; read it with `lsdppo_counts`.
#[repr(C)]
#[derive(Debug)]
pub struct LsdppoCounter {
    /// An `infer_core::OpCounts`; not to be read or written by C.
    pub opaque: [u64; LSDPPO_COUNTER_WORDS],
}

/// Tag word of an opened handle ("LSDPOPEN" in ASCII, little-endian).
const OPEN_TAG: u64 = u64::from_le_bytes(*b"LSDPOPEN");

const _: () = {
    assert!(size_of::<Model<'static>>() + 8 <= size_of::<LsdppoModel>());
    assert!(align_of::<Model<'static>>() <= 8);
    assert!(size_of::<OpCounts>() <= size_of::<LsdppoCounter>());
    assert!(align_of::<OpCounts>() <= 8);
};

/// Where the `Model` sits inside the handle (one word after the tag).
fn model_slot(h: *mut LsdppoModel) -> *mut Model<'static> {
    h.cast::<u64>().wrapping_add(1).cast::<Model<'static>>()
}

/// Checks a handle pointer: non-null, 8-byte aligned.
fn check_handle<T>(p: *const T) -> Result<(), LsdppoStatus> {
    if p.is_null() {
        Err(LsdppoStatus::NullPointer)
    } else if !p.cast::<u64>().is_aligned() {
        Err(LsdppoStatus::Misaligned)
    } else {
        Ok(())
    }
}

/// Stores `model` in the handle and marks it opened.
///
/// # Safety
/// `h` must be null or point to writable memory of `size_of::<LsdppoModel>()` bytes that
/// no other reference uses during the call.
pub(crate) unsafe fn store_model(
    h: *mut LsdppoModel,
    model: Model<'static>,
) -> Result<(), LsdppoStatus> {
    check_handle(h)?;
    let slot = model_slot(h);
    // SAFETY: `h` is non-null, 8-byte aligned and (by the caller's contract) points to a
    // whole writable handle, so `slot` (8 bytes in, alignment ≤ 8 and size ≤ the rest of
    // the handle, both asserted at compile time) is a valid place for a `Model`. `write`
    // does not read or drop the old bytes, and `Model` has no drop glue.
    unsafe { slot.write(model) };
    // SAFETY: the first word of the same handle, in bounds and aligned as above.
    unsafe { h.cast::<u64>().write(OPEN_TAG) };
    Ok(())
}

/// Marks a handle not opened (after a failed open), if the pointer is usable at all.
///
/// # Safety
/// As for [`store_model`].
pub(crate) unsafe fn close_model(h: *mut LsdppoModel) {
    if check_handle(h).is_ok() {
        // SAFETY: non-null, aligned, and the caller's contract makes the first word of the
        // handle writable.
        unsafe { h.cast::<u64>().write(0) };
    }
}

/// The model an opened handle holds.
///
/// # Safety
/// `h` must be null or point to an initialised handle (opened, or zero-filled) that is not
/// written during `'a`, and if opened, the blob it was opened on must still be alive and
/// unchanged during `'a`.
pub(crate) unsafe fn load_model<'a>(
    h: *const LsdppoModel,
) -> Result<&'a Model<'static>, LsdppoStatus> {
    check_handle(h)?;
    // SAFETY: non-null, aligned, and the caller's contract makes the tag word initialised
    // and readable.
    let tag = unsafe { h.cast::<u64>().read() };
    if tag != OPEN_TAG {
        return Err(LsdppoStatus::NotOpen);
    }
    // SAFETY: the tag is only ever written by `store_model`, right after it wrote a valid
    // `Model` into the slot; the handle is not written during `'a` (caller contract), and
    // the blob the model borrows outlives `'a` (caller contract), so the `'static` the
    // model carries is never observed past the blob's life.
    Ok(unsafe { &*model_slot(h.cast_mut()) })
}

/// The counts a counter holds, for adding to.
///
/// # Safety
/// `c` must be null or point to an initialised (zeroed or reset) counter that nothing
/// else reads or writes during `'a`.
pub(crate) unsafe fn counts_mut<'a>(
    c: *mut LsdppoCounter,
) -> Result<&'a mut OpCounts, LsdppoStatus> {
    check_handle(c)?;
    // SAFETY: non-null and 8-byte aligned (checked), large enough and aligned enough for
    // `OpCounts` (asserted at compile time), initialised (caller contract). `OpCounts` is
    // made only of `u64` fields, so every initialised bit pattern (zeros included) is a
    // valid value. Exclusive for `'a` by the caller's contract.
    Ok(unsafe { &mut *c.cast::<OpCounts>() })
}

/// Puts default (all-zero) counts into a counter.
///
/// # Safety
/// `c` must be null or point to writable memory of `size_of::<LsdppoCounter>()` bytes
/// that nothing else uses during the call.
pub(crate) unsafe fn reset_counts(c: *mut LsdppoCounter) -> Result<(), LsdppoStatus> {
    check_handle(c)?;
    // SAFETY: non-null, aligned, large enough (see `counts_mut`); `write` neither reads
    // nor drops the old bytes, so uninitialised storage is fine here.
    unsafe { c.cast::<OpCounts>().write(OpCounts::default()) };
    Ok(())
}

/// Reads the counts of a counter.
///
/// # Safety
/// As for [`counts_mut`], except that others may read it at the same time.
pub(crate) unsafe fn counts_ref<'a>(c: *const LsdppoCounter) -> Result<&'a OpCounts, LsdppoStatus> {
    check_handle(c)?;
    // SAFETY: as in `counts_mut`; shared, so concurrent readers are fine.
    Ok(unsafe { &*c.cast::<OpCounts>() })
}
