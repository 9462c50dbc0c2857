//! The two extra loss terms of the DPPO update (paper Eq. 23–24): the behaviour-cloning
//! ε-MSE on demonstration windows and the entropy bonus over the step means, each adding
//! its gradient to the update's. Not the PPO surrogate itself (see `update`).

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::trainer::Finetuner;
use crate::chunked::{chunked_grads, chunks_for};
use crate::diffusion::{Schedule, standard_normal};
use crate::layers::Mat;

impl Finetuner {
    /// Adds c_b times the gradient of the ε-MSE on a random demonstration minibatch.
    pub(super) fn bc_grads(
        &self,
        sched: &Schedule,
        p: f32,
        rng: &mut ChaCha8Rng,
        grads: &mut [Mat],
    ) {
        let (Some(w), c) = (&self.bc_data, self.config.bc_coef) else {
            return;
        };
        if c <= 0.0 || w.is_empty() {
            return;
        }
        let b = self.config.bc_batch.max(1);
        let idx: Vec<usize> = (0..b).map(|_| rng.random_range(0..w.len())).collect();
        let x0 = Mat::from_fn(w.actions.nrows(), b, |i, j| w.actions[(i, idx[j])]);
        let s = Mat::from_fn(w.obs.nrows(), b, |i, j| w.obs[(i, idx[j])]);
        let t: Vec<usize> = (0..b)
            .map(|_| rng.random_range(0..self.net.config.k_steps))
            .collect();
        let eps = Mat::from_fn(x0.nrows(), b, |_, _| standard_normal(rng));
        let xt = sched.q_sample(&x0, &t, &eps);
        // Fixed gradient chunks on both cores, each weighted by its share of the batch.
        let (_, g) = chunked_grads(
            b,
            chunks_for(b),
            || self.actor.zeros_like(),
            |r, g| {
                let (a, w) = (r.start, r.len());
                let (pred, cache) = self.net.forward(
                    &self.actor,
                    &xt.columns(a, w).into_owned(),
                    &t[r],
                    &s.columns(a, w).into_owned(),
                    p,
                );
                let (_, d) = crate::layers::mse(&pred, &eps.columns(a, w).into_owned());
                self.net
                    .backward(&self.actor, g, &cache, &(d * (c * w as f32 / b as f32)));
            },
        );
        for (acc, gi) in grads.iter_mut().zip(g) {
            *acc += gi;
        }
    }
}

/// The entropy term of paper Eq. 24 on one minibatch: ω_c = (1/A)·Σ_r (μ_rc − μ̄_r,g)² where
/// g groups the columns of the same denoising step `t` (their empirical action variance),
/// and L = −(c_e/B)·Σ_c ω_c. Adds dL/dμ to `dmu` (when given and `coef` > 0) and returns
/// (Σ_c ω_c, columns). The group mean's own derivative sums to zero over the group, so it
/// drops out.
pub(super) fn entropy_term(
    mus: &[Vec<f32>],
    t: &[usize],
    coef: f32,
    mut dmu: Option<&mut [Vec<f32>]>,
) -> (f64, usize) {
    let b = mus.len();
    if b == 0 || mus.first().is_none_or(Vec::is_empty) {
        return (0.0, 0);
    }
    let means = step_means(mus, t);
    let mut total = 0.0f64;
    for (c, (mu, k)) in mus.iter().zip(t).enumerate() {
        let d = dmu
            .as_deref_mut()
            .and_then(|d| d.get_mut(c))
            .map(Vec::as_mut_slice);
        total += f64::from(entropy_column(mu, &means[k], coef, b, d));
    }
    (total, b)
}

/// The mean step μ̄ of every denoising step `t` among the columns `mus` (summed in column
/// order).
pub(super) fn step_means(
    mus: &[Vec<f32>],
    t: &[usize],
) -> std::collections::BTreeMap<usize, Vec<f32>> {
    let a = mus.first().map_or(0, Vec::len);
    let mut groups: std::collections::BTreeMap<usize, (Vec<f32>, usize)> = Default::default();
    for (mu, &k) in mus.iter().zip(t) {
        let g = groups.entry(k).or_insert_with(|| (vec![0.0; a], 0));
        for (s, v) in g.0.iter_mut().zip(mu) {
            *s += v;
        }
        g.1 += 1;
    }
    groups
        .into_iter()
        .map(|(k, (mut sum, n))| {
            sum.iter_mut().for_each(|s| *s /= n as f32);
            (k, sum)
        })
        .collect()
}

/// ω_c of one column given its step's mean, adding the entropy term's dL/dμ (minibatch of
/// `b` columns) to `dmu` when given and `coef` > 0.
pub(super) fn entropy_column(
    mu: &[f32],
    mean: &[f32],
    coef: f32,
    b: usize,
    mut dmu: Option<&mut [f32]>,
) -> f32 {
    let a = mu.len();
    let mut w = 0.0f32;
    for r in 0..a {
        let d = mu[r] - mean[r];
        w += d * d / a as f32;
        if let Some(g) = dmu.as_deref_mut().filter(|_| coef > 0.0) {
            g[r] -= coef * 2.0 * d / (a as f32 * b as f32);
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropy_term_gradient_matches_finite_differences() {
        // L(μ) = −(c/B)·Σ_c ω_c with groups by denoising step; check dL/dμ numerically.
        let t = vec![0, 1, 0, 1, 0];
        let mus: Vec<Vec<f32>> = (0..5)
            .map(|c| (0..3).map(|r| ((c * 3 + r) as f32 * 0.7).sin()).collect())
            .collect();
        let coef = 0.3;
        let loss = |m: &[Vec<f32>]| {
            let mut d = vec![vec![0.0; 3]; 5];
            let (w, n) = entropy_term(m, &t, coef, Some(d.as_mut_slice()));
            -f64::from(coef) * w / n as f64
        };
        let mut grad = vec![vec![0.0f32; 3]; 5];
        let (w, n) = entropy_term(&mus, &t, coef, Some(grad.as_mut_slice()));
        assert_eq!(n, 5);
        assert!(w > 0.0);
        for c in 0..5 {
            for r in 0..3 {
                let h = 1e-3f32;
                let (mut up, mut dn) = (mus.clone(), mus.clone());
                up[c][r] += h;
                dn[c][r] -= h;
                let fd = (loss(&up) - loss(&dn)) / (2.0 * f64::from(h));
                assert!(
                    (fd - f64::from(grad[c][r])).abs() < 1e-4,
                    "({c}, {r}): fd {fd} vs {}",
                    grad[c][r]
                );
            }
        }
        // Identical means within a group: no variance, no gradient.
        let same = vec![vec![0.5f32; 3]; 5];
        let mut g = vec![vec![0.0f32; 3]; 5];
        assert!(
            entropy_term(&same, &t, coef, Some(g.as_mut_slice()))
                .0
                .abs()
                < 1e-12
        );
        assert!(g.iter().flatten().all(|v| v.abs() < 1e-12));
    }
}
