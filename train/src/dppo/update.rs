//! The PPO update of DPPO fine-tuning: epochs of critic steps over the distinct states and
//! clipped-surrogate actor steps over (sample, denoising index) pairs, advantages
//! normalised per minibatch and discounted along the chain, the clip range ε_i, the early
//! stop on approximate KL, the entropy and BC terms, and the decoder-only scope; it
//! returns the named [`UpdateStats`]. Not the rollouts (see `trainer`).

use std::ops::Range;

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::chain::ChainRecord;
use super::config::TrainScope;
use super::step::{
    clip_eps, denoising_discount, gaussian_logprob, gaussian_logprob_grad_mu, step_deps, step_mean,
    train_std,
};
use super::terms::{entropy_column, entropy_term, step_means};
use super::trainer::Finetuner;
use crate::chunked;
use crate::diffusion::Schedule;
use crate::layers::Mat;
use crate::rl::{Rollout, explained_variance};
use crate::sdp::SdpCache;

/// What one update measured (the last epoch that ran, or the last actor epoch).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean approximate KL between the rollout policy and the updated one.
    pub approx_kl: f64,
    /// Fraction of ratios outside the clip range.
    pub clip_frac: f64,
    /// Explained variance of the critic on the returns after the update.
    pub explained_variance: f64,
    /// Mean empirical action variance ω (0 while only the critic trains).
    pub action_variance: f64,
    /// Mean clipped surrogate minus its value at the rollout policy.
    pub surrogate_gain: f64,
    /// Actor minibatch steps taken (update epochs × minibatches unless the KL target
    /// stopped the update early; 0 while only the critic trains).
    pub actor_steps: usize,
}

/// What one actor column contributes to the update's statistics.
struct ColumnStats {
    kl: f64,
    gain: f64,
    outside: f64,
}

impl Finetuner {
    /// PPO epochs over (sample, denoising index) pairs of `rollout` with advantages `adv`
    /// and returns `ret`.
    pub(super) fn update(
        &mut self,
        rollout: &Rollout<ChainRecord>,
        adv: &[f32],
        ret: &[f32],
        sched: &Schedule,
        p: f32,
        rng: &mut ChaCha8Rng,
    ) -> UpdateStats {
        let cfg = self.config.clone();
        let kf = self.net.config.k_finetune;
        let od = self.net.config.obs_dim;
        let (obs, recs) = (&rollout.obs, &rollout.records);
        let mut pairs: Vec<(usize, usize)> = (0..rollout.len())
            .flat_map(|j| (0..kf).map(move |i| (j, i)))
            .collect();
        let train_actor = self.iteration >= cfg.critic_warmup_iters;
        let a = self.net.config.chunk_len();
        // Decoder scope: the spike-rate features of every (sample, step) pair, once.
        let feats = (train_actor && cfg.scope == TrainScope::Decoder).then(|| {
            let mut f = Mat::zeros(self.net.config.hidden, pairs.len());
            for (k, mb) in pairs.chunks(cfg.minibatch.max(1)).enumerate() {
                let rs = chunked::ranges(mb.len(), chunked::chunks_for(mb.len()));
                let parts = chunked::par_ranges(&rs, |_, r| {
                    let mb = &mb[r];
                    let b = mb.len();
                    let s = Mat::from_fn(od, b, |i, c| obs[mb[c].0][i]);
                    let t: Vec<usize> = mb.iter().map(|&(_, i)| kf - 1 - i).collect();
                    let x = Mat::from_fn(a, b, |r, c| recs[mb[c].0].chain[mb[c].1][r]);
                    let (_, cache) = self.net.forward(&self.actor, &x, &t, &s, p);
                    cache.features().clone()
                });
                let start = k * cfg.minibatch.max(1);
                for (r, part) in rs.iter().zip(parts) {
                    f.columns_mut(start + r.start, r.len()).copy_from(&part);
                }
            }
            f
        });
        let feat_col = |(j, i): (usize, usize)| j * kf + i;
        let n_mb = pairs.len().div_ceil(cfg.minibatch.max(1)).max(1);
        let mut states: Vec<usize> = (0..rollout.len()).collect();
        let critic_mb = rollout.len().div_ceil(n_mb).max(1);
        let (mut kl_last, mut clip_last, mut omega_last) = (0.0f64, 0.0f64, 0.0f64);
        let mut gain_last = 0.0f64;
        let mut actor_steps = 0usize;
        let mut stop = false;
        for _ in 0..cfg.update_epochs {
            // Critic: as many steps as actor minibatches, over the distinct states.
            states.shuffle(rng);
            for mb in states.chunks(critic_mb) {
                let s = Mat::from_fn(od, mb.len(), |i, c| obs[mb[c]][i]);
                let targets: Vec<f32> = mb.iter().map(|&k| ret[k]).collect();
                let cg = self
                    .critic
                    .value_grads(&self.critic_params, &s, &targets, cfg.vf_coef);
                self.critic_opt
                    .step(&mut self.critic_params, &cg, cfg.critic_lr);
            }
            if !train_actor {
                continue;
            }
            pairs.shuffle(rng);
            let (mut kl_sum, mut clip_sum, mut count) = (0.0f64, 0.0f64, 0usize);
            let mut gain_sum = 0.0f64;
            let (mut omega_sum, mut omega_n) = (0.0f64, 0usize);
            for mb in pairs.chunks(cfg.minibatch.max(1)) {
                let count_before = count;
                let kl_before = kl_sum;
                // The minibatch's pairs in state order: the gradient is a sum over its
                // pairs, so the order only decides which chunk computes which pair, and
                // with a state's pairs side by side each chunk runs the condition MLP for
                // about a quarter as many distinct states (10,000 of 24,000 pairs, 10 per
                // state: ≈ 4 pairs per state and minibatch).
                let mut mb = mb.to_vec();
                mb.sort_unstable();
                let mb = mb.as_slice();
                let b = mb.len();
                let t: Vec<usize> = mb.iter().map(|&(_, i)| kf - 1 - i).collect();
                let x = Mat::from_fn(a, b, |r, c| recs[mb[c].0].chain[mb[c].1][r]);
                let advs: Vec<f32> = mb.iter().map(|&(j, _)| adv[j]).collect();
                let mean = advs.iter().sum::<f32>() / b as f32;
                let std = (advs.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / b as f32)
                    .sqrt()
                    .max(1e-8);
                let rs = chunked::ranges(b, chunked::chunks_for(b));
                // ε̂ of the columns in `r`: the whole actor with its cache, or the decoder
                // alone over the cached features.
                let forward = |r: &Range<usize>| -> (Mat, Option<SdpCache>, Option<Mat>) {
                    let w = r.len();
                    match &feats {
                        Some(f) => {
                            let fmb = Mat::from_fn(f.nrows(), w, |row, c| {
                                f[(row, feat_col(mb[r.start + c]))]
                            });
                            let eps = self.net.decoder().forward(&self.actor, &fmb);
                            (eps, None, Some(fmb))
                        }
                        None => {
                            let s = Mat::from_fn(od, w, |i, c| obs[mb[r.start + c].0][i]);
                            let xr = x.columns(r.start, w).into_owned();
                            let (eps, cache) =
                                self.net.forward(&self.actor, &xr, &t[r.clone()], &s, p);
                            (eps, Some(cache), None)
                        }
                    }
                };
                // The step means μ_θ of the columns in `r` and their pre-clip x0
                // predictions (kept for the gradient).
                let step = |r: &Range<usize>, eps: &Mat| -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
                    r.clone()
                        .enumerate()
                        .map(|(q, c)| {
                            let xc: Vec<f32> = (0..a).map(|i| x[(i, c)]).collect();
                            let ec: Vec<f32> = (0..a).map(|i| eps[(i, q)]).collect();
                            step_mean(sched.rows[t[c]], &xc, &ec)
                        })
                        .unzip()
                };
                // The entropy gradient needs the mean μ of every step over the whole
                // minibatch first: a forward pass without backward.
                let means = (cfg.ent_coef > 0.0).then(|| {
                    let mus: Vec<Vec<f32>> = chunked::par_ranges(&rs, |_, r| {
                        let (eps, _, _) = forward(&r);
                        step(&r, &eps).1
                    })
                    .into_iter()
                    .flatten()
                    .collect();
                    step_means(&mus, &t)
                });
                // Each chunk: forward, dL/dμ of its columns (the clipped PPO term, then the
                // entropy term), dL/dε̂, backward into its lane's gradient (the lanes run in
                // parallel, see chunked::lane_grads). Its cache is dropped before the next
                // chunk starts, so the memory of one chunk per core is reused.
                let chunk = |_: usize, r: Range<usize>, g: &mut [Mat]| {
                    let (eps, cache, fmb) = forward(&r);
                    let (pres, mus) = step(&r, &eps);
                    let mut deps = Mat::zeros(a, r.len());
                    let mut cols = Vec::with_capacity(r.len());
                    for (q, c) in r.clone().enumerate() {
                        let (j, i) = mb[c];
                        let stdv = train_std(sched.rows[t[c]][4], cfg.min_std);
                        let target = &recs[j].chain[i + 1];
                        let new = gaussian_logprob(target, &mus[q], stdv);
                        let ratio = (new - recs[j].logp[i]).exp();
                        let eps_i = clip_eps(i, kf) * cfg.clip_scale;
                        let adv_n = (advs[c] - mean) / std * denoising_discount(i, kf);
                        let clipped =
                            (ratio - 1.0).abs() > eps_i && (ratio - 1.0).signum() == adv_n.signum();
                        cols.push(ColumnStats {
                            kl: f64::from((ratio - 1.0) - (new - recs[j].logp[i])),
                            // The clipped surrogate relative to the rollout policy (0 at ratio 1).
                            gain: f64::from(
                                (ratio * adv_n).min(ratio.clamp(1.0 - eps_i, 1.0 + eps_i) * adv_n)
                                    - adv_n,
                            ),
                            outside: f64::from(u8::from((ratio - 1.0).abs() > eps_i)),
                        });
                        let mut dmu = vec![0.0f32; a];
                        // The clipped branch of the PPO min has zero gradient; otherwise
                        // L = −adv·ratio/B, dL/dlogp = −adv·ratio/B.
                        if !clipped {
                            let dl = -adv_n * ratio / b as f32;
                            let gmu = gaussian_logprob_grad_mu(target, &mus[q], stdv);
                            for (d, g) in dmu.iter_mut().zip(gmu) {
                                *d = dl * g;
                            }
                        }
                        if let Some(m) = &means {
                            entropy_column(
                                &mus[q],
                                &m[&t[c]],
                                cfg.ent_coef,
                                b,
                                Some(dmu.as_mut_slice()),
                            );
                        }
                        // dμ/dε̂ = −m0·c1 where the x0 prediction was not clipped.
                        for (row, d) in step_deps(sched.rows[t[c]], &pres[q], &dmu)
                            .into_iter()
                            .enumerate()
                        {
                            deps[(row, q)] = d;
                        }
                    }
                    match (&cache, &fmb) {
                        (Some(cache), _) => self.net.backward(&self.actor, g, cache, &deps),
                        (None, Some(f)) => {
                            let _ = self.net.decoder().backward(&self.actor, g, f, &deps);
                        }
                        _ => {}
                    }
                    (cols, mus)
                };
                let (parts, mut ag) = chunked::lane_grads(&rs, || self.actor.zeros_like(), chunk);
                // Statistics in column order.
                let mut mus = Vec::with_capacity(b);
                for (cols, m) in parts {
                    for st in cols {
                        kl_sum += st.kl;
                        gain_sum += st.gain;
                        clip_sum += st.outside;
                        count += 1;
                    }
                    mus.extend(m);
                }
                let (omega, n_omega) = entropy_term(&mus, &t, 0.0, None);
                omega_sum += omega;
                omega_n += n_omega;
                // The KL target, checked on each minibatch before its step (DPPO's
                // target_kl): the ratios above were taken at the weights of the previous
                // step, so a minibatch whose mean approximate KL is past the target ends the
                // update without moving the actor further.
                let mb_kl = (kl_sum - kl_before) / (count - count_before).max(1) as f64;
                if mb_kl > f64::from(cfg.target_kl) {
                    stop = true;
                    break;
                }
                self.bc_grads(sched, p, rng, &mut ag);
                if cfg.scope == TrainScope::Decoder {
                    let keep = [self.net.decoder().w, self.net.decoder().b];
                    for (k, g) in ag.iter_mut().enumerate() {
                        if !keep.contains(&k) {
                            g.fill(0.0);
                        }
                    }
                }
                self.actor_opt.step(&mut self.actor, &ag, cfg.actor_lr);
                actor_steps += 1;
            }
            kl_last = kl_sum / count.max(1) as f64;
            clip_last = clip_sum / count.max(1) as f64;
            omega_last = omega_sum / omega_n.max(1) as f64;
            gain_last = gain_sum / count.max(1) as f64;
            if stop {
                break;
            }
        }
        let v = self.critic.values(&self.critic_params, obs);
        UpdateStats {
            approx_kl: kl_last,
            clip_frac: clip_last,
            explained_variance: explained_variance(ret, &v),
            action_variance: omega_last,
            surrogate_gain: gain_last,
            actor_steps,
        }
    }
}
