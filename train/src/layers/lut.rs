//! A product `A · B` for a `B` whose entries are small non-negative integers (the spike
//! streams of the SNN body: 0/1 spikes, or residual spike counts 0–3), by table lookup
//! instead of multiplication ("method of four Russians").
//!
//! The inner dimension is cut into groups of four binary entries (or two entries of two
//! bits each). For a block of [`RB`] rows of A and one group, a table holds all 16 sums
//! `Σ_b digit_b · A[rows, j₀ + b]`; every output column then adds the one table entry its
//! four (two) operand entries select. One vector add does the work of four (two)
//! multiply-adds, whatever the spike rate, while the accumulators stay in registers and the
//! tables of [`GB`] groups stay in cache (docs/MATMUL.md has the measurements).
//!
//! Rounding: each output element is `C + T₁ + T₂ + …` over the groups in ascending order,
//! each table entry itself a rounded sum of its digits' columns in ascending order — a
//! fixed order that depends only on the shapes, never on the data or the thread count. It
//! differs from a dense product's order in the last bits like any two dense orders do; on
//! operands whose sums are exact in f32 (dyadic values of bounded size) both give the same
//! bits (tested). What this is not for: dense operands, or entries above 3 (the caller checks
//! with [`Digits::of`]).

use super::Mat;

/// Rows of A per table (two AVX-512 registers of accumulators per output column).
pub const RB: usize = 32;

/// Groups whose tables are built together and then read by every output column of a row
/// block before the next ones: 96 tables of 16 × [`RB`] floats are 192 KiB, in L2. 12
/// (24 KiB, in L1) measured within noise of it on the corrected kernel (docs/MATMUL.md).
pub const GB: usize = 96;

/// Output columns read together (independent accumulator chains).
const CB: usize = 4;

/// How the integer operand's entries are encoded into 4-bit table indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Digits {
    /// Entries 0 or 1: four inner indices per group, one bit each.
    Binary,
    /// Entries 0 ..= 3: two inner indices per group, two bits each.
    TwoBit,
}

impl Digits {
    /// The encoding that holds every entry of `b`, or `None` if some entry is not an
    /// integer in 0 ..= 3 (then the product must be dense).
    pub fn of(b: &Mat) -> Option<Self> {
        let (mut binary, mut two) = (true, true);
        // Compared as bits (±0 both encode as 0: a zero digit adds nothing to a table).
        let [one, two_f, three] = [1.0f32, 2.0, 3.0].map(f32::to_bits);
        for &v in b.as_slice() {
            let zero = (v.to_bits() & 0x7fff_ffff) == 0;
            binary &= zero | (v.to_bits() == one);
            two &= zero | (v.to_bits() == one) | (v.to_bits() == two_f) | (v.to_bits() == three);
        }
        if binary {
            Some(Self::Binary)
        } else if two {
            Some(Self::TwoBit)
        } else {
            None
        }
    }

    /// Inner indices per group.
    const fn per_group(self) -> usize {
        match self {
            Self::Binary => 4,
            Self::TwoBit => 2,
        }
    }

    /// Bits per inner index.
    const fn bits(self) -> usize {
        match self {
            Self::Binary => 1,
            Self::TwoBit => 2,
        }
    }
}

/// The 4-bit table index of every (output column, group), column-major: `codes[c * groups
/// + g]`.
struct Codes {
    codes: Vec<u8>,
    groups: usize,
    digits: Digits,
}

impl Codes {
    /// Codes of `B = b` for `A · B` (the inner index runs down b's columns).
    fn of_columns(b: &Mat, digits: Digits) -> Self {
        let (q, p) = b.shape();
        let per = digits.per_group();
        let groups = q.div_ceil(per);
        let mut codes = vec![0u8; groups * p];
        for (c, col) in b.as_slice().chunks_exact(q.max(1)).take(p).enumerate() {
            let dst = &mut codes[c * groups..(c + 1) * groups];
            for (j, &v) in col.iter().enumerate() {
                dst[j / per] |= (v as u8) << (digits.bits() * (j % per));
            }
        }
        Self {
            codes,
            groups,
            digits,
        }
    }

    /// Codes of `B = bᵀ` for `A · bᵀ` (the inner index runs along b's rows).
    fn of_rows(b: &Mat, digits: Digits) -> Self {
        let (p, q) = b.shape();
        let per = digits.per_group();
        let groups = q.div_ceil(per);
        let mut codes = vec![0u8; groups * p];
        for (j, col) in b.as_slice().chunks_exact(p.max(1)).take(q).enumerate() {
            let (g, shift) = (j / per, digits.bits() * (j % per));
            for (c, &v) in col.iter().enumerate() {
                codes[c * groups + g] |= (v as u8) << shift;
            }
        }
        Self {
            codes,
            groups,
            digits,
        }
    }

    fn columns(&self) -> usize {
        self.codes.len() / self.groups.max(1)
    }
}

/// `acc += a · b` for an integer operand `b` with entries in 0 ..= 3 encoded as `digits`.
pub fn add_nn(acc: &mut Mat, a: &Mat, b: &Mat, digits: Digits) {
    assert_eq!(a.ncols(), b.nrows(), "lut A·B: inner dimensions");
    assert_eq!(acc.shape(), (a.nrows(), b.ncols()), "lut A·B: output shape");
    run(acc, a, &Codes::of_columns(b, digits));
}

/// `acc += a · bᵀ` for an integer operand `b` (see [`add_nn`]).
pub fn add_nt(acc: &mut Mat, a: &Mat, b: &Mat, digits: Digits) {
    assert_eq!(a.ncols(), b.ncols(), "lut A·Bᵀ: inner dimensions");
    assert_eq!(
        acc.shape(),
        (a.nrows(), b.nrows()),
        "lut A·Bᵀ: output shape"
    );
    run(acc, a, &Codes::of_rows(b, digits));
}

/// A 64-byte aligned run of `len` floats in `store`, grown if needed; its contents are
/// whatever an earlier product left (every caller writes before it reads, except padding
/// rows past m, which only ever feed output rows past m).
fn aligned(store: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if store.len() < len + 16 {
        store.resize(len + 16, 0.0);
    }
    let skip = (16 - (store.as_ptr() as usize / 4) % 16) % 16;
    &mut store[skip..skip + len]
}

/// Per-thread scratch (packed A, blocked output, tables): a fresh 16 MiB buffer per call
/// cost page faults and zeroing worth a quarter of a paper-width product (profiled).
#[derive(Default)]
struct Scratch {
    a: Vec<f32>,
    out: Vec<f32>,
    tables: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

fn run(acc: &mut Mat, a: &Mat, codes: &Codes) {
    SCRATCH.with(|s| match s.try_borrow_mut() {
        Ok(mut s) => run_in(&mut s, acc, a, codes),
        // Not reentrant in practice; a nested call just gets its own buffers.
        Err(_) => run_in(&mut Scratch::default(), acc, a, codes),
    });
}

fn run_in(scratch: &mut Scratch, acc: &mut Mat, a: &Mat, codes: &Codes) {
    let (m, q) = a.shape();
    let p = codes.columns();
    if m == 0 || p == 0 || codes.groups == 0 {
        return;
    }
    let blocks = m.div_ceil(RB);
    // A copied block by block (column j of block b at (b * q + j) * RB), so that a table
    // build reads contiguous memory: read in place, the builds missed the cache on every
    // 128-byte piece of A (35 % of the kernel, profiled).
    let Scratch {
        a: a_store,
        out: out_store,
        tables: table_store,
    } = scratch;
    let packed = aligned(a_store, blocks * q * RB);
    pulp::Arch::new().dispatch(Pack {
        m,
        cols: q,
        src: a.as_slice(),
        dst: packed,
        to_blocked: true,
    });
    // The output in the same blocked layout (block b of column c at (b * p + c) * RB).
    let out = aligned(out_store, blocks * p * RB);
    pulp::Arch::new().dispatch(Pack {
        m,
        cols: p,
        src: acc.as_slice(),
        dst: out,
        to_blocked: true,
    });
    let tables = aligned(table_store, GB * 16 * RB);
    pulp::Arch::new().dispatch(Lookup {
        packed,
        q,
        codes,
        out,
        tables,
    });
    pulp::Arch::new().dispatch(Pack {
        m,
        cols: p,
        src: out,
        dst: acc.as_mut_slice(),
        to_blocked: false,
    });
}

/// The blocked copy between a column-major m × cols matrix and its blocked layout (column
/// j of row block b at (b · cols + j) · RB), `to_blocked` or back, in squares of 64
/// columns × every row block, so the 64 columns' pages stay in the TLB while each block's
/// part is contiguous; fixed-size pieces, so every copy is a few vector moves (a
/// `copy_from_slice` per 128-byte piece spent more in memmove calls than in copying).
/// Rows past m in the last block are left as they are: they only ever meet output rows
/// past m.
struct Pack<'a> {
    m: usize,
    cols: usize,
    src: &'a [f32],
    dst: &'a mut [f32],
    to_blocked: bool,
}

impl pulp::WithSimd for Pack<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Pack {
            m,
            cols,
            src,
            dst,
            to_blocked,
        } = self;
        let full = m / RB;
        // (source, destination) offsets of piece (b, j).
        let piece = |b: usize, j: usize| {
            let (mat, blk) = (j * m + b * RB, (b * cols + j) * RB);
            if to_blocked { (mat, blk) } else { (blk, mat) }
        };
        for j0 in (0..cols).step_by(64) {
            for b in 0..full {
                for j in j0..(j0 + 64).min(cols) {
                    let (from, to) = piece(b, j);
                    if let (Ok(d), Ok(s)) = (
                        <&mut [f32; RB]>::try_from(&mut dst[to..to + RB]),
                        <&[f32; RB]>::try_from(&src[from..from + RB]),
                    ) {
                        *d = *s;
                    }
                }
            }
        }
        let rows = m - full * RB;
        if rows > 0 {
            for j in 0..cols {
                let (from, to) = piece(full, j);
                dst[to..to + rows].copy_from_slice(&src[from..from + rows]);
            }
        }
    }
}

struct Lookup<'a> {
    packed: &'a [f32],
    q: usize,
    codes: &'a Codes,
    out: &'a mut [f32],
    tables: &'a mut [f32],
}

/// `d += x` over one block of RB.
#[inline(always)]
fn add_block(d: &mut [f32], x: &[f32]) {
    if let (Ok(d), Ok(x)) = (<&mut [f32; RB]>::try_from(d), <&[f32; RB]>::try_from(x)) {
        for r in 0..RB {
            d[r] += x[r];
        }
    }
}

impl Lookup<'_> {
    /// Builds the table of group `g` from the packed row block `blk` (q columns of RB)
    /// into `t`.
    #[inline(always)]
    fn build(blk: &[f32], q: usize, digits: Digits, g: usize, t: &mut [f32]) {
        let per = digits.per_group();
        let zero = [0.0f32; RB];
        // Inner indices past q (the last group's padding) read as zero columns.
        let column = |bit: usize| -> &[f32] {
            let j = g * per + bit;
            if j < q {
                &blk[j * RB..(j + 1) * RB]
            } else {
                &zero
            }
        };
        t[..RB].fill(0.0);
        match digits {
            Digits::Binary => {
                // Entry `code` = entry `code` without its lowest bit + that bit's column.
                for code in 1..16usize {
                    let (lo, hi) = t.split_at_mut(code * RB);
                    let dst = &mut hi[..RB];
                    dst.copy_from_slice(&lo[(code & (code - 1)) * RB..][..RB]);
                    add_block(dst, column(code.trailing_zeros() as usize));
                }
            }
            Digits::TwoBit => {
                // Entry v₀ + 4·v₁ = v₀·A[:, j₀] + v₁·A[:, j₀ + 1].
                let (c0, c1) = (column(0), column(1));
                for code in 1..16usize {
                    let (v0, v1) = ((code & 3) as f32, (code >> 2) as f32);
                    let dst = &mut t[code * RB..(code + 1) * RB];
                    for ((d, x0), x1) in dst.iter_mut().zip(c0).zip(c1) {
                        *d = v0 * x0 + v1 * x1;
                    }
                }
            }
        }
    }

    #[inline(always)]
    fn run(self) {
        let Lookup {
            packed,
            q,
            codes,
            out,
            tables,
        } = self;
        let groups = codes.groups;
        let p = codes.columns();
        for (out_blk, blk) in out
            .chunks_exact_mut(p * RB)
            .zip(packed.chunks_exact(q * RB))
        {
            for g0 in (0..groups).step_by(GB) {
                let gn = GB.min(groups - g0);
                for (k, t) in tables.chunks_exact_mut(16 * RB).take(gn).enumerate() {
                    Self::build(blk, q, codes.digits, g0 + k, t);
                }
                // Tables typed as [group][16 entries][RB]: a 4-bit code indexes without
                // a bounds check.
                let (groups_t, _) = tables[..gn * 16 * RB].as_chunks::<RB>().0.as_chunks::<16>();
                // Four output columns at a time: eight independent accumulator chains hide
                // the add latency (each column still sums its groups in ascending order).
                let mut quads = out_blk.chunks_exact_mut(CB * RB);
                for (cq, dst) in (&mut quads).enumerate() {
                    let (d01, d23) = dst.split_at_mut(2 * RB);
                    let (d0, d1) = d01.split_at_mut(RB);
                    let (d2, d3) = d23.split_at_mut(RB);
                    let (Ok(d0), Ok(d1), Ok(d2), Ok(d3)) = (
                        <&mut [f32; RB]>::try_from(d0),
                        <&mut [f32; RB]>::try_from(d1),
                        <&mut [f32; RB]>::try_from(d2),
                        <&mut [f32; RB]>::try_from(d3),
                    ) else {
                        continue; // unreachable: four blocks of RB
                    };
                    let (mut a0, mut a1, mut a2, mut a3) = (*d0, *d1, *d2, *d3);
                    let row = |i: usize| {
                        let c = cq * CB + i;
                        &codes.codes[c * groups + g0..c * groups + g0 + gn]
                    };
                    let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
                    let codes4 = r0.iter().zip(r1).zip(r2.iter().zip(r3));
                    for (t, ((&c0, &c1), (&c2, &c3))) in groups_t.iter().zip(codes4) {
                        let (t0, t1, t2, t3) = (
                            &t[usize::from(c0 & 15)],
                            &t[usize::from(c1 & 15)],
                            &t[usize::from(c2 & 15)],
                            &t[usize::from(c3 & 15)],
                        );
                        for i in 0..RB {
                            a0[i] += t0[i];
                            a1[i] += t1[i];
                            a2[i] += t2[i];
                            a3[i] += t3[i];
                        }
                    }
                    (*d0, *d1, *d2, *d3) = (a0, a1, a2, a3);
                }
                let done = p / CB * CB;
                for (i, dst) in quads.into_remainder().chunks_exact_mut(RB).enumerate() {
                    let c = done + i;
                    let Ok(dst) = <&mut [f32; RB]>::try_from(dst) else {
                        continue; // unreachable: chunks of RB
                    };
                    let mut acc = *dst;
                    let row = &codes.codes[c * groups + g0..c * groups + g0 + gn];
                    for (t, &code) in groups_t.iter().zip(row) {
                        let t = &t[usize::from(code & 15)];
                        for r in 0..RB {
                            acc[r] += t[r];
                        }
                    }
                    *dst = acc;
                }
            }
        }
    }
}

impl pulp::WithSimd for Lookup<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        self.run();
    }
}

#[cfg(test)]
mod tests {
    use super::super::gradcheck::{bits, mat, spikes};
    use super::*;

    /// Dyadic values k / 256 with |k| ≤ 256: every sum of a few thousand of them is exact
    /// in f32, whatever the order.
    fn dyadic(r: usize, c: usize, seed: u64) -> Mat {
        mat(r, c, seed).map(|v| (v * 256.0).round() / 256.0)
    }

    fn naive(a: &Mat, b: &Mat) -> Mat {
        Mat::from_fn(a.nrows(), b.ncols(), |i, j| {
            (0..a.ncols())
                .map(|k| f64::from(a[(i, k)]) * f64::from(b[(k, j)]))
                .sum::<f64>() as f32
        })
    }

    #[test]
    fn exact_sums_give_the_dense_bits_for_both_encodings_and_ragged_shapes() {
        // Rows not a multiple of RB, inner not a multiple of the group, several group blocks.
        for (m, q, p, residual, digits) in [
            (70, 61, 9, false, Digits::Binary),
            (33, 203, 17, false, Digits::Binary),
            (65, 58, 5, true, Digits::TwoBit),
            (32, 4, 1, false, Digits::Binary),
        ] {
            let a = dyadic(m, q, 1);
            let b = spikes(q, p, 0.3, residual, 2);
            assert_eq!(Digits::of(&b), Some(digits));
            let mut got = Mat::zeros(m, p);
            add_nn(&mut got, &a, &b, digits);
            assert_eq!(bits(&got), bits(&naive(&a, &b)), "A·B {m}×{q}×{p}");
            // A·Bᵀ with B given as its transpose, accumulating onto a start value.
            let start = dyadic(m, p, 3);
            let mut got = start.clone();
            add_nt(&mut got, &a, &b.transpose(), digits);
            assert_eq!(bits(&got), bits(&(naive(&a, &b) + &start)), "acc + A·Bᵀ");
        }
    }

    #[test]
    fn random_floats_agree_with_the_dense_product_to_rounding() {
        let a = mat(96, 300, 4);
        let b = spikes(300, 40, 0.25, false, 5);
        let mut got = Mat::zeros(96, 40);
        add_nn(&mut got, &a, &b, Digits::Binary);
        let err = (got - naive(&a, &b)).abs().max();
        assert!(err < 1e-4, "max error {err}");
    }

    #[test]
    fn the_encoding_check_refuses_what_it_cannot_hold() {
        assert_eq!(
            Digits::of(&spikes(5, 5, 0.5, false, 1)),
            Some(Digits::Binary)
        );
        assert_eq!(
            Digits::of(&spikes(9, 9, 0.9, true, 1)),
            Some(Digits::TwoBit)
        );
        assert_eq!(Digits::of(&Mat::from_element(2, 2, 4.0)), None);
        assert_eq!(Digits::of(&Mat::from_element(2, 2, 0.5)), None);
        assert_eq!(Digits::of(&Mat::from_element(2, 2, -1.0)), None);
        assert_eq!(Digits::of(&Mat::from_element(2, 2, f32::NAN)), None);
    }
}
