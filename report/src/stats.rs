//! Significance of a success-rate difference: the one-sided two-proportion z-test with
//! pooled variance, the test the project's claims of improvement use (CONTRIBUTING: a
//! claimed improvement comes with its interval and this test).
//!
//! What it is for: the p-value of "the new policy succeeds more often than the base one"
//! from two (successes, episodes) counts. What it is not for: intervals of one rate (that
//! is `train::eval::wilson95`) or several comparisons at once (no correction is applied).

/// Outcome of [`one_sided_two_proportion`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZTest {
    /// (p̂_new − p̂_base) / standard error under the pooled null.
    pub z: f64,
    /// P(Z ≥ z) for a standard normal Z: small when the new rate is credibly higher.
    pub p: f64,
}

/// One-sided two-proportion z-test of H1: rate(new) > rate(base), with the variance pooled
/// under H0. `None` when it is undefined: an empty sample, more successes than episodes,
/// or a pooled rate of exactly 0 or 1 (both samples all failures or all successes, so the
/// difference is 0 and there is no variation to test against).
pub fn one_sided_two_proportion(k_base: u64, n_base: u64, k_new: u64, n_new: u64) -> Option<ZTest> {
    if n_base == 0 || n_new == 0 || k_base > n_base || k_new > n_new {
        return None;
    }
    let (kb, nb, kn, nn) = (k_base as f64, n_base as f64, k_new as f64, n_new as f64);
    let pooled = (kb + kn) / (nb + nn);
    let var = pooled * (1.0 - pooled) * (1.0 / nb + 1.0 / nn);
    if var <= 0.0 {
        return None;
    }
    let z = (kn / nn - kb / nb) / var.sqrt();
    Some(ZTest {
        z,
        p: 0.5 * libm::erfc(z / std::f64::consts::SQRT_2),
    })
}

/// Successes of an evaluation from its rate and episode count (the eval JSON stores the
/// rate; the count is an integer, so rounding recovers it exactly).
pub fn successes(rate: f64, episodes: u64) -> u64 {
    (rate * episodes as f64).round().clamp(0.0, episodes as f64) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn reference_values() {
        // Reference values from Python's math.erfc with the same formula.
        let cases = [
            (
                (49, 100, 61, 100),
                1.705_605_730_844_883_3,
                0.044_040_755_831_095_18,
            ),
            (
                (100, 100, 98, 100),
                -1.421_338_109_037_403_3,
                0.922_390_755_157_658,
            ),
            (
                (118, 200, 70, 100),
                1.856_865_188_501_167_6,
                0.031_665_168_180_247_15,
            ),
            (
                (140, 200, 160, 200),
                2.309_401_076_758_505,
                0.010_460_667_668_896_962,
            ),
        ];
        for ((kb, nb, kn, nn), z, p) in cases {
            let t = one_sided_two_proportion(kb, nb, kn, nn).expect("defined");
            assert!(
                close(t.z, z) && close(t.p, p),
                "{kb}/{nb} vs {kn}/{nn}: {t:?}"
            );
        }
    }

    #[test]
    fn undefined_cases_are_none_and_symmetry_holds() {
        assert_eq!(one_sided_two_proportion(100, 100, 100, 100), None);
        assert_eq!(one_sided_two_proportion(0, 50, 0, 80), None);
        assert_eq!(one_sided_two_proportion(1, 0, 1, 10), None);
        assert_eq!(one_sided_two_proportion(11, 10, 1, 10), None);
        let a = one_sided_two_proportion(40, 100, 55, 100).expect("defined");
        let b = one_sided_two_proportion(55, 100, 40, 100).expect("defined");
        assert!(close(a.z, -b.z) && close(a.p + b.p, 1.0), "{a:?} {b:?}");
    }

    #[test]
    fn successes_round_trip_the_rate() {
        for n in [1_u64, 50, 100, 200, 300] {
            for k in 0..=n {
                assert_eq!(successes(k as f64 / n as f64, n), k);
            }
        }
    }
}
