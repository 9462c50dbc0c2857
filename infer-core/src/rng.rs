//! The sampler's random numbers: SplitMix64 (integer-only, identical bits on every
//! platform) and standard-normal noise from a piecewise-linear inverse CDF with 256
//! segments, clipped to ±3 as DDPM sampling here requires. Both numeric paths draw the
//! same integers, so a seed means the same noise to the f32 and the fixed path.

use crate::gauss_table::{QUANTILES_Q16, SEGMENTS};

/// SplitMix64 (Steele, Lea and Flood, 2014): a 64-bit state advanced by a constant and
/// mixed by two multiply-xorshift rounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator started from `seed`.
    pub const fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A standard-normal sample in Q16.16, clipped to [−3, 3]: the top 8 bits pick one of
    /// 256 equal-probability segments, the next 16 interpolate inside it.
    pub fn gaussian_q16(&mut self) -> i32 {
        let u = self.next_u64() >> 40; // 24 bits
        let seg = (u >> 16) as usize % SEGMENTS;
        let frac = (u & 0xFFFF) as i64;
        let (a, b) = match (QUANTILES_Q16.get(seg), QUANTILES_Q16.get(seg + 1)) {
            (Some(&a), Some(&b)) => (i64::from(a), i64::from(b)),
            _ => (0, 0),
        };
        (a + (((b - a) * frac) >> 16)) as i32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_values_of_splitmix64() {
        // First outputs for seed 1234567, as published with the algorithm's reference code.
        let mut r = SplitMix64::new(1_234_567);
        assert_eq!(r.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(r.next_u64(), 3_203_168_211_198_807_973);
    }

    #[test]
    fn quantile_table_matches_erf() {
        for (j, &q) in QUANTILES_Q16.iter().enumerate().skip(1).take(SEGMENTS - 1) {
            let x = f64::from(q) / 65536.0;
            let cdf = 0.5 * (1.0 + libm::erf(x / core::f64::consts::SQRT_2));
            let want = j as f64 / SEGMENTS as f64;
            // One Q16 step of x moves the CDF by at most φ(0)/65536 ≈ 6.1e-6.
            assert!(
                (cdf - want).abs() < 7e-6,
                "entry {j}: Φ({x}) = {cdf}, want {want}"
            );
        }
    }

    #[test]
    fn gaussian_moments() {
        let mut r = SplitMix64::new(7);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let z = f64::from(r.gaussian_q16()) / 65536.0;
            assert!((-3.0..=3.0).contains(&z));
            s1 += z;
            s2 += z * z;
        }
        let mean = s1 / n as f64;
        let var = s2 / n as f64 - mean * mean;
        // A standard normal clipped (not truncated) at ±3 has variance
        // 1 − 2(3φ(3) + (1 − Φ(3))) + 9·2(1 − Φ(3)) ≈ 0.9950; 200k samples give σ ≈ 0.003.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 0.995).abs() < 0.01, "variance {var}");
    }
}
