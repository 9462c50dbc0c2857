//! The pieces of DPPO fine-tuning (NOTES.md, "DPPO fine-tuning"; paper Eq. 17–24) that
//! carry its numbers: the Gaussian log-probability of one denoising step with its std
//! floor and clamp, the clip schedule ε_i along the denoising chain, GAE over environment
//! chunk steps with time-limit truncation bootstrapped by V(s), the running reward scaler,
//! the SDLI warm-up ψ(n), and the critic MLP with its backward pass. Not the rollout loop.

use serde::{Deserialize, Serialize};

use crate::layers::{Linear, Mat, ParamSet, mish, mish_backward};

/// Std floor of the fine-tuned denoising steps for sampling and log-probs.
pub const MIN_STD: f32 = 0.1;
/// Clamp range of per-element log-probabilities.
pub const LOGPROB_CLAMP: (f32, f32) = (-5.0, 2.0);

/// The std of fine-tuned step `t` during training: max(σ_t, 0.1), the floor applying to
/// the last step too (it keeps the final action stochastic for exploration).
pub fn train_std(posterior_std: f32) -> f32 {
    posterior_std.max(MIN_STD)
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

/// How one environment chunk step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEnd {
    /// The episode continues.
    Running,
    /// A true terminal state (success with end-on-success): no bootstrap.
    Terminated,
    /// Cut by the time limit: bootstrap with V of the final observation.
    Truncated,
}

/// GAE over one environment's chunk steps. `values[k]` = V(s_k); `end[k]` tells how step k
/// ended; `final_values[k]` = V(final observation) for truncated steps (ignored
/// otherwise); `next_value` = V(s_{n}) after the last recorded step if it is still
/// running. Advantages never run across an episode boundary. Returns (advantages,
/// returns = advantages + values).
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    end: &[StepEnd],
    final_values: &[f32],
    next_value: f32,
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0.0; n];
    let mut last = 0.0f32;
    for k in (0..n).rev() {
        let (next_v, carry) = match end[k] {
            StepEnd::Running => (if k + 1 < n { values[k + 1] } else { next_value }, 1.0),
            StepEnd::Terminated => (0.0, 0.0),
            StepEnd::Truncated => (final_values[k], 0.0),
        };
        let delta = rewards[k] + gamma * next_v - values[k];
        last = delta + gamma * lambda * carry * last;
        adv[k] = last;
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// DPPO's running reward scaler: rewards are divided by the running std of a discounted
/// return (discount 0.99) and clipped to ±10.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    ret: Vec<f64>,
    count: f64,
    mean: f64,
    m2: f64,
    /// Discount of the running return.
    pub gamma: f64,
}

impl RewardScaler {
    /// A scaler for `n` parallel environments.
    pub fn new(n: usize) -> Self {
        Self {
            ret: vec![0.0; n],
            count: 0.0,
            mean: 0.0,
            m2: 0.0,
            gamma: 0.99,
        }
    }

    /// The number of environments.
    pub fn n_envs(&self) -> usize {
        self.ret.len()
    }

    /// Scales one reward of env `i`: its running discounted return is updated, the
    /// statistics of all returns seen so far give the std; `done` resets the return after.
    pub fn scale_one(&mut self, i: usize, reward: f32, done: bool) -> f32 {
        let Some(ret) = self.ret.get_mut(i) else {
            return reward;
        };
        *ret = *ret * self.gamma + f64::from(reward);
        self.count += 1.0;
        let d = *ret - self.mean;
        self.mean += d / self.count;
        self.m2 += d * (*ret - self.mean);
        if done {
            *ret = 0.0;
        }
        let std = (self.m2 / self.count).sqrt().max(1e-8);
        (f64::from(reward) / std).clamp(-10.0, 10.0) as f32
    }

    /// Scales one reward per env in env order; `done[i]` resets env i's running return.
    pub fn scale(&mut self, rewards: &[f32], done: &[bool]) -> Vec<f32> {
        rewards
            .iter()
            .zip(done)
            .enumerate()
            .map(|(i, (&r, &d))| self.scale_one(i, r, d))
            .collect()
    }
}

/// The critic: obs → 256 → 256 → 256 → 1 with Mish, residual connections between the
/// hidden layers (h ← h + Mish(W h + b)), as DPPO's `critic_mlp_dims [256, 256, 256]`
/// with `residual_style`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Critic {
    /// Input, hidden and output layers.
    pub layers: Vec<Linear>,
}

/// Cache of a critic forward pass.
#[derive(Debug, Clone)]
pub struct CriticCache {
    inputs: Vec<Mat>,
    pre: Vec<Mat>,
}

impl Critic {
    /// A critic for `obs_dim` inputs with hidden widths `hidden`.
    pub fn new(
        ps: &mut ParamSet,
        obs_dim: usize,
        hidden: &[usize],
        rng: &mut impl rand::Rng,
    ) -> Self {
        let mut layers = Vec::new();
        let mut fan_in = obs_dim;
        for (i, &h) in hidden.iter().enumerate() {
            layers.push(Linear::new(ps, &format!("critic.fc{i}"), fan_in, h, rng));
            fan_in = h;
        }
        layers.push(Linear::new(ps, "critic.out", fan_in, 1, rng));
        Self { layers }
    }

    /// V(s) for every column of `s` (1 × B).
    pub fn forward(&self, ps: &ParamSet, s: &Mat) -> (Mat, CriticCache) {
        let mut h = s.clone();
        let (mut inputs, mut pre) = (Vec::new(), Vec::new());
        let last = self.layers.len() - 1;
        for (i, l) in self.layers[..last].iter().enumerate() {
            let p = l.forward(ps, &h);
            let a = mish(&p);
            inputs.push(h.clone());
            pre.push(p);
            // Residual between layers of equal width (not from the input).
            h = if i > 0 && a.shape() == h.shape() {
                &h + &a
            } else {
                a
            };
        }
        inputs.push(h.clone());
        (
            self.layers[last].forward(ps, &h),
            CriticCache { inputs, pre },
        )
    }

    /// Accumulates gradients given dL/dV (1 × B).
    pub fn backward(&self, ps: &ParamSet, grads: &mut [Mat], cache: &CriticCache, dv: &Mat) {
        let last = self.layers.len() - 1;
        let mut dh = self.layers[last].backward(ps, grads, &cache.inputs[last], dv);
        for i in (0..last).rev() {
            let residual = i > 0 && cache.pre[i].shape() == cache.inputs[i].shape();
            let dp = mish_backward(&cache.pre[i], &dh);
            let dx = self.layers[i].backward(ps, grads, &cache.inputs[i], &dp);
            dh = if residual { dh + dx } else { dx };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::gradcheck::{FD_TOL, check, dot, mat};
    use rand::SeedableRng;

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
        assert!((train_std(0.01) - 0.1).abs() < 1e-9 && (train_std(0.3) - 0.3).abs() < 1e-9);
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
    fn gae_bootstraps_truncation_and_stops_at_terminals() {
        // Hand-computed with γ = 0.5, λ = 0.5 on 4 steps: running, truncated (final V = 2),
        // running, terminated.
        let r = [1.0, 0.0, 1.0, 1.0];
        let v = [0.5, 1.0, 0.0, 0.5];
        let end = [
            StepEnd::Running,
            StepEnd::Truncated,
            StepEnd::Running,
            StepEnd::Terminated,
        ];
        let fv = [0.0, 2.0, 0.0, 0.0];
        let (adv, ret) = gae(&r, &v, &end, &fv, 9.0, 0.5, 0.5);
        // δ3 = 1 − 0.5 = 0.5; A3 = 0.5.
        // δ2 = 1 + 0.5·0.5 − 0 = 1.25; A2 = 1.25 + 0.25·0.5 = 1.375.
        // δ1 = 0 + 0.5·2 − 1 = 0 (bootstrapped); A1 = 0 (no carry across the cut).
        // δ0 = 1 + 0.5·1 − 0.5 = 1; A0 = 1 + 0.25·0 = 1.
        let want = [1.0, 0.0, 1.375, 0.5];
        for (a, w) in adv.iter().zip(want) {
            assert!((a - w).abs() < 1e-6, "{adv:?}");
        }
        assert!((ret[2] - 1.375).abs() < 1e-6);
        // A running last step bootstraps with next_value.
        let (adv, _) = gae(&[0.0], &[0.0], &[StepEnd::Running], &[0.0], 4.0, 0.5, 0.5);
        assert!((adv[0] - 2.0).abs() < 1e-6);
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

    #[test]
    fn reward_scaler_divides_by_the_running_return_std() {
        let mut s = RewardScaler::new(1);
        let mut last = 0.0;
        for _ in 0..200 {
            last = s.scale(&[1.0], &[false])[0];
        }
        // The discounted return of constant 1s approaches 100 with a small spread late
        // on; the scaled reward is 1/std of the returns seen so far and stays finite.
        assert!(last.is_finite() && last > 0.0 && last <= 10.0, "{last}");
    }

    #[test]
    fn critic_backward_matches_finite_differences() {
        let mut ps = ParamSet::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let c = Critic::new(&mut ps, 5, &[6, 6, 6], &mut rng);
        let s = mat(5, 3, 1);
        let w = mat(1, 3, 2);
        let (_, cache) = c.forward(&ps, &s);
        let mut grads = ps.zeros_like();
        c.backward(&ps, &mut grads, &cache, &w);
        for idx in 0..ps.tensors.len() {
            let p0 = ps.tensors[idx].clone();
            let e = check(&p0, &grads[idx], &mut |p| {
                let mut q = ps.clone();
                q.tensors[idx] = p.clone();
                dot(&c.forward(&q, &s).0, &w)
            });
            assert!(e < FD_TOL, "{} {e}", ps.names[idx]);
        }
    }
}
