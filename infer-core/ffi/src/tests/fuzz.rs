//! Fuzz tests of the C ABI: every opening and running entry point handed random,
//! truncated and re-checksummed corrupt blobs, wrong lengths, null and misaligned
//! pointers, unknown noise modes and arbitrary observation bits, each with the status the
//! header documents. Not for the golden bits (the parent module).

#![allow(unsafe_code)]

use std::ffi::CStr;
use std::vec;
use std::vec::Vec;

use infer_core::Model;
use infer_core::crc::crc32;
use proptest::prelude::*;

use super::{ActFn, act_f32, act_fixed, bufs, committed_blob, new_counter, new_model, open};
use crate::golden;
use crate::*;

/// One hostile `act` argument, or none.
#[derive(Debug, Clone)]
enum Bad {
    None,
    ObsLen(usize),
    OutLen(usize),
    ValuesShort(usize),
    SpikesShort(usize),
    NullObs,
    NullOut,
    NullCounter,
    MisalignedValues,
    Noise(u32),
}

fn bad_strategy() -> impl Strategy<Value = Bad> {
    prop_oneof![
        Just(Bad::None),
        (0usize..40).prop_map(Bad::ObsLen),
        (0usize..40).prop_map(Bad::OutLen),
        (1usize..2000).prop_map(Bad::ValuesShort),
        (1usize..100).prop_map(Bad::SpikesShort),
        Just(Bad::NullObs),
        Just(Bad::NullOut),
        Just(Bad::NullCounter),
        Just(Bad::MisalignedValues),
        (2u32..u32::MAX).prop_map(Bad::Noise),
    ]
}

/// Runs `act_fixed` (or `act_f32`) with one hostile argument and returns the status.
fn hostile_act(m: &LsdppoModel, fixed: bool, obs_bits: &[u32], bad: &Bad) -> LsdppoStatus {
    let (mut nv, mut ns) = (0usize, 0usize);
    // SAFETY: opened handle, valid out-pointers.
    let st = unsafe { lsdppo_workspace_size(m, &mut nv, &mut ns) };
    assert_eq!(st, LsdppoStatus::Ok);
    let mut obs: Vec<u32> = obs_bits.to_vec();
    let mut out_len = golden::golden_spec().chunk_len();
    let mut noise = LSDPPO_NOISE_DDPM;
    match bad {
        Bad::ObsLen(n) => obs.resize(*n, 0),
        Bad::OutLen(n) => out_len = *n,
        Bad::ValuesShort(k) => nv = nv.saturating_sub(*k),
        Bad::SpikesShort(k) => ns = ns.saturating_sub(*k),
        Bad::Noise(v) => noise = *v,
        _ => {}
    }
    // One spare value so a misaligned pointer still stays inside the allocation.
    let mut values = vec![0u32; nv + 1];
    let mut spikes = vec![0u8; ns];
    let mut out = vec![0u32; out_len];
    let mut c = new_counter();
    let obs_p = if matches!(bad, Bad::NullObs) {
        core::ptr::null()
    } else {
        obs.as_ptr()
    };
    let out_p = if matches!(bad, Bad::NullOut) {
        core::ptr::null_mut()
    } else {
        out.as_mut_ptr()
    };
    let c_p: *mut LsdppoCounter = if matches!(bad, Bad::NullCounter) {
        core::ptr::null_mut()
    } else {
        &mut *c
    };
    let mut values_p = values.as_mut_ptr();
    if matches!(bad, Bad::MisalignedValues) {
        values_p = values_p.cast::<u8>().wrapping_add(1).cast();
    }
    /// The call on one path; the u32 buffers stand for i32 or f32 (same size and alignment).
    fn call<T>(
        f: ActFn<T>,
        m: &LsdppoModel,
        (obs, obs_len): (*const u32, usize),
        noise: u32,
        (values, nv): (*mut u32, usize),
        (spikes, ns): (*mut u8, usize),
        c: *mut LsdppoCounter,
        (out, out_len): (*mut u32, usize),
    ) -> LsdppoStatus {
        // SAFETY: every non-null pointer points into a live allocation of at least the
        // stated length (the misaligned one has a spare element), none shared.
        unsafe {
            f(
                m,
                obs.cast(),
                obs_len,
                5,
                noise,
                values.cast(),
                nv,
                spikes,
                ns,
                c,
                out.cast(),
                out_len,
            )
        }
    }
    let (o, v, sp, out) = (
        (obs_p, obs.len()),
        (values_p, nv),
        (spikes.as_mut_ptr(), ns),
        (out_p, out_len),
    );
    if fixed {
        call(lsdppo_act_fixed, m, o, noise, v, sp, c_p, out)
    } else {
        call(lsdppo_act_f32, m, o, noise, v, sp, c_p, out)
    }
}

fn expected(bad: &Bad, fixed: bool, obs_bits: &[u32]) -> LsdppoStatus {
    let chunk = golden::golden_spec().chunk_len();
    let finite = fixed || obs_bits.iter().all(|b| f32::from_bits(*b).is_finite());
    match bad {
        Bad::None if finite => LsdppoStatus::Ok,
        Bad::None => LsdppoStatus::NonFiniteObs,
        Bad::ObsLen(n) if *n == 9 && finite => LsdppoStatus::Ok,
        Bad::ObsLen(n) if *n == 9 => LsdppoStatus::NonFiniteObs,
        Bad::ObsLen(_) => LsdppoStatus::ObsLength,
        Bad::OutLen(n) if *n == chunk && finite => LsdppoStatus::Ok,
        Bad::OutLen(n) if *n == chunk => LsdppoStatus::NonFiniteObs,
        Bad::OutLen(_) => LsdppoStatus::OutLength,
        Bad::ValuesShort(_) | Bad::SpikesShort(_) => LsdppoStatus::WorkspaceTooSmall,
        Bad::NullObs | Bad::NullOut | Bad::NullCounter => LsdppoStatus::NullPointer,
        Bad::MisalignedValues => LsdppoStatus::Misaligned,
        Bad::Noise(_) => LsdppoStatus::BadArgument,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    /// Random observations (any i32 / any f32 bit pattern, NaN and ∞ included) with one
    /// hostile argument give exactly the documented status, on both paths.
    #[test]
    fn act_gives_a_status_for_any_arguments(
        obs_bits in proptest::collection::vec(any::<u32>(), 9),
        bad in bad_strategy(),
        fixed in any::<bool>(),
    ) {
        let blob = committed_blob();
        let mut m = new_model();
        prop_assert_eq!(open(&blob, &mut m), LsdppoStatus::Ok);
        let st = hostile_act(&m, fixed, &obs_bits, &bad);
        let want = expected(&bad, fixed, &obs_bits);
        let short = matches!(bad, Bad::ValuesShort(_) | Bad::SpikesShort(_));
        let finite = fixed || obs_bits.iter().all(|b| f32::from_bits(*b).is_finite());
        if short && !finite {
            // Two errors at once: either report is right.
            prop_assert!(matches!(st, LsdppoStatus::WorkspaceTooSmall | LsdppoStatus::NonFiniteObs));
        } else {
            prop_assert_eq!(st, want, "{:?}", bad);
        }
    }

    /// Corrupted blobs — truncated, bytes changed (with the CRC left stale or recomputed so
    /// the deeper checks run), or random — are refused with a status or, if they still
    /// validate, run on both paths without trouble.
    #[test]
    fn open_and_act_survive_corrupt_blobs(
        cut in 0usize..36_000,
        // Half the changed bytes land in the header and tensor table (first 512 bytes),
        // where the reader's range checks live; the rest anywhere, tensors included.
        flips in proptest::collection::vec((prop_oneof![0usize..512, 0usize..36_000], any::<u8>()), 0..6),
        fix_crc in any::<bool>(),
        random in proptest::option::weighted(0.1, proptest::collection::vec(any::<u8>(), 0..512)),
    ) {
        let mut blob = match random {
            Some(r) => r,
            None => committed_blob(),
        };
        for (at, v) in &flips {
            let i = at % blob.len().max(1);
            if let Some(b) = blob.get_mut(i) {
                *b ^= *v | 1;
            }
        }
        if fix_crc && blob.len() >= 4 {
            let n = blob.len() - 4;
            let crc = crc32(&blob[..n]).to_le_bytes();
            blob[n..].copy_from_slice(&crc);
        }
        if cut < blob.len() && cut % 3 == 0 {
            blob.truncate(cut);
        }
        let mut m = new_model();
        let st = open(&blob, &mut m);
        prop_assert_eq!(st == LsdppoStatus::Ok, Model::from_bytes(&blob).is_ok());
        // The explanation agrees and is NUL-terminated UTF-8 at any buffer size.
        let mut why = vec![0xAAu8; 1 + cut % 97];
        // SAFETY: valid, disjoint buffers.
        let st2 = unsafe {
            lsdppo_explain_blob(blob.as_ptr(), blob.len(), why.as_mut_ptr().cast(), why.len())
        };
        prop_assert_eq!(st2, st);
        let text = CStr::from_bytes_until_nul(&why).expect("NUL-terminated");
        prop_assert!(text.to_str().is_ok());
        if st == LsdppoStatus::Ok {
            let (mut nv, mut ns) = (0usize, 0usize);
            // SAFETY: opened handle, valid out-pointers.
            prop_assert_eq!(unsafe { lsdppo_workspace_size(&*m, &mut nv, &mut ns) }, LsdppoStatus::Ok);
            // A changed header may ask for a huge workspace; run only what fits in memory.
            if nv < 1 << 22 {
                let mut info = core::mem::MaybeUninit::<LsdppoInfo>::uninit();
                // SAFETY: as above; written before read.
                prop_assert_eq!(unsafe { lsdppo_model_info(&*m, info.as_mut_ptr()) }, LsdppoStatus::Ok);
                // SAFETY: filled by the call above.
                let info = unsafe { info.assume_init() };
                let obs = vec![7 << 12; info.obs_dim as usize];
                let mut c = new_counter();
                let mut b = bufs::<i32>(&m);
                prop_assert_eq!(act_fixed(&m, &obs, &mut b, &mut c), LsdppoStatus::Ok);
                let mut bf = bufs::<f32>(&m);
                let obs_f = vec![1.75f32; info.obs_dim as usize];
                let want = if info.has_f32 == 1 { LsdppoStatus::Ok } else { LsdppoStatus::NoF32Weights };
                prop_assert_eq!(act_f32(&m, &obs_f, &mut bf, &mut c), want);
            }
        } else {
            // SAFETY: the handle reads as not opened after a failed open.
            let st2 = unsafe { lsdppo_workspace_size(&*m, &mut 0, &mut 0) };
            prop_assert_eq!(st2, LsdppoStatus::NotOpen);
        }
    }
}
