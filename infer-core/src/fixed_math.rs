//! Integer building blocks of the fixed path: Q16.16 products with one rounding,
//! saturation, integer square root, and the table-driven Mish and sigmoid. Every function
//! here is total (no panics, no overflow for any input) so the forward pass built on them
//! cannot fail. Not for layer loops (see `kernels`).

use crate::act_tables::{MISH_Q16, SIGMOID_Q16};

/// One in Q16.16.
pub const ONE: i32 = 1 << 16;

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
        (v + (1i64 << (s - 1))) >> s
    }
}

/// Q16.16 × Q16.16 → Q16.16 in i64, rounded once (|a·b| < 2⁶², so no overflow).
#[inline]
pub fn mul_q16(a: i32, b: i32) -> i64 {
    shr_round(i64::from(a) * i64::from(b), 16)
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

/// Linear interpolation in a table sampled every 1/32 starting at `x0` (Q16.16 in and out);
/// `x` must already be inside the table's range.
#[inline]
fn lerp(table: &[i32], x: i32, x0: i32) -> i32 {
    let pos = i64::from(x) - i64::from(x0); // Q16, ≥ 0
    let idx = (pos >> 11) as usize; // 2^16 / 32 = 2^11 per entry
    let frac = pos & 0x7FF;
    match (table.get(idx), table.get(idx + 1)) {
        (Some(&a), Some(&b)) => {
            sat32(i64::from(a) + (((i64::from(b) - i64::from(a)) * frac) >> 11))
        }
        (Some(&a), None) => a,
        _ => 0,
    }
}

/// Mish in Q16.16: table on [−16, 8], identity above, 0 below.
#[inline]
pub fn mish_q16(x: i32) -> i32 {
    if x >= 8 * ONE {
        x
    } else if x <= -16 * ONE {
        0
    } else {
        lerp(&MISH_Q16, x, -16 * ONE)
    }
}

/// The logistic sigmoid in Q16.16 (table on [0, 16], symmetric, saturating to 0 and 1).
#[inline]
pub fn sigmoid_q16(x: i32) -> i32 {
    let ax = x.unsigned_abs().min(16 << 16) as i32;
    let y = lerp(&SIGMOID_Q16, ax, 0);
    if x < 0 { ONE - y } else { y }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q(x: f64) -> i32 {
        (x * 65536.0).round() as i32
    }
    fn f(v: i32) -> f64 {
        f64::from(v) / 65536.0
    }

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

    /// Measured worst error of the Mish table over [−20, 12] in steps of 1/4096.
    const MISH_TOL: f64 = 1.2e-4;
    /// Measured worst error of the sigmoid table over [−20, 20].
    const SIGMOID_TOL: f64 = 4.0e-5;

    #[test]
    fn mish_table_error_is_bounded() {
        let mut worst = 0.0f64;
        let mut x = -20.0;
        while x <= 12.0 {
            let want = x * libm::tanh(libm::log1p(libm::exp(x)));
            worst = worst.max((f(mish_q16(q(x))) - want).abs());
            x += 1.0 / 4096.0;
        }
        assert!(worst <= MISH_TOL, "mish worst error {worst}");
    }

    #[test]
    fn sigmoid_table_error_is_bounded() {
        let mut worst = 0.0f64;
        let mut x = -20.0;
        while x <= 20.0 {
            let want = 1.0 / (1.0 + libm::exp(-x));
            worst = worst.max((f(sigmoid_q16(q(x))) - want).abs());
            x += 1.0 / 4096.0;
        }
        assert!(worst <= SIGMOID_TOL, "sigmoid worst error {worst}");
    }

    #[test]
    fn extremes_do_not_overflow() {
        for x in [i32::MIN, i32::MIN + 1, -1, 0, 1, i32::MAX] {
            let _ = mish_q16(x);
            let s = sigmoid_q16(x);
            assert!((0..=ONE).contains(&s));
        }
        assert_eq!(mul_q16(i32::MIN, i32::MIN), 1i64 << 46);
    }
}
