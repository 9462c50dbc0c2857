//! The numbers of one fine-tuned denoising step as a Gaussian policy step (docs/METHOD.md §3;
//! paper Eq. 17–24): its std floor, its clamped log-probability and the
//! gradient of that, the clip schedule ε_i and the advantage discount along the denoising
//! chain, and the SDLI warm-up ψ(n). Not the rollout loop or the update (see the sibling
//! modules).

/// Default std floor of the fine-tuned denoising steps for sampling and log-probs (DPPO's
/// `min_sampling_denoising_std`); [`FinetuneConfig::min_std`](super::FinetuneConfig::min_std)
/// sets a run's own.
pub const MIN_STD: f32 = 0.1;
/// Clamp range of per-element log-probabilities.
pub const LOGPROB_CLAMP: (f32, f32) = (-5.0, 2.0);

/// The std of fine-tuned step `t` during training: max(σ_t, `floor`), the floor applying
/// to the last step too (it keeps the final action stochastic for exploration).
pub fn train_std(posterior_std: f32, floor: f32) -> f32 {
    posterior_std.max(floor)
}

/// Mean over the chunk of the clamped per-element Gaussian log-density of `x` under
/// N(`mu`, `std`²): log N = −(x − μ)²/(2σ²) − ln σ − ½ ln 2π.
pub fn gaussian_logprob(x: &[f32], mu: &[f32], std: f32) -> f32 {
    let (lo, hi) = LOGPROB_CLAMP;
    let c = -std.ln() - 0.5 * (2.0 * std::f32::consts::PI).ln();
    let n = x.len().max(1) as f32;
    x.iter()
        .zip(mu)
        .map(|(x, m)| (-(x - m) * (x - m) / (2.0 * std * std) + c).clamp(lo, hi))
        .sum::<f32>()
        / n
}

/// d(mean log-prob)/dμ per element (zero where the clamp is active).
pub fn gaussian_logprob_grad_mu(x: &[f32], mu: &[f32], std: f32) -> Vec<f32> {
    let (lo, hi) = LOGPROB_CLAMP;
    let c = -std.ln() - 0.5 * (2.0 * std::f32::consts::PI).ln();
    let n = x.len().max(1) as f32;
    x.iter()
        .zip(mu)
        .map(|(x, m)| {
            let l = -(x - m) * (x - m) / (2.0 * std * std) + c;
            if l <= lo || l >= hi {
                0.0
            } else {
                (x - m) / (std * std) / n
            }
        })
        .collect()
}

/// The step mean of one column at a fine-tuned step with schedule row `row`
/// ([c0, c1, m0, m1, σ]): the pre-clip x0 prediction c0·x − c1·ε̂ and the DDPM posterior
/// mean μ = m0·clip(x0, ±1) + m1·x. Returns (x0 before the clip, μ).
pub fn step_mean(row: [f32; 5], x: &[f32], eps: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let [c0, c1, m0, m1, _] = row;
    let pre: Vec<f32> = x.iter().zip(eps).map(|(x, e)| c0 * x - c1 * e).collect();
    let mu = pre
        .iter()
        .zip(x)
        .map(|(p, x)| m0 * p.clamp(-1.0, 1.0) + m1 * x)
        .collect();
    (pre, mu)
}

/// dL/dε̂ of one column from dL/dμ: dμ/dε̂ = −m0·c1 where the x0 prediction `pre` was
/// inside the clip, 0 where it was clipped.
pub fn step_deps(row: [f32; 5], pre: &[f32], dmu: &[f32]) -> Vec<f32> {
    let [_, c1, m0, _, _] = row;
    pre.iter()
        .zip(dmu)
        .map(|(p, d)| if p.abs() < 1.0 { d * (-m0 * c1) } else { 0.0 })
        .collect()
}

/// PPO clip range of fine-tuned denoising index `i` (0 = first fine-tuned step) of `k`:
/// ε_i = 0.001 + 0.009·(e^{3i/(k−1)} − 1)/(e³ − 1).
pub fn clip_eps(i: usize, k: usize) -> f32 {
    if k <= 1 {
        return 0.01;
    }
    let x = 3.0 * i as f32 / (k - 1) as f32;
    0.001 + 0.009 * (x.exp() - 1.0) / (3.0f32.exp() - 1.0)
}

/// Weight of the advantage at denoising index `i` of `k`: γ_den^(k − i − 1), γ_den = 0.99.
pub fn denoising_discount(i: usize, k: usize) -> f32 {
    0.99f32.powi((k - i - 1) as i32)
}

/// SDLI strength after `n` PPO iterations: ψ_max·min(1, n/N_w) (N_w counts iterations).
pub fn psi(n: u32, psi_max: f32, warmup_iters: u32) -> f32 {
    if warmup_iters == 0 {
        psi_max
    } else {
        psi_max * (n as f32 / warmup_iters as f32).min(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logprob_matches_the_closed_form_and_its_gradient() {
        let (x, mu, s) = ([0.3f32, -0.1, 0.05], [0.25f32, 0.0, 0.1], 0.2f32);
        let want: f64 = x
            .iter()
            .zip(&mu)
            .map(|(x, m)| {
                let d = f64::from(x - m);
                -d * d / (2.0 * 0.04) - 0.2f64.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
            })
            .sum::<f64>()
            / 3.0;
        assert!((f64::from(gaussian_logprob(&x, &mu, s)) - want).abs() < 1e-5);
        // Far outside the clamp the log-prob is −5 per element and its gradient zero.
        assert!((gaussian_logprob(&[5.0], &[0.0], 0.1) + 5.0).abs() < 1e-6);
        assert_eq!(gaussian_logprob_grad_mu(&[5.0], &[0.0], 0.1), vec![0.0]);
        let g = gaussian_logprob_grad_mu(&x, &mu, s);
        for i in 0..3 {
            let h = 1e-3;
            let mut up = mu;
            up[i] += h;
            let mut dn = mu;
            dn[i] -= h;
            let num = (gaussian_logprob(&x, &up, s) - gaussian_logprob(&x, &dn, s)) / (2.0 * h);
            assert!(
                (num - g[i]).abs() < 1e-2 * g[i].abs().max(0.1),
                "{num} vs {}",
                g[i]
            );
        }
        assert!((train_std(0.01, MIN_STD) - 0.1).abs() < 1e-9);
        assert!((train_std(0.3, MIN_STD) - 0.3).abs() < 1e-9);
        assert!((train_std(0.01, 0.03) - 0.03).abs() < 1e-9);
    }

    #[test]
    fn clip_schedule_at_the_issue_points() {
        assert!((clip_eps(0, 10) - 0.001).abs() < 1e-7);
        assert!(
            (clip_eps(4, 10) - 0.00232).abs() < 1e-5,
            "{}",
            clip_eps(4, 10)
        );
        assert!((clip_eps(9, 10) - 0.01).abs() < 1e-7);
        assert!((denoising_discount(9, 10) - 1.0).abs() < 1e-9);
        assert!((denoising_discount(0, 10) - 0.99f32.powi(9)).abs() < 1e-7);
    }

    #[test]
    fn psi_warms_up_linearly_in_iterations() {
        assert!(psi(0, 0.2, 10).abs() < 1e-9);
        assert!((psi(5, 0.2, 10) - 0.1).abs() < 1e-7);
        assert!((psi(50, 0.2, 10) - 0.2).abs() < 1e-7);
    }

    #[test]
    fn sdli_gate_on_hand_computed_inputs() {
        // s = [0, 1]: s̄ = [0, 1/(1+η)], δ = [3, ≈1]; at τ = 1 the gates are
        // (1 − ψ) + ψ·σ((1 − 3)/κ) and (1 − ψ) + ψ·σ(0).
        let cfg = crate::sdp::SdliConfig {
            eta: 1e-6,
            ..Default::default()
        };
        let mut out = [0.0f32; 2];
        crate::sdp::sdli_gate(&cfg, 0.2, &[0.0, 1.0], 1.0, &mut out);
        assert!(out[0].abs() < 1e-9, "zero state stays zero");
        let sig0 = 0.5f32;
        assert!((out[1] - (0.8 + 0.2 * sig0)).abs() < 1e-5, "{out:?}");
        let mut out2 = [0.0f32; 2];
        crate::sdp::sdli_gate(&cfg, 0.2, &[2.0, 1.0], 1.0, &mut out2);
        let sig = 1.0 / (1.0 + (2.0f32 / 0.9).exp());
        assert!((out2[1] - (0.8 + 0.2 * sig)).abs() < 1e-5, "{out2:?}");
    }
}
