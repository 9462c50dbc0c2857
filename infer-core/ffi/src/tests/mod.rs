//! Tests of the C ABI, run on the host through the `extern "C"` functions themselves:
//! the checked-in header against cbindgen, the committed golden blob against its spec,
//! C-API bits and counts against infer-core's Rust API, the argument checks, and (in
//! `fuzz`) random blobs, lengths, pointers and values. A panic inside an `extern "C"`
//! function aborts this process, so a passing run is the evidence that no such input
//! reaches the bare-metal panic handler. Not for the arithmetic (infer-core's tests).

#![allow(unsafe_code)]

use std::boxed::Box;
use std::ffi::CStr;
use std::path::PathBuf;
use std::vec;
use std::vec::Vec;

use infer_core::{I16F16, Model};

use crate::golden;
use crate::*;

fn crate_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn committed_blob() -> Vec<u8> {
    std::fs::read(crate_dir().join("golden/model.bin")).expect("golden/model.bin")
}

fn new_model() -> Box<LsdppoModel> {
    Box::new(LsdppoModel {
        opaque: [0; LSDPPO_MODEL_WORDS],
    })
}

fn new_counter() -> Box<LsdppoCounter> {
    Box::new(LsdppoCounter {
        opaque: [0; LSDPPO_COUNTER_WORDS],
    })
}

fn open(blob: &[u8], m: &mut LsdppoModel) -> LsdppoStatus {
    // SAFETY: `blob` outlives every use of `m` in each test that calls this.
    unsafe { lsdppo_model_open(blob.as_ptr(), blob.len(), m) }
}

fn totals(c: &LsdppoCounter) -> [u64; 12] {
    let mut t = LsdppoCounts::default();
    // SAFETY: valid counter and out-pointer.
    let st = unsafe { lsdppo_counts(c, &mut t) };
    assert_eq!(st, LsdppoStatus::Ok);
    t.to_array()
}

/// Buffers of one act call, sized as the model asks.
struct Bufs<T> {
    values: Vec<T>,
    spikes: Vec<u8>,
    out: Vec<T>,
}

fn bufs<T: Copy + Default>(m: &LsdppoModel) -> Bufs<T> {
    let (mut nv, mut ns) = (0usize, 0usize);
    // SAFETY: opened handle, valid out-pointers.
    let st = unsafe { lsdppo_workspace_size(m, &mut nv, &mut ns) };
    assert_eq!(st, LsdppoStatus::Ok);
    let mut info = core::mem::MaybeUninit::<LsdppoInfo>::uninit();
    // SAFETY: as above; `info` is written before it is read.
    let st = unsafe { lsdppo_model_info(m, info.as_mut_ptr()) };
    assert_eq!(st, LsdppoStatus::Ok);
    // SAFETY: filled by the successful call above.
    let info = unsafe { info.assume_init() };
    Bufs {
        values: vec![T::default(); nv],
        spikes: vec![0; ns],
        out: vec![T::default(); info.chunk_len as usize],
    }
}

/// The signature both `act` entry points share, over their element type.
type ActFn<T> = unsafe extern "C" fn(
    *const LsdppoModel,
    *const T,
    usize,
    u64,
    u32,
    *mut T,
    usize,
    *mut u8,
    usize,
    *mut LsdppoCounter,
    *mut T,
    usize,
) -> LsdppoStatus;

/// One `act` call with the golden seed and DDPM noise into `b`.
fn act<T>(
    f: ActFn<T>,
    m: &LsdppoModel,
    obs: &[T],
    b: &mut Bufs<T>,
    c: &mut LsdppoCounter,
) -> LsdppoStatus {
    // SAFETY: every pointer comes from a live, correctly sized, unshared allocation.
    unsafe {
        f(
            m,
            obs.as_ptr(),
            obs.len(),
            golden::GOLDEN_ACT_SEED,
            LSDPPO_NOISE_DDPM,
            b.values.as_mut_ptr(),
            b.values.len(),
            b.spikes.as_mut_ptr(),
            b.spikes.len(),
            c,
            b.out.as_mut_ptr(),
            b.out.len(),
        )
    }
}

fn act_fixed(
    m: &LsdppoModel,
    obs: &[i32],
    b: &mut Bufs<i32>,
    c: &mut LsdppoCounter,
) -> LsdppoStatus {
    act(lsdppo_act_fixed, m, obs, b, c)
}

fn act_f32(m: &LsdppoModel, obs: &[f32], b: &mut Bufs<f32>, c: &mut LsdppoCounter) -> LsdppoStatus {
    act(lsdppo_act_f32, m, obs, b, c)
}

#[test]
fn header_is_what_the_code_declares() {
    let dir = crate_dir();
    let config = cbindgen::Config::from_file(dir.join("cbindgen.toml")).expect("cbindgen.toml");
    let bindings = cbindgen::Builder::new()
        .with_config(config)
        .with_src(dir.join("src/lib.rs"))
        .generate()
        .expect("cbindgen");
    let mut fresh = Vec::new();
    bindings.write(&mut fresh);
    let path = dir.join("include/lsdppo.h");
    if std::env::var_os("LSDPPO_BLESS").is_some() {
        std::fs::write(&path, &fresh).expect("write header");
    }
    let old = std::fs::read(&path).unwrap_or_default();
    assert!(
        old == fresh,
        "include/lsdppo.h differs from what cbindgen generates from src/; \
         regenerate with `LSDPPO_BLESS=1 cargo test -p infer-core-ffi header`"
    );
}

#[test]
fn committed_blob_is_the_golden_spec() {
    let fresh = golden::blob(&golden::golden_spec()).expect("write");
    assert!(
        committed_blob() == fresh,
        "golden/model.bin is not what the writer makes of golden::golden_spec(); regenerate \
         with `cargo run -p infer-core-ffi --example golden -- blob golden \
         infer-core/ffi/golden/model.bin` (only after an intended change of the writer)"
    );
}

#[test]
fn c_api_gives_the_rust_bits_and_counts() {
    let blob = committed_blob();
    let model = Model::from_bytes(&blob).expect("valid");
    let obs = golden::observation(model.spec().obs_dim as usize);
    let want = golden::run::<I16F16>(&model, &obs).expect("act");
    let obs_f: Vec<f32> = obs.iter().map(|v| v.to_num::<f32>()).collect();
    let want_f = golden::run::<f32>(&model, &obs_f).expect("act f32");

    let mut m = new_model();
    assert_eq!(open(&blob, &mut m), LsdppoStatus::Ok);
    let mut c = new_counter();
    let mut b = bufs::<i32>(&m);
    let obs_bits: Vec<i32> = obs.iter().map(|v| v.to_bits()).collect();
    assert_eq!(act_fixed(&m, &obs_bits, &mut b, &mut c), LsdppoStatus::Ok);
    let want_bits: Vec<i32> = want.out.iter().map(|v| v.to_bits()).collect();
    assert_eq!(b.out, want_bits);
    assert_eq!(totals(&c), golden::totals(&want.counts));

    // SAFETY: valid counter.
    assert_eq!(unsafe { lsdppo_counter_reset(&mut *c) }, LsdppoStatus::Ok);
    let mut bf = bufs::<f32>(&m);
    assert_eq!(act_f32(&m, &obs_f, &mut bf, &mut c), LsdppoStatus::Ok);
    let got: Vec<u32> = bf.out.iter().map(|v| v.to_bits()).collect();
    let exp: Vec<u32> = want_f.out.iter().map(|v| v.to_bits()).collect();
    assert_eq!(got, exp);
    assert_eq!(totals(&c), golden::totals(&want_f.counts));

    // Per-layer counts add up to the totals; a layer index past the table is refused.
    let mut macs = 0;
    for l in 0..LSDPPO_MAX_LAYERS {
        let mut lc = LsdppoLayerCounts::default();
        // SAFETY: valid counter and out-pointer.
        let st = unsafe { lsdppo_layer_counts(&*c, l, &mut lc) };
        assert_eq!(st, LsdppoStatus::Ok);
        macs += lc.macs;
    }
    assert_eq!(macs, totals(&c)[0]);
    let mut lc = LsdppoLayerCounts::default();
    // SAFETY: as above.
    let st = unsafe { lsdppo_layer_counts(&*c, LSDPPO_MAX_LAYERS, &mut lc) };
    assert_eq!(st, LsdppoStatus::BadArgument);
}

#[test]
fn model_info_points_at_the_callers_blob() {
    let blob = committed_blob();
    let mut m = new_model();
    assert_eq!(open(&blob, &mut m), LsdppoStatus::Ok);
    let mut info = core::mem::MaybeUninit::<LsdppoInfo>::uninit();
    // SAFETY: opened handle, valid out-pointer.
    let st = unsafe { lsdppo_model_info(&*m, info.as_mut_ptr()) };
    assert_eq!(st, LsdppoStatus::Ok);
    // SAFETY: filled by the call above.
    let info = unsafe { info.assume_init() };
    assert_eq!(
        info.blob,
        blob.as_ptr(),
        "the model borrows the blob, no copy"
    );
    assert_eq!(info.blob_len, blob.len());
    let s = golden::golden_spec();
    assert_eq!((info.obs_dim, info.chunk_len), (9, s.chunk_len() as u32));
    assert_eq!((info.has_f32, info.has_finetuned, info.sdli), (1, 1, 1));
}

#[test]
fn every_status_has_a_name_and_unknown_codes_too() {
    for s in crate::status::ALL_STATUS {
        // SAFETY: the function returns a static NUL-terminated string.
        let name = unsafe { CStr::from_ptr(lsdppo_status_str(s as i32)) };
        assert!(!name.is_empty());
    }
    // SAFETY: as above.
    let unknown = unsafe { CStr::from_ptr(lsdppo_status_str(-7)) };
    assert_eq!(unknown.to_str(), Ok("unknown status"));
}

#[test]
fn explain_blob_names_the_check_and_truncates() {
    let mut blob = committed_blob();
    let n = blob.len();
    blob[n - 1] ^= 1;
    let mut buf = [0x55u8; 24];
    // SAFETY: valid, disjoint buffers.
    let st = unsafe {
        lsdppo_explain_blob(
            blob.as_ptr(),
            blob.len(),
            buf.as_mut_ptr().cast(),
            buf.len(),
        )
    };
    assert_eq!(st, LsdppoStatus::ChecksumMismatch);
    let text = CStr::from_bytes_until_nul(&buf).expect("NUL-terminated");
    assert_eq!(text.to_bytes().len(), 23);
    assert!(
        text.to_str()
            .expect("utf8")
            .starts_with("model blob checksum")
    );
}

#[test]
fn handles_unopened_null_misaligned_and_failed_open() {
    let blob = committed_blob();
    let mut m = new_model();
    let (mut nv, mut ns) = (0usize, 0usize);
    // SAFETY: a zero-filled handle is a valid "not opened" handle.
    let st = unsafe { lsdppo_workspace_size(&*m, &mut nv, &mut ns) };
    assert_eq!(st, LsdppoStatus::NotOpen);
    // SAFETY: null is checked before any use.
    let st = unsafe { lsdppo_workspace_size(core::ptr::null(), &mut nv, &mut ns) };
    assert_eq!(st, LsdppoStatus::NullPointer);
    // SAFETY: as above.
    let st = unsafe { lsdppo_model_open(blob.as_ptr(), blob.len(), core::ptr::null_mut()) };
    assert_eq!(st, LsdppoStatus::NullPointer);
    let odd = (&mut *m as *mut LsdppoModel)
        .cast::<u8>()
        .wrapping_add(4)
        .cast::<LsdppoModel>();
    // SAFETY: a misaligned handle is refused before it is touched.
    let st = unsafe { lsdppo_model_open(blob.as_ptr(), blob.len(), odd) };
    assert_eq!(st, LsdppoStatus::Misaligned);
    assert_eq!(open(&blob, &mut m), LsdppoStatus::Ok);
    // A failed open on an opened handle leaves it not opened.
    assert_eq!(open(&blob[..100], &mut m), LsdppoStatus::Truncated);
    // SAFETY: valid handle (not opened).
    let st = unsafe { lsdppo_workspace_size(&*m, &mut nv, &mut ns) };
    assert_eq!(st, LsdppoStatus::NotOpen);
    // The handle may not overlap the blob it borrows.
    let mut words = vec![0u64; LSDPPO_MODEL_WORDS + blob.len() / 8 + 1];
    let base = words.as_mut_ptr();
    // SAFETY: both ranges lie inside `words`; the call refuses them before reading.
    let st = unsafe { lsdppo_model_open(base.cast(), blob.len(), base.cast()) };
    assert_eq!(st, LsdppoStatus::Overlap);
}

#[test]
fn overlapping_workspace_or_output_is_refused() {
    let blob = committed_blob();
    let mut m = new_model();
    assert_eq!(open(&blob, &mut m), LsdppoStatus::Ok);
    let mut c = new_counter();
    let mut b = bufs::<i32>(&m);
    let obs = [0i32; 9];
    let nv = b.values.len();
    let out_len = b.out.len();
    let base = b.values.as_mut_ptr();
    // SAFETY: every range lies inside live allocations; the call refuses the overlap
    // between `values` and `out` before it writes anything.
    let st = unsafe {
        lsdppo_act_fixed(
            &*m,
            obs.as_ptr(),
            obs.len(),
            1,
            LSDPPO_NOISE_MEAN_PATH,
            base,
            nv,
            b.spikes.as_mut_ptr(),
            b.spikes.len(),
            &mut *c,
            base.wrapping_add(nv - out_len),
            out_len,
        )
    };
    assert_eq!(st, LsdppoStatus::Overlap);
    assert_eq!(totals(&c), [0; 12], "nothing ran");
}

#[test]
fn out_pointers_inside_the_handle_or_counter_are_refused() {
    let blob = committed_blob();
    let mut m = new_model();
    assert_eq!(open(&blob, &mut m), LsdppoStatus::Ok);
    let inside_model = (&mut *m as *mut LsdppoModel)
        .cast::<usize>()
        .wrapping_add(8);
    // SAFETY: both out-pointers lie inside the live handle; the call refuses them before
    // writing.
    let st = unsafe { lsdppo_workspace_size(&*m, inside_model, inside_model.wrapping_add(1)) };
    assert_eq!(st, LsdppoStatus::Overlap);
    let mut c = new_counter();
    let inside_counter = (&mut *c as *mut LsdppoCounter).cast::<LsdppoCounts>();
    // SAFETY: as above, inside the live counter.
    let st = unsafe { lsdppo_counts(&*c, inside_counter) };
    assert_eq!(st, LsdppoStatus::Overlap);
}

mod fuzz;
