//! The trainer's matrix products: dense ones through nalgebra/matrixmultiply, or through
//! faer (runtime SIMD dispatch up to AVX-512, a safe API over nalgebra's column-major
//! storage) for the large transposed products where it measured faster, and spike-aware ones for
//! operands whose entries are small non-negative integers (the spike and residual spike
//! streams of the SNN body) through a gather kernel that only touches the non-zero
//! entries (very sparse operands) or the table-lookup kernel of [`super::lut`] (wide
//! layers at training's spike rates). Not for anything but `f32` products of [`Mat`]s.
//!
//! Reduction orders, which fix the bits:
//! - dense ([`Backend::Dense`]): faer's blocked order. faer splits a threaded product
//!   over output tiles only (each element's reduction over the inner dimension is the same
//!   for any thread count — tested bitwise with 1 and 2 threads below);
//! - spikes ([`Backend::Spikes`]): every output element is `0 + v₁·a₁ + v₂·a₂ + …` over
//!   the operand's non-zero entries in ascending inner index, each term a rounded product
//!   and each sum rounded (no fused multiply-add). That is bit for bit the sequential dense
//!   sum over the whole inner dimension [`reference()`] computes, because a zero term adds
//!   exactly nothing (x + ±0 = x for x ≠ −0, and the sum starts at +0, so it is never −0):
//!   tested. The two backends differ from each other in the last bits, as any two dense
//!   orders do; which one a product uses depends only on the operand's data (its density),
//!   never on the thread count.

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use super::Mat;
use super::lut::{self, Digits};

/// Which kernel computes a product.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// faer's dense product.
    Dense,
    /// The gather kernel over the non-zero entries of the spike operand.
    Spikes,
    /// The table-lookup kernel of [`super::lut`], with the encoding of the operand's
    /// entries (0 ..= 3).
    Lut(Digits),
}

/// Density (fraction of non-zero entries) below which a spike operand goes through the
/// gather kernel. Measured on the trainer's shapes (docs/MATMUL.md): at the SNN's ≈ 25 %
/// the aligned gather kernel with its index lists is only ≈ 1.1× faer's AVX-512 dense
/// product at H 256 (and slower at H 2048), which showed no gain end to end, so only very
/// sparse operands take it.
pub const SPIKE_DENSITY_MAX: f64 = 0.05;

/// Products with fewer multiply-adds than this run on one thread; larger ones split
/// their output tiles over the current rayon pool (docs/MATMUL.md).
pub const PAR_MIN_MACS: usize = 1 << 22;

fn view(m: &Mat) -> MatRef<'_, f32> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

fn view_mut(m: &mut Mat) -> MatMut<'_, f32> {
    let (r, c) = m.shape();
    MatMut::from_column_major_slice_mut(m.as_mut_slice(), r, c)
}

/// The parallelism a dense product of `macs` multiply-adds gets: both cores only for a
/// large product called outside a rayon task (inside one, the caller's per-chunk
/// parallelism already has the cores, and faer's nested workers would compete with it).
fn auto_par(macs: usize) -> Par {
    if macs >= PAR_MIN_MACS
        && rayon::current_num_threads() > 1
        && rayon::current_thread_index().is_none()
    {
        Par::rayon(0)
    } else {
        Par::Seq
    }
}

/// `a · b`; with [`Backend::Spikes`], `b` is the sparse operand.
pub fn nn(a: &Mat, b: &Mat, backend: Backend, par: Par) -> Mat {
    assert_eq!(a.ncols(), b.nrows(), "nn: inner dimensions");
    match backend {
        Backend::Dense => {
            let mut out = Mat::zeros(a.nrows(), b.ncols());
            matmul(
                view_mut(&mut out),
                Accum::Replace,
                view(a),
                view(b),
                1.0,
                par,
            );
            out
        }
        Backend::Spikes => gather(a, &Lists::of_columns(b), b.ncols()),
        Backend::Lut(d) => {
            let mut out = Mat::zeros(a.nrows(), b.ncols());
            lut::add_nn(&mut out, a, b, d);
            out
        }
    }
}

/// `aᵀ · b` (dense only).
pub fn tn(a: &Mat, b: &Mat, _backend: Backend, par: Par) -> Mat {
    assert_eq!(a.nrows(), b.nrows(), "tn: inner dimensions");
    let mut out = Mat::zeros(a.ncols(), b.ncols());
    matmul(
        view_mut(&mut out),
        Accum::Replace,
        view(a).transpose(),
        view(b),
        1.0,
        par,
    );
    out
}

/// `a · bᵀ`; with [`Backend::Spikes`], `b` is the sparse operand.
pub fn nt(a: &Mat, b: &Mat, backend: Backend, par: Par) -> Mat {
    assert_eq!(a.ncols(), b.ncols(), "nt: inner dimensions");
    match backend {
        Backend::Dense => {
            let mut out = Mat::zeros(a.nrows(), b.nrows());
            matmul(
                view_mut(&mut out),
                Accum::Replace,
                view(a),
                view(b).transpose(),
                1.0,
                par,
            );
            out
        }
        Backend::Spikes => gather(a, &Lists::of_rows(b), b.nrows()),
        Backend::Lut(d) => {
            let mut out = Mat::zeros(a.nrows(), b.nrows());
            lut::add_nt(&mut out, a, b, d);
            out
        }
    }
}

/// Fraction of non-zero entries of `m`.
pub fn density(m: &Mat) -> f64 {
    let nz = m.iter().filter(|v| **v != 0.0).count();
    nz as f64 / m.len().max(1) as f64
}

/// Whether fewer than [`SPIKE_DENSITY_MAX`] of `m`'s entries are non-zero; stops scanning
/// as soon as the answer is no (at training's ≈ 25 % after about a fifth of the matrix).
fn sparse_enough(m: &Mat) -> bool {
    let limit = (m.len() as f64 * SPIKE_DENSITY_MAX) as usize;
    let mut nz = 0usize;
    for chunk in m.as_slice().chunks(4096) {
        nz += chunk.iter().filter(|v| **v != 0.0).count();
        if nz >= limit {
            return false;
        }
    }
    nz < limit
}

/// The kernel of a product whose other operand has `rows` rows (output rows).
fn spike_backend(x: &Mat, spiking: bool, rows: usize) -> Backend {
    if !spiking {
        Backend::Dense
    } else if sparse_enough(x) {
        Backend::Spikes
    } else if LUT_ON && lut_shape(rows, x.ncols()) {
        Digits::of(x).map_or(Backend::Dense, Backend::Lut)
    } else {
        Backend::Dense
    }
}

/// Whether spike operands denser than [`SPIKE_DENSITY_MAX`] go through the table-lookup
/// kernel (`LSDPPO_NO_LUT` set at build time turns it off, for side-by-side benches).
const LUT_ON: bool = option_env!("LSDPPO_NO_LUT").is_none();

/// Spike products with at least this many output rows take the lookup kernel at any
/// column count: at H 2048 it bought 1.18× end to end (docs/MATMUL.md).
const LUT_MIN_ROWS: usize = 1024;

/// Narrower spike products (down to [`LUT_WIDE_MIN_ROWS`] rows) take it only over at least
/// this many batch columns: the update's and pretraining's time-stacked chunks (3 · 128
/// columns) gain, while the rollout's 3 · 32 columns would pay the table builds for too
/// few columns (slower on the AVX-512 machine of 2026-12-21). Measured on the AVX2 EPYC
/// (2026-12-24): a DPPO update at H 256 median 12.7 → 12.1 s (docs/MATMUL.md).
const LUT_WIDE_MIN_COLS: usize = 256;

/// See [`LUT_WIDE_MIN_COLS`].
const LUT_WIDE_MIN_ROWS: usize = 256;

/// Whether a spike product with `rows` output rows over `cols` batch columns goes through
/// the lookup kernel (shape only, never the thread count).
fn lut_shape(rows: usize, cols: usize) -> bool {
    rows >= LUT_MIN_ROWS || (rows >= LUT_WIDE_MIN_ROWS && cols >= LUT_WIDE_MIN_COLS)
}

/// Products with fewer multiply-adds than this stay on nalgebra/matrixmultiply: in the
/// trainer (two gradient chunks on two cores) faer's per-call setup made the H 256 net
/// 2.4× slower end to end when it took every product (docs/MATMUL.md), while at H 2048 its
/// transposed product is 1.8× matrixmultiply's.
pub const FAER_MIN_MACS: usize = 1 << 26;

/// The transposed product `Wᵀ·dY` goes to faer from this many multiply-adds (H 256 block
/// layers over a 384-column chunk: 2²⁴·1.5): nalgebra copies W transposed (a strided
/// scalar loop, 3 % of a fine-tuning iteration in the profile) before its product, and
/// faer reads the transposed view directly. DPPO update at H 256 on the AVX2 EPYC
/// (2026-12-24): median 11.5 → 10.8 s (docs/MATMUL.md). The rollout's 96-column products
/// (2²²·1.5) stay on nalgebra.
pub const FAER_TN_MIN_MACS: usize = 1 << 24;

/// The forward product `W · X` of a linear layer; `spiking` says that X holds small
/// non-negative integers (spikes), which may then go through the gather kernel.
pub fn linear_forward_product(w: &Mat, x: &Mat, spiking: bool) -> Mat {
    match spike_backend(x, spiking, w.nrows()) {
        b @ (Backend::Spikes | Backend::Lut(_)) => nn(w, x, b, Par::Seq),
        Backend::Dense => w * x,
    }
}

/// The weight gradient `dY · Xᵀ` of a linear layer (see [`linear_forward_product`]).
pub fn weight_grad_product(dy: &Mat, x: &Mat, spiking: bool) -> Mat {
    let mut acc = Mat::zeros(dy.nrows(), x.nrows());
    add_weight_grad(&mut acc, dy, x, spiking);
    acc
}

/// `acc += dY · Xᵀ`: the weight gradient accumulated in place. The dense case is one faer
/// product that adds into `acc` and reads X through a transposed view (nalgebra's
/// `dy * x.transpose()` first copied X transposed: 4 % of a fine-tuning iteration,
/// profiled).
pub fn add_weight_grad(acc: &mut Mat, dy: &Mat, x: &Mat, spiking: bool) {
    assert_eq!(dy.ncols(), x.ncols(), "dY·Xᵀ: inner dimensions");
    assert_eq!(acc.shape(), (dy.nrows(), x.nrows()), "dY·Xᵀ: output shape");
    match spike_backend(x, spiking, dy.nrows()) {
        Backend::Spikes => *acc += nt(dy, x, Backend::Spikes, Par::Seq),
        Backend::Lut(d) => lut::add_nt(acc, dy, x, d),
        Backend::Dense => matmul(
            view_mut(acc),
            Accum::Add,
            view(dy),
            view(x).transpose(),
            1.0,
            Par::Seq,
        ),
    }
}

/// The input gradient `Wᵀ · dY` of a linear layer: faer from [`FAER_TN_MIN_MACS`]
/// (nalgebra's transposed product is its slow case, and its explicit transpose a copy per
/// call), nalgebra with an explicit transpose below. The choice depends on the shapes only.
pub fn tn_auto(w: &Mat, dy: &Mat) -> Mat {
    let macs = w.nrows() * w.ncols() * dy.ncols();
    if macs >= FAER_TN_MIN_MACS {
        tn(w, dy, Backend::Dense, auto_par(macs))
    } else {
        w.transpose() * dy
    }
}

/// The sequential dense product `a · b` with every element summed `0 + a₀b₀ + a₁b₁ + …`
/// in inner-index order, no fused multiply-add: the order the gather kernel reproduces.
pub fn reference(a: &Mat, b: &Mat) -> Mat {
    Mat::from_fn(a.nrows(), b.ncols(), |i, j| {
        let mut acc = 0.0f32;
        for k in 0..a.ncols() {
            acc += a[(i, k)] * b[(k, j)];
        }
        acc
    })
}

/// For each output column, the inner indices of the non-zero operand entries (ascending)
/// and their values, in one flat array with offsets.
#[derive(Debug)]
struct Lists {
    start: Vec<usize>,
    idx: Vec<u32>,
    val: Vec<f32>,
    ones: bool,
}

impl Lists {
    /// Output column j ← the non-zero rows of column j of `b` (for `a · b`). Branch-free:
    /// every row index is written at the cursor and the cursor moves only past non-zeros
    /// (a data-dependent branch mispredicts at the SNN's ≈ 25 % and cost 4× as much).
    fn of_columns(b: &Mat) -> Self {
        let (k, n) = b.shape();
        let mut idx = vec![0u32; b.len() + 1];
        let mut start = Vec::with_capacity(n + 1);
        let mut at = 0usize;
        for j in 0..n {
            start.push(at);
            for (i, &v) in b.as_slice()[j * k..(j + 1) * k].iter().enumerate() {
                idx[at] = i as u32;
                at += usize::from(v != 0.0);
            }
        }
        start.push(at);
        idx.truncate(at);
        Self::with_values(start, idx, b, |j, i| (i, j))
    }

    /// Output column r ← the non-zero columns of row r of `b` (for `a · bᵀ`), ascending.
    /// Branch-free like [`Lists::of_columns`]: each row's segment has one spare slot for
    /// the cursor's write past its last entry; the segments are then packed.
    fn of_rows(b: &Mat) -> Self {
        let (r, c) = b.shape();
        let mut count = vec![0usize; r];
        for col in b.as_slice().chunks_exact(r.max(1)).take(c) {
            for (n, x) in count.iter_mut().zip(col) {
                *n += usize::from(*x != 0.0);
            }
        }
        let mut fill = Vec::with_capacity(r);
        let mut padded = 0usize;
        for n in &count {
            fill.push(padded);
            padded += n + 1;
        }
        let mut pidx = vec![0u32; padded];
        for (j, col) in b.as_slice().chunks_exact(r.max(1)).take(c).enumerate() {
            for (f, &x) in fill.iter_mut().zip(col) {
                pidx[*f] = j as u32;
                *f += usize::from(x != 0.0);
            }
        }
        let mut start = Vec::with_capacity(r + 1);
        let mut idx = Vec::with_capacity(padded);
        let mut seg = 0usize;
        for n in &count {
            start.push(idx.len());
            idx.extend_from_slice(&pidx[seg..seg + n]);
            seg += n + 1;
        }
        start.push(idx.len());
        Self::with_values(start, idx, b, |row, col| (row, col))
    }

    /// The lists with their values: none stored when every non-zero entry of `b` is 1 (the
    /// spike streams), else `b` at (`at(list, index)`) for every entry.
    fn with_values(
        start: Vec<usize>,
        idx: Vec<u32>,
        b: &Mat,
        at: impl Fn(usize, usize) -> (usize, usize),
    ) -> Self {
        // Over the slice (nalgebra's element iterator cost 3 ns per entry here), folded
        // without a short cut so the compiler vectorises it.
        let ones = b.as_slice().iter().fold(true, |ok, v| {
            ok & ((*v == 0.0) | (v.to_bits() == 1.0f32.to_bits()))
        });
        let mut val = Vec::new();
        if !ones {
            val.reserve(idx.len());
            for l in 0..start.len().saturating_sub(1) {
                for &i in &idx[start[l]..start[l + 1]] {
                    val.push(b[at(l, i as usize)]);
                }
            }
        }
        Lists {
            start,
            idx,
            val,
            ones,
        }
    }
}

/// out[:, j] = Σ over list j of val · a[:, idx], element sums in list order.
///
/// The output is computed in blocks of [`RB`] rows (four AVX-512 registers of
/// accumulators), one output column at a time walking its list, so the block of `a`'s rows
/// stays in cache across the columns; rows past the last full block go through a plain
/// loop with the same order. `a` is first copied to a 64-byte aligned buffer: nalgebra's
/// buffers are 16-byte aligned, and with every 64-float block split across cache lines the
/// kernel took 2.2× as long (366 vs 166 µs at H 256, 25 % spikes; docs/MATMUL.md).
fn gather(a: &Mat, lists: &Lists, ncols: usize) -> Mat {
    let m = a.nrows();
    let mut out = Mat::zeros(m, ncols);
    let mut buf = vec![0.0f32; a.len() + 16];
    let skip = (16 - (buf.as_ptr() as usize / 4) % 16) % 16;
    let aligned = &mut buf[skip..skip + a.len()];
    aligned.copy_from_slice(a.as_slice());
    pulp::Arch::new().dispatch(Gather {
        a: aligned,
        m,
        lists,
        out: out.as_mut_slice(),
    });
    out
}

/// Rows per block of the gather kernel.
const RB: usize = 64;

struct Gather<'a> {
    a: &'a [f32],
    m: usize,
    lists: &'a Lists,
    out: &'a mut [f32],
}

impl Gather<'_> {
    #[inline(always)]
    fn run<const ONES: bool>(self) {
        let Gather { a, m, lists, out } = self;
        let ncols = lists.start.len().saturating_sub(1);
        let full = m / RB * RB;
        let (idx, val) = (&lists.idx, &lists.val);
        let value = |p: usize| if ONES { 1.0 } else { val[p] };
        for i0 in (0..full).step_by(RB) {
            for j in 0..ncols {
                let mut acc = [0.0f32; RB];
                for p in lists.start[j]..lists.start[j + 1] {
                    let off = idx[p] as usize * m + i0;
                    // A fixed-size block, so the accumulators stay in registers.
                    let Ok(src) = <&[f32; RB]>::try_from(&a[off..off + RB]) else {
                        continue; // unreachable: the slice has RB entries
                    };
                    let v = value(p);
                    for r in 0..RB {
                        if ONES {
                            acc[r] += src[r];
                        } else {
                            acc[r] += v * src[r];
                        }
                    }
                }
                out[j * m + i0..j * m + i0 + RB].copy_from_slice(&acc);
            }
        }
        if full < m {
            for j in 0..ncols {
                let dst = &mut out[j * m + full..(j + 1) * m];
                for p in lists.start[j]..lists.start[j + 1] {
                    let k = idx[p] as usize;
                    let v = value(p);
                    for (d, x) in dst.iter_mut().zip(&a[k * m + full..(k + 1) * m]) {
                        *d += v * x;
                    }
                }
            }
        }
    }
}

impl pulp::WithSimd for Gather<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        if self.lists.ones {
            self.run::<true>();
        } else {
            self.run::<false>();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::gradcheck::{bits, mat, spikes};
    use super::*;

    #[test]
    fn gather_kernel_equals_the_sequential_dense_product_bitwise() {
        // 300 rows: two full row blocks and a tail.
        for (residual, seed) in [(false, 1u64), (true, 2)] {
            let w = mat(300, 70, seed);
            let s = spikes(70, 45, 0.25, residual, seed + 10);
            let got = nn(&w, &s, Backend::Spikes, Par::Seq);
            assert_eq!(bits(&got), bits(&reference(&w, &s)), "forward");
            let dy = mat(300, 45, seed + 20);
            let got = nt(&dy, &s, Backend::Spikes, Par::Seq);
            let want = reference(&dy, &s.transpose());
            assert_eq!(bits(&got), bits(&want), "weight gradient");
            // And close to faer's dense order (a different but fixed rounding).
            let dense = nn(&w, &s, Backend::Dense, Par::Seq);
            assert!((dense - reference(&w, &s)).abs().max() < 1e-4);
        }
    }

    #[test]
    fn wide_spike_products_take_the_lookup_kernel_and_match_the_dense_product() {
        let (h, n) = (LUT_MIN_ROWS, 40);
        for (residual, seed) in [(false, 31u64), (true, 32)] {
            let x = spikes(300, n, 0.25, residual, seed);
            let digits = if residual {
                Digits::TwoBit
            } else {
                Digits::Binary
            };
            assert_eq!(spike_backend(&x, true, h), Backend::Lut(digits));
            assert_eq!(spike_backend(&x, true, h - 1), Backend::Dense);
            assert_eq!(spike_backend(&x, false, h), Backend::Dense);
            let w = mat(h, 300, seed + 1);
            let fwd = linear_forward_product(&w, &x, true);
            assert!((&fwd - &w * &x).abs().max() < 1e-4, "forward");
            let dy = mat(h, n, seed + 2);
            let start = mat(h, 300, seed + 3);
            let mut acc = start.clone();
            add_weight_grad(&mut acc, &dy, &x, true);
            let want = start + &dy * x.transpose();
            assert!((acc - want).abs().max() < 1e-4, "weight gradient");
        }
        // Entries above 3 have no table encoding: dense.
        let big = Mat::from_element(300, n, 4.0);
        assert_eq!(spike_backend(&big, true, h), Backend::Dense);
        // Narrower layers take it over a wide batch only (the update's chunks, not the
        // rollout's), and the result still matches the dense product.
        let (hw, nw) = (LUT_WIDE_MIN_ROWS, LUT_WIDE_MIN_COLS);
        let x = spikes(200, nw, 0.25, false, 35);
        assert_eq!(spike_backend(&x, true, hw), Backend::Lut(Digits::Binary));
        assert_eq!(spike_backend(&x, true, hw - 1), Backend::Dense);
        let narrow = spikes(200, nw - 1, 0.25, false, 36);
        assert_eq!(spike_backend(&narrow, true, hw), Backend::Dense);
        let w = mat(hw, 200, 37);
        assert!((linear_forward_product(&w, &x, true) - &w * &x).abs().max() < 1e-4);
    }

    #[test]
    fn the_transposed_product_agrees_on_both_sides_of_its_threshold() {
        // 256 × 256 over 256 columns reaches FAER_TN_MIN_MACS (faer), over 255 it does not.
        const { assert!(256 * 256 * 256 >= FAER_TN_MIN_MACS && 256 * 256 * 255 < FAER_TN_MIN_MACS) };
        let w = mat(256, 256, 41);
        for n in [255usize, 256] {
            let dy = mat(256, n, 42 + n as u64);
            let want = w.transpose() * &dy;
            assert!((tn_auto(&w, &dy) - want).abs().max() < 1e-3, "n {n}");
        }
    }

    #[test]
    fn the_density_test_counts_non_zero_entries() {
        let sparse = spikes(100, 100, 0.02, false, 4);
        let dense = spikes(100, 100, 0.25, false, 5);
        assert!(density(&sparse) < SPIKE_DENSITY_MAX && sparse_enough(&sparse));
        assert!(density(&dense) > SPIKE_DENSITY_MAX && !sparse_enough(&dense));
        assert!(!sparse_enough(&Mat::from_element(3, 3, 1.0)));
    }

    #[test]
    fn gather_kernel_handles_empty_and_full_operands() {
        let w = mat(130, 9, 3);
        let zero = Mat::zeros(9, 4);
        assert_eq!(
            bits(&nn(&w, &zero, Backend::Spikes, Par::Seq)),
            vec![0; 130 * 4]
        );
        let ones = Mat::from_element(9, 4, 1.0);
        let got = nn(&w, &ones, Backend::Spikes, Par::Seq);
        assert_eq!(bits(&got), bits(&reference(&w, &ones)));
    }

    #[test]
    fn dense_products_match_nalgebra_and_do_not_depend_on_the_thread_count() {
        // Shapes of the paper net's block layers (H 2048 scaled to 512 to keep it short).
        let (h, tb) = (512, 384);
        let w = mat(h, h, 5);
        let x = mat(h, tb, 6);
        let dy = mat(h, tb, 7);
        let pool = |n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .expect("pool")
        };
        let run = |n: usize| {
            pool(n).install(|| {
                (
                    nn(&w, &x, Backend::Dense, Par::rayon(0)),
                    tn(&w, &dy, Backend::Dense, Par::rayon(0)),
                    nt(&dy, &x, Backend::Dense, Par::rayon(0)),
                )
            })
        };
        let (a1, b1, c1) = run(1);
        let (a2, b2, c2) = run(2);
        assert_eq!(bits(&a1), bits(&a2), "W·X");
        assert_eq!(bits(&b1), bits(&b2), "Wᵀ·dY");
        assert_eq!(bits(&c1), bits(&c2), "dY·Xᵀ");
        let seq = nn(&w, &x, Backend::Dense, Par::Seq);
        assert_eq!(bits(&seq), bits(&a1), "sequential = threaded");
        assert!((a1 - &w * &x).abs().max() < 1e-3);
        assert!((b1 - w.transpose() * &dy).abs().max() < 1e-3);
        assert!((c1 - &dy * x.transpose()).abs().max() < 1e-3);
    }
}
