//! The diffusion schedule and time-embedding tables a blob carries, computed in f64 by the
//! writer (and by trainers that must agree with it): the cosine β schedule of DDPM as DPPO
//! implements it, the sampler's per-step coefficients, and the sinusoidal embedding of the
//! step index. Not for sampling itself (see `sampler`), which only reads the tables.

use crate::format::SCHED_COLS;

/// The offset s of the cosine schedule.
pub const COSINE_S: f64 = 0.008;

/// ᾱ(i) of the continuous cosine schedule at i/K, normalised so ᾱ(0) = 1.
fn cosine_alpha_bar(i: usize, k: usize) -> f64 {
    let f = |x: f64| {
        let c = libm::cos((x + COSINE_S) / (1.0 + COSINE_S) * core::f64::consts::FRAC_PI_2);
        c * c
    };
    f(i as f64 / k as f64) / f(0.0)
}

/// β_t of step `t` (0-based) for `k` steps: 1 − ᾱ(t+1)/ᾱ(t), clipped to [0, 0.999].
pub fn beta(t: usize, k: usize) -> f64 {
    (1.0 - cosine_alpha_bar(t + 1, k) / cosine_alpha_bar(t, k)).clamp(0.0, 0.999)
}

/// ᾱ_t = Π_{j ≤ t} (1 − β_j), the cumulative product the sampler uses (with clipped β).
pub fn alpha_bar(t: usize, k: usize) -> f64 {
    (0..=t).fold(1.0, |acc, j| acc * (1.0 - beta(j, k)))
}

/// The sampler row of step `t`: (√(1/ᾱ_t), √(1/ᾱ_t − 1), μ-coefficient of x0, μ-coefficient
/// of x_t, noise std). The std is max(√β̃_t, `std_floor`) with β̃_t the posterior variance
/// β_t(1 − ᾱ_{t−1})/(1 − ᾱ_t), and exactly 0 at t = 0 (no noise after the last step).
pub fn sampler_row(t: usize, k: usize, std_floor: f64) -> [f64; SCHED_COLS] {
    let ab = alpha_bar(t, k);
    let ab_prev = if t == 0 { 1.0 } else { alpha_bar(t - 1, k) };
    let b = beta(t, k);
    let a = 1.0 - b;
    let c0 = libm::sqrt(1.0 / ab);
    let c1 = libm::sqrt(1.0 / ab - 1.0);
    let m0 = b * libm::sqrt(ab_prev) / (1.0 - ab);
    let m1 = (1.0 - ab_prev) * libm::sqrt(a) / (1.0 - ab);
    let var = b * (1.0 - ab_prev) / (1.0 - ab);
    let std = if t == 0 {
        0.0
    } else {
        libm::sqrt(var.max(1e-20)).max(std_floor)
    };
    [c0, c1, m0, m1, std]
}

/// Entry `j` of the sinusoidal embedding of step `t` with `dim` entries (DPPO's
/// `SinusoidalPosEmb`): the first half sin(t·f_j), the second half cos(t·f_j), with
/// f_j = exp(−j · ln(10000)/(dim/2 − 1)).
pub fn time_embedding(t: usize, dim: usize, j: usize) -> f64 {
    let half = dim / 2;
    let scale = libm::log(10000.0) / (half as f64 - 1.0).max(1.0);
    let freq = |i: usize| libm::exp(-(i as f64) * scale);
    if j < half {
        libm::sin(t as f64 * freq(j))
    } else {
        libm::cos(t as f64 * freq(j - half))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn betas_match_the_reference_table_for_k20() {
        // docs/METHOD.md §2 and DPPO's cosine schedule: β_0..19 for K = 20, printed to 4-5 decimals.
        let reference = [
            0.00799, 0.02007, 0.03225, 0.04468, 0.05752, 0.07096, 0.08521, 0.10055, 0.1173,
            0.13592, 0.157, 0.18136, 0.21021, 0.24537, 0.28973, 0.34814, 0.42943, 0.55102, 0.74848,
            0.999,
        ];
        for (t, want) in reference.iter().enumerate() {
            let got = beta(t, 20);
            assert!(
                (got - want).abs() <= 5.1e-5,
                "beta[{t}] = {got}, want {want}"
            );
        }
    }

    #[test]
    fn last_step_has_no_noise_and_first_mu_is_x0() {
        let row = sampler_row(0, 20, 1e-3);
        assert_eq!(row[4].to_bits(), 0.0f64.to_bits());
        assert!(
            (row[2] - 1.0).abs() < 1e-12 && row[3].abs() < 1e-12,
            "{row:?}"
        );
    }

    #[test]
    fn embedding_is_sin_then_cos() {
        assert_eq!(time_embedding(0, 32, 3).to_bits(), 0.0f64.to_bits());
        assert_eq!(time_embedding(0, 32, 16).to_bits(), 1.0f64.to_bits());
        assert!((time_embedding(5, 32, 0) - libm::sin(5.0)).abs() < 1e-12);
    }
}
