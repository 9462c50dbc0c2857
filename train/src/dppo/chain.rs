//! Sampling the denoising chain during fine-tuning: the first K − K' steps run the frozen
//! base, the last K' the trainable copy as Gaussian policy steps with std max(σ_t, 0.1),
//! each recorded with its log-probability ([`ChainRecord`]); [`ChainPolicy`] plugs this
//! into the shared rollout loop. Not for evaluation sampling (that is `diffusion` and
//! infer-core, with the blob's own σ_t).

use rand_chacha::ChaCha8Rng;

use super::step::{gaussian_logprob, psi, train_std};
use super::trainer::Finetuner;
use crate::chunked::{self, GRAD_CHUNKS};
use crate::diffusion::{Schedule, standard_normal};
use crate::export::from_unit;
use crate::layers::Mat;
use crate::rl::RolloutPolicy;
use crate::rl::norm::min_max;

/// The fine-tuned part of one sampled chain: its K' + 1 states and the log-probabilities
/// of its K' steps.
#[derive(Debug, Clone)]
pub struct ChainRecord {
    /// States x_{K'} … x_0 of the fine-tuned steps.
    pub chain: Vec<Vec<f32>>,
    /// Log-probability of each fine-tuned step.
    pub logp: Vec<f32>,
}

/// The fine-tuning policy of one iteration as the rollout loop sees it.
pub(crate) struct ChainPolicy<'a> {
    ft: &'a Finetuner,
    sched: &'a Schedule,
    psi: f32,
}

impl<'a> ChainPolicy<'a> {
    /// The policy of `ft` with the schedule and SDLI strength of this iteration.
    pub(crate) fn new(ft: &'a Finetuner, sched: &'a Schedule, psi: f32) -> Self {
        Self { ft, sched, psi }
    }
}

impl RolloutPolicy for ChainPolicy<'_> {
    type Record = ChainRecord;

    fn observe(&mut self, obs: &[Vec<f32>]) -> Vec<Vec<f32>> {
        obs.iter().map(|o| self.ft.normalize(o)).collect()
    }

    fn act(
        &mut self,
        norm: &[Vec<f32>],
        rng: &mut ChaCha8Rng,
    ) -> (Vec<Vec<f32>>, Vec<ChainRecord>) {
        let s = Mat::from_fn(self.ft.net.config.obs_dim, norm.len(), |i, j| norm[j][i]);
        let (chains, logps) = self.ft.sample_chain(self.sched, &s, rng, self.psi);
        let actions = chains
            .iter()
            .map(|c| self.ft.to_actions(c.last().map_or(&[][..], |v| v)))
            .collect();
        let records = chains
            .into_iter()
            .zip(logps)
            .map(|(chain, logp)| ChainRecord { chain, logp })
            .collect();
        (actions, records)
    }

    fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        self.ft.normalize(obs)
    }
}

impl Finetuner {
    /// A raw observation in the pretraining normalisation.
    pub(crate) fn normalize(&self, obs: &[f32]) -> Vec<f32> {
        min_max(obs, &self.obs_range.0, &self.obs_range.1)
    }

    /// The SDLI strength of the next iteration (0 for SDPPO).
    pub(crate) fn current_psi(&self) -> f32 {
        match (self.use_sdli, self.net.config.sdli) {
            (true, Some(c)) => psi(self.iteration, c.psi_max, c.warmup_iters),
            _ => 0.0,
        }
    }

    /// Samples the chain for normalised states (obs × B): returns per column the recorded
    /// fine-tuned chain (K'+1 states) and the log-probs of its K' steps.
    pub(crate) fn sample_chain(
        &self,
        sched: &Schedule,
        s: &Mat,
        rng: &mut ChaCha8Rng,
        p: f32,
    ) -> (Vec<Vec<Vec<f32>>>, Vec<Vec<f32>>) {
        let (k, kf) = (self.net.config.k_steps, self.net.config.k_finetune);
        let (a, b) = (self.net.config.chunk_len(), s.ncols());
        let mut x = Mat::from_fn(a, b, |_, _| standard_normal(rng));
        let mut chains = vec![Vec::with_capacity(kf + 1); b];
        let mut logps = vec![Vec::with_capacity(kf); b];
        for t in (0..k).rev() {
            let fine = t < kf;
            if t + 1 == kf {
                for (j, c) in chains.iter_mut().enumerate() {
                    c.push(x.column(j).iter().copied().collect());
                }
            }
            let params = if fine { &self.actor } else { &self.base };
            // Both cores: the columns in fixed chunks (a column's ε̂ does not depend on the
            // others, which `the_update_recomputes_the_rollout_log_probs_exactly` checks).
            let rs = chunked::ranges(b, GRAD_CHUNKS);
            let parts = chunked::par_ranges(&rs, |_, r| {
                let (xr, sr) = (
                    x.columns(r.start, r.len()).into_owned(),
                    s.columns(r.start, r.len()).into_owned(),
                );
                self.net.forward(params, &xr, &vec![t; r.len()], &sr, p).0
            });
            let mut eps = Mat::zeros(a, b);
            for (r, e) in rs.iter().zip(&parts) {
                eps.columns_mut(r.start, r.len()).copy_from(e);
            }
            let [c0, c1, m0, m1, sd] = sched.rows[t];
            let std = train_std(sd, self.config.min_std);
            for j in 0..b {
                let mu: Vec<f32> = (0..a)
                    .map(|i| {
                        m0 * (c0 * x[(i, j)] - c1 * eps[(i, j)]).clamp(-1.0, 1.0) + m1 * x[(i, j)]
                    })
                    .collect();
                let next: Vec<f32> = mu
                    .iter()
                    .map(|m| m + std * standard_normal(rng).clamp(-3.0, 3.0))
                    .collect();
                if fine {
                    logps[j].push(gaussian_logprob(&next, &mu, std));
                    chains[j].push(next.clone());
                }
                for i in 0..a {
                    x[(i, j)] = next[i];
                }
            }
        }
        (chains, logps)
    }

    /// The denoised chunk in raw action units.
    pub(crate) fn to_actions(&self, x0: &[f32]) -> Vec<f32> {
        let ad = self.net.config.action_dim;
        x0.iter()
            .enumerate()
            .map(|(i, v)| from_unit(*v, self.act_range.0[i % ad], self.act_range.1[i % ad]))
            .collect()
    }
}
