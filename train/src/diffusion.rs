//! DDPM for the trainer: the cosine schedule tables (computed by infer-core's `schedule`
//! module, the one owner of those formulas, and rounded to f32 exactly as a blob stores
//! them), the forward noising q(x_t | x_0), and the reverse chain with infer-core's noise
//! generator so a trainer rollout and an infer-core `act` with the same seed draw the same
//! noise. Not for the network (see `sdp`) or the training loop (see `pretrain`).

use infer_core::rng::SplitMix64;
use infer_core::schedule;

use crate::layers::{Mat, ParamSet};
use crate::sdp::Sdp;

/// Per-step tables of a K-step cosine schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// √ᾱ_t.
    pub sqrt_ab: Vec<f32>,
    /// √(1 − ᾱ_t).
    pub sqrt_1mab: Vec<f32>,
    /// Sampler rows (√(1/ᾱ), √(1/ᾱ − 1), μ-coef of x0, μ-coef of x_t, σ_t).
    pub rows: Vec<[f32; 5]>,
}

impl Schedule {
    /// The schedule of `k` steps with sampler std floor `std_floor`.
    pub fn new(k: usize, std_floor: f32) -> Self {
        let ab: Vec<f64> = (0..k).map(|t| schedule::alpha_bar(t, k)).collect();
        Self {
            sqrt_ab: ab.iter().map(|a| a.sqrt() as f32).collect(),
            sqrt_1mab: ab.iter().map(|a| (1.0 - a).sqrt() as f32).collect(),
            rows: (0..k)
                .map(|t| schedule::sampler_row(t, k, f64::from(std_floor)).map(|v| v as f32))
                .collect(),
        }
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether the schedule has no steps.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// x_t = √ᾱ_t x0 + √(1 − ᾱ_t) ε, column by column with per-column steps `t`.
    pub fn q_sample(&self, x0: &Mat, t: &[usize], eps: &Mat) -> Mat {
        Mat::from_fn(x0.nrows(), x0.ncols(), |i, j| {
            self.sqrt_ab[t[j]] * x0[(i, j)] + self.sqrt_1mab[t[j]] * eps[(i, j)]
        })
    }
}

/// Whether the reverse chain adds noise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Noise {
    /// DDPM noise with the table's σ_t (none at t = 0).
    Ddpm,
    /// Posterior means only.
    MeanPath,
}

/// Runs the whole reverse chain for states `s` (normalised, obs × B), column j seeded by
/// `seeds[j]` as infer-core seeds `act`; returns normalised chunks clipped to [−1, 1].
pub fn sample(
    net: &Sdp,
    ps: &ParamSet,
    sched: &Schedule,
    s: &Mat,
    seeds: &[u64],
    noise: Noise,
    psi: f32,
) -> Mat {
    sample_with(net, ps, None, sched, s, seeds, noise, psi)
}

/// [`sample`] for a fine-tuned policy: `finetuned` (if given) runs the last K' steps.
pub fn sample_with(
    net: &Sdp,
    ps: &ParamSet,
    finetuned: Option<&ParamSet>,
    sched: &Schedule,
    s: &Mat,
    seeds: &[u64],
    noise: Noise,
    psi: f32,
) -> Mat {
    let a = net.config.chunk_len();
    let b = s.ncols();
    let mut rngs: Vec<SplitMix64> = seeds.iter().map(|&sd| SplitMix64::new(sd)).collect();
    let mut x = Mat::zeros(a, b);
    for (j, rng) in rngs.iter_mut().enumerate() {
        for i in 0..a {
            x[(i, j)] = rng.gaussian_q16() as f32 / 65536.0;
        }
    }
    for t in (0..sched.len()).rev() {
        let steps = vec![t; b];
        let params = match finetuned {
            Some(f) if t < net.config.k_finetune => f,
            _ => ps,
        };
        let (eps, _) = net.forward(params, &x, &steps, s, psi);
        let [c0, c1, m0, m1, sd] = sched.rows[t];
        for (j, rng) in rngs.iter_mut().enumerate() {
            for i in 0..a {
                let xt = x[(i, j)];
                let x0 = (c0 * xt - c1 * eps[(i, j)]).clamp(-1.0, 1.0);
                let mut v = m0 * x0 + m1 * xt;
                if noise == Noise::Ddpm && t > 0 {
                    v += sd * (rng.gaussian_q16() as f32 / 65536.0);
                }
                x[(i, j)] = v;
            }
        }
    }
    x.map(|v| v.clamp(-1.0, 1.0))
}

/// A standard normal sample (Box–Muller) from the trainer's seeded stream; used for the
/// training noise ε and the fine-tuning rollouts (infer-core's integer sampler has its own).
pub fn standard_normal(rng: &mut impl rand::Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}
