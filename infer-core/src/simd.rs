//! Runtime SIMD dispatch for the hot kernels, with no std and no `unsafe` of ours.
//!
//! What it is for: on x86-64 a kernel body handed to `widest` is compiled once per
//! SIMD level (baseline SSE2, AVX2 + FMA, AVX-512) and the widest one the CPU reports
//! (cpuid, read by `pulp` without std) runs. On other targets (Cortex-M) the body runs as
//! compiled for the target. The bodies are integer loops or f32 loops whose order of
//! operations is fixed by the source (Rust never contracts a multiply and an add into an
//! FMA on its own), so every level gives the same bits; only the speed differs.
//!
//! What it is not for: choosing a level by hand, or kernels whose result depends on the
//! level.

/// A kernel body for `pulp`'s dispatch. The body is called through `FnMut::call_mut`
/// with `#[inline(always)]`, so it is compiled inside pulp's `#[target_feature]`
/// function; handed over as a plain closure it would be called through an out-of-line
/// `FnOnce` shim compiled for the baseline (measured in the trainer, `train::layers`).
struct Body<F>(F);

impl<R, F: FnMut() -> R> pulp::WithSimd for Body<F> {
    type Output = R;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(mut self, _simd: S) -> R {
        (self.0)()
    }
}

/// Runs `f` compiled for the widest SIMD level this CPU has. Call it as
/// `widest(#[inline(always)] || { … })` so that the loops are inlined into the
/// level-specific copy.
#[inline(always)]
pub(crate) fn widest<R>(f: impl FnMut() -> R) -> R {
    pulp::Arch::new().dispatch(Body(f))
}

/// The SIMD level `widest` runs at on this CPU, for the benchmarks' output.
pub fn level() -> &'static str {
    struct Name;
    impl pulp::WithSimd for Name {
        type Output = &'static str;
        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, _simd: S) -> &'static str {
            core::any::type_name::<S>()
        }
    }
    let full = pulp::Arch::new().dispatch(Name);
    full.rsplit("::").next().unwrap_or(full)
}
