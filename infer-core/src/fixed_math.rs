//! Integer building blocks of the fixed path: Q8.24 products with one rounding,
//! saturation, integer square root, e^(−a) by range reduction and a short Taylor series,
//! the Mish and sigmoid built on it, and LayerNorm statistics taken from wide (Q32 in i64)
//! pre-normalisation sums. Every function here is total (no panics, no overflow for any
//! input) so the forward pass built on them cannot fail. Not for layer loops (see
//! `kernels`).

/// Fractional bits of every value inside the fixed path (Q8.24 in an i32).
pub const FRAC: u32 = 24;
/// One in Q8.24.
pub const ONE: i32 = 1 << FRAC;
/// One in Q16.16, the format of observations and actions at the API boundary.
pub const ONE_Q16: i32 = 1 << 16;
/// Fractional bits of the wide LayerNorm input (Q32 in an i64).
pub const WIDE: u32 = 32;
/// Largest |value| of a wide LayerNorm input (2⁵⁰ raw, ±2¹⁸ in real units): sums of up to
/// 2¹² of them stay inside i64.
pub const WIDE_LIMIT: i64 = 1 << 50;

/// Saturates an i64 to the i32 range.
#[inline]
pub fn sat32(v: i64) -> i32 {
    v.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

/// Arithmetic right shift by `s` with round-half-up (`s` ≤ 62).
#[inline]
pub fn shr_round(v: i64, s: u32) -> i64 {
    if s == 0 {
        v
    } else {
        (v >> s) + ((v >> (s - 1)) & 1)
    }
}

/// `v · 2^(to − from)`: a rounded right shift when `from > to`, a left shift saturating
/// at ±i64::MAX otherwise.
#[inline]
pub fn rescale(v: i64, from: u32, to: u32) -> i64 {
    if from >= to {
        shr_round(v, (from - to).min(63))
    } else {
        let s = (to - from).min(63);
        if v.unsigned_abs() >> (63 - s) != 0 {
            if v < 0 { i64::MIN + 1 } else { i64::MAX }
        } else {
            v << s
        }
    }
}

/// Q8.24 × Q8.24 → Q8.24 in i64, rounded once (|a·b| < 2⁶², so no overflow).
#[inline]
pub fn mul_q(a: i32, b: i32) -> i64 {
    shr_round(i64::from(a) * i64::from(b), FRAC)
}

/// ⌊√v⌋ by the digit-by-digit method (exact for every u64).
pub fn isqrt(v: u64) -> u64 {
    let mut rem = v;
    let mut root = 0u64;
    let mut bit = 1u64 << 62;
    while bit > v {
        bit >>= 2;
    }
    while bit != 0 {
        if rem >= root + bit {
            rem -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    root
}

/// Fractional bits of the exponential's result (Q2.30).
const E: u32 = 30;
/// ln 2 in Q0.32.
const LN2_Q32: i64 = 2_977_044_472;
/// Terms of the Taylor series of e^(−r) on [0, ln 2): the first omitted one is below
/// 0.7¹¹/11! < 5·10⁻¹⁰.
const TAYLOR_TERMS: usize = 11;
/// (−1)^i / i! in Q2.30, i = 0..TAYLOR_TERMS, rounded to nearest.
const TAYLOR: [i64; TAYLOR_TERMS] = {
    let mut c = [0i64; TAYLOR_TERMS];
    let mut fact = 1i64;
    let mut i = 0;
    while i < TAYLOR_TERMS {
        if i > 0 {
            fact *= i as i64;
        }
        let v = ((1i64 << E) + fact / 2) / fact;
        c[i] = if i % 2 == 0 { v } else { -v };
        i += 1;
    }
    c
};

/// e^(−a) for `a` ≥ 0 in Q8.24, as Q2.30 (≤ 2³⁰). `a` = k·ln 2 + r with 0 ≤ r < ln 2;
/// e^(−r) from its Taylor series by Horner in Q2.30, then shifted right by k. Arguments
/// beyond 32 give 0 (e^(−32) < 2⁻⁴⁶). Measured worst error below 3·2⁻³⁰ (unit tests).
pub fn exp_neg(a: i64) -> i64 {
    let a = a.clamp(0, 32 << FRAC);
    let a32 = a << (32 - FRAC); // Q32, ≤ 2^37
    let k = a32 / LN2_Q32;
    let r = shr_round(a32 - k * LN2_Q32, 32 - E); // Q30, < ln 2
    let mut p = TAYLOR[TAYLOR_TERMS - 1];
    for &c in TAYLOR[..TAYLOR_TERMS - 1].iter().rev() {
        // |r| < 2^30 and |p| ≤ 2^30: the product stays below 2^60.
        p = c + shr_round(r * p, E);
    }
    if k >= 62 { 0 } else { shr_round(p, k as u32) }
}

/// Mish, x · tanh(ln(1 + eˣ)), in Q8.24. With w = e^(−|x|): for x ≤ 0,
/// Mish(x) = x · w(w + 2) / (w(w + 2) + 2); for x > 0, Mish(x) = x · (1 + 2w) / (1 + 2w + 2w²).
/// Measured worst error ≤ 1.5 units of the last place over [−40, 40] (unit tests).
pub fn mish_q(x: i32) -> i32 {
    let w = exp_neg(i64::from(x).abs()); // Q30, ≤ 2^30
    let one = 1i64 << E;
    let ratio = if x <= 0 {
        let num = w * (w + 2 * one); // Q60, ≤ 3·2^60
        let den = (num >> E) + 2 * one; // Q30, ≥ 2^31
        ((num + den / 2) / den).min(one)
    } else {
        let a = one + 2 * w; // Q30, ≤ 3·2^30
        let den = a + shr_round(2 * w * w, E);
        ((a << E) + den / 2) / den
    };
    sat32(shr_round(i64::from(x) * ratio, E))
}

/// The logistic sigmoid 1/(1 + e⁻ˣ) in Q8.24: 1/(1 + w) for x ≥ 0, w/(1 + w) below, with
/// w = e^(−|x|). Measured worst error ≤ 1 unit of the last place (unit tests).
pub fn sigmoid_q(x: i32) -> i32 {
    let w = exp_neg(i64::from(x).abs());
    let den = (1i64 << E) + w; // Q30, in [2^30, 2^31]
    let num = if x >= 0 { 1i64 << E } else { w };
    sat32(((num << FRAC) + den / 2) / den)
}

/// LayerNorm's ε as `mant · 2^−frac` (the header's fixed-point copy: a 32-bit mantissa
/// with as many fractional bits as fit, so ε keeps 31 significant bits at any size).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LnEps {
    /// ε · 2^frac, rounded.
    pub mant: u32,
    /// Fractional bits (≤ 62).
    pub frac: u32,
}

impl LnEps {
    /// The fixed-point copy of `eps` (in (0, 1]): the most fractional bits (≤ 62) whose
    /// rounding fits a u32, and never a zero mantissa.
    pub fn of(eps: f64) -> Self {
        let mut frac = 62u32;
        while frac > 0 && libm::round(libm::ldexp(eps, frac as i32)) > f64::from(u32::MAX) {
            frac -= 1;
        }
        let mant = libm::round(libm::ldexp(eps, frac as i32)).clamp(1.0, f64::from(u32::MAX));
        Self {
            mant: mant as u32,
            frac,
        }
    }
}

/// What LayerNorm needs from one vector of wide (Q32) values: its mean and the factors
/// that turn a deviation into a Q8.24 normalised value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LnStats {
    mean: i64,
    /// Deviations are rounded right by `pre` bits to at most 2³¹ before the product.
    pre: u32,
    /// 2^(30 + L) / std, in (2³⁰, 2³¹], with L the bit length of the integer std.
    rstd: i64,
    /// Right shift of (deviation · rstd) to Q8.24.
    post: u32,
}

impl LnStats {
    /// Mean and reciprocal standard deviation (population variance plus ε) of the `n`
    /// wide values `v(0) … v(n−1)` (Q32, each clamped to ±[`WIDE_LIMIT`]) with ε = `eps`. The variance is summed over deviations rounded to 25 significant bits
    /// (so 2¹² squares stay below 2⁶²), scaled up by a power of four before its integer
    /// square root so the root carries 30 or more bits, and the reciprocal carries 31.
    #[inline(always)]
    pub fn of(n: usize, v: impl Fn(usize) -> i64, eps: LnEps) -> Self {
        Self::of_values((0..n).map(&v), eps)
    }

    /// [`Self::of`] over the values an iterator yields (walked twice, through clones), so
    /// that a caller can hand in zipped slices the compiler vectorises without bounds
    /// checks.
    #[inline(always)]
    pub fn of_values(values: impl Iterator<Item = i64> + Clone, eps: LnEps) -> Self {
        let vals = || values.clone().map(|v| v.clamp(-WIDE_LIMIT, WIDE_LIMIT));
        // One pass for the count, the sum and the range: the largest |v − mean| is at the
        // smallest or the largest v.
        let (mut n, mut sum, mut lo, mut hi) = (0usize, 0i64, i64::MAX, i64::MIN);
        for v in vals() {
            n += 1;
            sum += v;
            lo = lo.min(v);
            hi = hi.max(v);
        }
        let count = n.max(1) as i64;
        let mean = (sum + count / 2).div_euclid(count);
        let max_dev = if n == 0 {
            0
        } else {
            (hi - mean).unsigned_abs().max((mean - lo).unsigned_abs())
        };
        let bits = 64 - max_dev.leading_zeros();
        let s2 = bits.saturating_sub(25);
        let sq: u64 = vals()
            .map(|v| shr_round(v - mean, s2).unsigned_abs().pow(2))
            .sum();
        // The variance is in Q(64 − 2·s2); ε to that.
        let eps = rescale(i64::from(eps.mant), eps.frac.min(62), 64 - 2 * s2).unsigned_abs();
        let var = (sq / count as u64).saturating_add(eps).max(1);
        // Scale the variance up by 4^k to at least 2^60 so its root carries 30+ bits.
        let k = var.leading_zeros().saturating_sub(2) / 2;
        let std = isqrt(var << (2 * k)).max(1); // Q(32 − s2 + k), in [2^30, 2^32)
        let l = 64 - std.leading_zeros();
        let rstd = ((1u64 << (30 + l)) / std) as i64;
        let pre = bits.saturating_sub(31);
        // norm = dev·2^pre·rstd·2^−(30+L)·2^(k − s2) in real units: the Q8.24 shift below
        // (pre ≤ s2 and l ≥ 31 > k, so it is at least 7).
        let post = (6 + l + s2).saturating_sub(pre + k);
        Self {
            mean,
            pre,
            rstd,
            post,
        }
    }

    /// The normalised value of wide `v` times gain `g` plus shift `b` (both Q8.24), in
    /// Q8.24, saturated.
    #[inline(always)]
    pub fn apply(&self, v: i64, g: i32, b: i32) -> i32 {
        let d = shr_round(v.clamp(-WIDE_LIMIT, WIDE_LIMIT) - self.mean, self.pre);
        // |d| ≤ 2^31 (by the choice of `pre`) and rstd ≤ 2^31: the product is below 2^62.
        let norm = sat32(shr_round(d * self.rstd, self.post));
        sat32(mul_q(norm, g) + i64::from(b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(x: f64) -> i32 {
        libm::round(x * f64::from(ONE)) as i32
    }
    fn f(v: i32) -> f64 {
        f64::from(v) / f64::from(ONE)
    }
    const ULP: f64 = 1.0 / (1u64 << FRAC) as f64;

    #[test]
    fn isqrt_is_exact_floor() {
        for v in [
            0u64,
            1,
            2,
            3,
            4,
            15,
            16,
            17,
            1 << 40,
            (1 << 40) + 1,
            u64::MAX,
            u64::MAX - 1,
            999_999_999_999,
        ] {
            let r = isqrt(v);
            assert!(r.checked_mul(r).is_some_and(|sq| sq <= v), "{v}: {r}");
            assert!(
                (r + 1).checked_mul(r + 1).is_none_or(|sq| sq > v),
                "{v}: {r}"
            );
        }
    }

    #[test]
    fn exp_neg_error_is_a_few_units_of_q30() {
        let mut worst = 0.0f64;
        let mut a = 0.0;
        while a <= 34.0 {
            let aq = q(a);
            let want = libm::exp(-f(aq));
            let got = exp_neg(i64::from(aq)) as f64 / f64::from(1u32 << E);
            worst = worst.max((got - want).abs() * f64::from(1u32 << E));
            a += 1.0 / 1024.0 + 1e-7;
        }
        assert!(worst < 3.0, "exp_neg worst error {worst} units of 2^-30");
        assert_eq!(exp_neg(0), 1 << E);
        assert_eq!(exp_neg(i64::MAX), 0);
        assert_eq!(exp_neg(-5), 1 << E);
    }

    /// Worst |error| of `fq` against `want` over [lo, hi] at 2^−12 steps plus an offset
    /// that hits odd fractions, in units of the last place of Q8.24.
    fn worst_ulps(fq: fn(i32) -> i32, want: fn(f64) -> f64, lo: f64, hi: f64) -> f64 {
        let mut worst = 0.0f64;
        let mut x = lo;
        while x <= hi {
            let xq = q(x);
            worst = worst.max((f(fq(xq)) - want(f(xq))).abs() / ULP);
            x += 1.0 / 4096.0 + 3.1e-7;
        }
        worst
    }

    fn mish_f64(x: f64) -> f64 {
        x * libm::tanh(libm::log1p(libm::exp(x)))
    }

    #[test]
    fn mish_error_is_about_one_ulp() {
        let worst = worst_ulps(mish_q, mish_f64, -40.0, 40.0);
        assert!(worst <= 1.5, "mish worst error {worst} ulp");
    }

    #[test]
    fn sigmoid_error_is_about_one_ulp() {
        let worst = worst_ulps(sigmoid_q, |x| 1.0 / (1.0 + libm::exp(-x)), -40.0, 40.0);
        assert!(worst <= 1.0, "sigmoid worst error {worst} ulp");
    }

    #[test]
    fn extremes_do_not_overflow() {
        for x in [i32::MIN, i32::MIN + 1, -1, 0, 1, i32::MAX] {
            let m = mish_q(x);
            assert!(m <= x.max(0) && m >= -ONE, "{x}: {m}");
            let s = sigmoid_q(x);
            assert!((0..=ONE).contains(&s));
        }
        assert_eq!(mish_q(i32::MAX), i32::MAX);
        assert_eq!(mul_q(i32::MIN, i32::MIN), 1i64 << 38);
        assert_eq!(rescale(-3, 0, 62), i64::MIN + 1);
        assert_eq!(rescale(3, 0, 4), 48);
        assert_eq!(rescale(-3, 1, 0), -1);
    }

    /// LayerNorm of `xs` (real units) through the wide path against f64.
    fn ln_error(xs: &[f64], eps: f64) -> f64 {
        let wide: std::vec::Vec<i64> = xs
            .iter()
            .map(|&x| libm::round(x * 4_294_967_296.0) as i64)
            .collect();
        let st = LnStats::of(wide.len(), |i| wide[i], LnEps::of(eps));
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / n;
        let r = 1.0 / libm::sqrt(var + eps);
        xs.iter()
            .zip(&wide)
            .map(|(&x, &w)| (f(st.apply(w, ONE, 0)) - (x - mean) * r).abs() / ULP)
            .fold(0.0, f64::max)
    }

    #[test]
    fn layer_norm_from_wide_sums_is_within_two_ulp() {
        let mut rng = crate::rng::SplitMix64::new(5);
        for (n, spread, offset) in [
            (256usize, 1.0, 0.0),
            (2048, 0.01, 3.0),
            (64, 50.0, -20.0),
            (4096, 1e-3, 0.5),
            (7, 3.0, 1000.0),
        ] {
            let xs: std::vec::Vec<f64> = (0..n)
                .map(|_| offset + spread * (rng.gaussian_q16() as f64 / 65536.0))
                .collect();
            let e = ln_error(&xs, 1e-5);
            assert!(e <= 2.0, "n {n} spread {spread}: {e} ulp");
        }
        // A constant vector normalises to the shift; the extremes saturate, not overflow.
        let st = LnStats::of(16, |_| 5 << 32, LnEps::of(1e-5));
        assert_eq!(st.apply(5 << 32, ONE, 7), 7);
        let st = LnStats::of(3, |i| [i64::MIN, 0, i64::MAX][i], LnEps::of(1e-8));
        assert_eq!(
            LnEps::of(1.0),
            LnEps {
                mant: 1 << 31,
                frac: 31
            }
        );
        assert_eq!(LnEps::of(1e-8).frac, 58);
        let _ = (
            st.apply(i64::MIN, i32::MAX, i32::MAX),
            st.apply(i64::MAX, i32::MIN, 0),
        );
    }
}
