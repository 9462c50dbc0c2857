//! The Gaussian policy of PPO as the shared rollout loop sees it: observations through its
//! normaliser (a running one is updated here), one seeded draw per chunk recorded with its
//! log-probability. Not for the update (see the parent module).

use rand_chacha::ChaCha8Rng;

use super::GaussPpo;
use crate::diffusion::standard_normal;
use crate::layers::Mat;
use crate::rl::{ObsNorm, RolloutPolicy};

/// A sampled action chunk (normalised units, before clamping) and its log-probability.
pub(super) struct Step {
    pub(super) action: Vec<f32>,
    pub(super) logp: f32,
}

/// The Gaussian policy as the rollout loop sees it (updates a running normaliser).
pub(super) struct GaussPolicy<'a> {
    pub(super) ppo: &'a mut GaussPpo,
}

impl RolloutPolicy for GaussPolicy<'_> {
    type Record = Step;

    fn observe(&mut self, obs: &[Vec<f32>]) -> Vec<Vec<f32>> {
        if let ObsNorm::Running(r) = &mut self.ppo.obs_norm {
            obs.iter().for_each(|o| r.update(o));
        }
        obs.iter().map(|o| self.ppo.obs_norm.apply(o)).collect()
    }

    fn act(&mut self, norm: &[Vec<f32>], rng: &mut ChaCha8Rng) -> (Vec<Vec<f32>>, Vec<Step>) {
        let (p, n, c) = (&*self.ppo, norm.len(), self.ppo.net.chunk_len);
        let s = Mat::from_fn(p.net.obs_dim, n, |i, j| norm[j][i]);
        let (mean, log_std, _) = p.net.forward(&p.params, &s);
        let acts: Vec<Vec<f32>> = (0..n)
            .map(|j| {
                (0..c)
                    .map(|i| mean[(i, j)] + log_std[(i, j)].exp() * standard_normal(rng))
                    .collect()
            })
            .collect();
        let raw = acts.iter().map(|a| p.to_raw(a)).collect();
        let steps = acts
            .into_iter()
            .enumerate()
            .map(|(j, action)| {
                let ls: Vec<f32> = (0..c).map(|i| log_std[(i, j)]).collect();
                let mu: Vec<f32> = (0..c).map(|i| mean[(i, j)]).collect();
                let logp = logp_of(&action, &mu, &ls);
                Step { action, logp }
            })
            .collect();
        (raw, steps)
    }

    fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        self.ppo.obs_norm.apply(obs)
    }
}

/// Log-density of `a` under the diagonal Gaussian (`mean`, e^`log_std`).
pub(super) fn logp_of(a: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    let c = 0.5 * (2.0 * std::f32::consts::PI).ln();
    a.iter()
        .zip(mean)
        .zip(log_std)
        .map(|((x, m), ls)| {
            let z = (x - m) * (-ls).exp();
            -0.5 * z * z - ls - c
        })
        .sum()
}
