//! Turning a C pointer and element count into a Rust slice, after the checks that make it
//! sound: null only with length 0, aligned for the element type, a byte size that fits in
//! `isize`, and no overlap between a buffer that is written and any other buffer of the
//! same call. Not for the opaque handles (see `handles`).

use core::mem::size_of;

use crate::status::LsdppoStatus;

/// The address range of one buffer of a call, for the overlap check.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Span {
    start: usize,
    end: usize,
    written: bool,
}

impl Span {
    /// The bytes of `n` elements at `p`.
    pub(crate) fn of<T>(p: *const T, n: usize, written: bool) -> Self {
        let start = p as usize;
        Self {
            start,
            end: start.saturating_add(n.saturating_mul(size_of::<T>())),
            written,
        }
    }
}

/// `Overlap` if two non-empty spans share a byte and at least one of them is written.
pub(crate) fn check_disjoint(spans: &[Span]) -> Result<(), LsdppoStatus> {
    for (i, a) in spans.iter().enumerate() {
        for b in spans.iter().skip(i + 1) {
            let empty = a.start == a.end || b.start == b.end;
            let shared = a.start < b.end && b.start < a.end;
            if (a.written || b.written) && shared && !empty {
                return Err(LsdppoStatus::Overlap);
            }
        }
    }
    Ok(())
}

/// The pointer checks shared by [`slice_ref`] and [`slice_mut`].
fn check<T>(p: *const T, n: usize) -> Result<bool, LsdppoStatus> {
    if n == 0 {
        return Ok(false);
    }
    if p.is_null() {
        return Err(LsdppoStatus::NullPointer);
    }
    if !p.is_aligned() {
        return Err(LsdppoStatus::Misaligned);
    }
    if n > isize::MAX as usize / size_of::<T>().max(1) {
        return Err(LsdppoStatus::BadArgument);
    }
    Ok(true)
}

/// `n` elements at `p`, read-only.
///
/// # Safety
/// If `n > 0` and `p` is non-null and aligned, `p` must point to `n` initialised `T`s
/// that are not written during `'a`.
pub(crate) unsafe fn slice_ref<'a, T>(p: *const T, n: usize) -> Result<&'a [T], LsdppoStatus> {
    if !check(p, n)? {
        return Ok(&[]);
    }
    // SAFETY: `p` is non-null and aligned, `n · size_of::<T>()` fits in isize (checked
    // above); that it points to `n` initialised, unwritten `T`s for `'a` is the caller's
    // contract.
    Ok(unsafe { core::slice::from_raw_parts(p, n) })
}

/// `n` elements at `p`, writable.
///
/// # Safety
/// If `n > 0` and `p` is non-null and aligned, `p` must point to `n` initialised `T`s
/// that nothing else reads or writes during `'a` (the callers check this against the
/// other buffers of the call with [`check_disjoint`]).
pub(crate) unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> Result<&'a mut [T], LsdppoStatus> {
    if !check(p, n)? {
        return Ok(&mut []);
    }
    // SAFETY: as in `slice_ref`, plus exclusivity for `'a` (caller contract, and the
    // other buffers of the call were checked disjoint from this one).
    Ok(unsafe { core::slice::from_raw_parts_mut(p, n) })
}
