//! The gradient probe: does the gradient the update follows predict what a step along it
//! does to the objective, on the rollouts it came from and on fresh ones? Two rollouts of
//! the current policy (A and B, seeds apart from the training's), their advantages from
//! the state's critic, the policy-gradient objective J(θ) = mean over (sample, fine-tuned
//! step) pairs of Â·π_θ/π_θ₀ and its gradient on each rollout; then, per parameter group
//! (the decoder, the spiking body with everything before it, all), steps of a few sizes
//! along A's gradient, each evaluated with the real (spiking) forward on A and on B.
//!
//! Where the gradient is exact (the decoder reads spike rates linearly) the measured gain
//! on A approaches the first-order prediction η·‖g_A‖ as η → 0. Behind the spikes the
//! forward is piecewise constant in the weights and the gradient is the surrogate's, so
//! the ratio of measured to predicted gain says how much of the surrogate's promise a real
//! step keeps, and B (which the gradient never saw) says how much of that carries over to
//! other rollouts. Not an update: the state is not changed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::chain::{ChainPolicy, ChainRecord};
use super::step::{
    denoising_discount, gaussian_logprob, gaussian_logprob_grad_mu, step_deps, step_mean, train_std,
};
use super::trainer::Finetuner;
use crate::chunked;
use crate::diffusion::Schedule;
use crate::layers::{Mat, ParamSet, dot_f64};
use crate::rl::{EpisodeTracker, RlEnv, Rollout, collect};
use crate::{Error, Result};

/// What to probe.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeConfig {
    /// Seed of the two rollouts (A from it, B from a derived one; keep it apart from the
    /// training seeds).
    pub seed: u64,
    /// Step sizes relative to the norm of each group's weights (η = ρ·‖θ_G‖).
    pub rel_steps: Vec<f64>,
    /// Pairs per forward batch (memory, not results: every pair is a column of its own).
    pub batch: usize,
    /// Independent rollouts whose gradients are compared (at least 2; A and B are the
    /// first two, the steps are measured on them). With more, the spread of
    /// [`ProbeGroup::spread`] gets a standard error.
    pub rollouts: usize,
    /// Discount and GAE λ of the advantages, when not the state's own (to compare
    /// advantage estimators on the same policy and critic).
    pub gamma: Option<f32>,
    /// See `gamma`.
    pub lambda: Option<f32>,
    /// A second GAE λ to hold the first against: each rollout's gradient is computed with
    /// both, and g_i(λ)·g_j(λ₂) over i ≠ j estimates s_λ·s_λ₂ without bias — whether the
    /// two estimators' expected directions agree ([`ProbeGroup::cross`]).
    pub cross_lambda: Option<f32>,
}

impl Default for ProbeConfig {
    fn default() -> Self {
        Self {
            seed: 0x9E0B,
            rel_steps: vec![1e-4, 3e-4, 1e-3, 3e-3, 1e-2],
            batch: 10_000,
            rollouts: 2,
            gamma: None,
            lambda: None,
            cross_lambda: None,
        }
    }
}

/// One step size of one group.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProbePoint {
    /// ρ, the step relative to ‖θ_G‖.
    pub rel_step: f64,
    /// η, the step length in weight space.
    pub step: f64,
    /// J_A(θ + η·u) − J_A(θ), u = g_A,G / ‖g_A,G‖.
    pub gain_a: f64,
    /// J_A(θ − η·u) − J_A(θ) (the step against the gradient).
    pub gain_a_back: f64,
    /// The first-order prediction of `gain_a`, η·‖g_A,G‖.
    pub predicted_a: f64,
    /// (gain_a − gain_a_back) / (2·predicted_a): the central difference over the
    /// gradient's promise (1 where the gradient is exact and η small).
    pub fd_ratio_a: f64,
    /// J_B(θ + η·u) − J_B(θ).
    pub gain_b: f64,
    /// J_B(θ − η·u) − J_B(θ).
    pub gain_b_back: f64,
    /// η·(g_B · u), what B's own gradient predicts for the same step.
    pub predicted_b: f64,
    /// Approximate KL from the rollout policy after the forward step, on A.
    pub kl_a: f64,
    /// Fraction of A's pairs whose log-probability changed at all with the forward step
    /// (behind the spikes: the pairs where at least one spike flipped).
    pub changed_a: f64,
}

/// One parameter group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeGroup {
    /// "decoder", "body" (every actor tensor but the decoder's) or "all".
    pub name: String,
    /// Scalar weights in the group.
    pub params: usize,
    /// ‖θ_G‖.
    pub weight_norm: f64,
    /// ‖g_A,G‖ and ‖g_B,G‖.
    pub grad_norm_a: f64,
    /// See `grad_norm_a`.
    pub grad_norm_b: f64,
    /// cos(g_A,G, g_B,G): how far the two rollouts agree on the direction.
    pub cosine_ab: f64,
    /// Signal and noise of the gradient over all rollouts.
    pub spread: GradientSpread,
    /// With [`ProbeConfig::cross_lambda`]: the other estimator's spread and the agreement
    /// of the two expected gradients.
    pub cross: Option<CrossSpread>,
    /// The step sizes, smallest first.
    pub points: Vec<ProbePoint>,
}

/// Two advantage estimators on the same rollouts: s_λ·s_λ₂ from the cross products of
/// different rollouts (unbiased, as their noises are independent).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CrossSpread {
    /// The second λ.
    pub lambda: f32,
    /// The spread of the gradients with the second λ.
    pub spread: GradientSpread,
    /// s_λ·s_λ₂, the mean of g_i(λ)·g_j(λ₂) over i ≠ j.
    pub dot: f64,
    /// Jackknife standard error of `dot` (3 or more rollouts).
    pub dot_se: Option<f64>,
    /// dot / √(‖s_λ‖²·‖s_λ₂‖²) when both estimates are positive: the cosine between
    /// the two expected gradients (noisy; may leave [−1, 1] by chance).
    pub cosine: Option<f64>,
}

/// How much of one rollout's gradient is shared by the others. With g_r = s + n_r (s the
/// expected gradient, n_r independent zero-mean noise), g_i · g_j estimates ‖s‖² for
/// i ≠ j without bias, and ‖g_i‖² − ‖s‖² the noise of one rollout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GradientSpread {
    /// Rollouts compared.
    pub rollouts: usize,
    /// ‖s‖², the mean of g_i · g_j over the pairs i ≠ j.
    pub signal_sq: f64,
    /// Jackknife standard error of `signal_sq` over the rollouts (3 or more).
    pub signal_sq_se: Option<f64>,
    /// E‖n_r‖², the mean ‖g_i‖² minus `signal_sq`.
    pub noise_sq: f64,
    /// Mean and standard deviation of cos(g_i, g_j) over the pairs.
    pub cosine_mean: f64,
    /// See `cosine_mean`.
    pub cosine_sd: f64,
    /// Pairs per rollout at which the noise would equal the signal (E‖n‖² = ‖s‖²):
    /// today's pairs × noise_sq / signal_sq; null when `signal_sq` is not positive.
    pub pairs_for_unit_snr: Option<f64>,
}

/// The probe's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbeReport {
    /// Fine-tuning iterations the state had done.
    pub iteration: u32,
    /// Environments and chunk steps per rollout.
    pub envs: usize,
    /// See `envs`.
    pub steps: usize,
    /// (sample, fine-tuned step) pairs per rollout.
    pub pairs: usize,
    /// Discount and GAE λ the advantages used.
    pub gamma: f32,
    /// See `gamma`.
    pub lambda: f32,
    /// Success rate of the episodes that ended in each rollout (A, B, then the others;
    /// null for a rollout in which no episode ended).
    pub success: Vec<f64>,
    /// The groups: decoder, body, all.
    pub groups: Vec<ProbeGroup>,
}

/// One rollout as the probe uses it: its pairs in state order and their weighted
/// advantages (normalised over the rollout, discounted along the chain).
struct Batch {
    rollout: Rollout<ChainRecord>,
    pairs: Vec<(usize, usize)>,
    adv: Vec<f32>,
    /// Log-probabilities at the state's own actor (the reference of every ratio).
    logp0: Vec<f32>,
}

impl Finetuner {
    /// Probes the gradient of the current actor (see the module docs); `progress` hears
    /// what runs. `envs` must be the task's environments (their count need not be the
    /// state's). Errors: no environments, a non-finite or non-positive step size, fewer
    /// than 2 rollouts, γ outside (0, 1] or a λ outside [0, 1], a rollout that fails.
    pub fn gradient_probe<E: RlEnv>(
        &self,
        envs: &mut [E],
        cfg: &ProbeConfig,
        mut progress: impl FnMut(&str),
    ) -> Result<ProbeReport> {
        if envs.is_empty() {
            return Err(Error::Config("the probe needs at least one environment"));
        }
        if cfg.rel_steps.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(Error::Config(
                "probe step sizes must be finite and positive",
            ));
        }
        let gamma = cfg.gamma.unwrap_or(self.config.gamma);
        let lambda = cfg.lambda.unwrap_or(self.config.lambda);
        if !(gamma > 0.0 && gamma <= 1.0 && (0.0..=1.0).contains(&lambda)) {
            return Err(Error::Config("probe γ must be in (0, 1] and λ in [0, 1]"));
        }
        if cfg.rollouts < 2 {
            return Err(Error::Config("the probe compares at least 2 rollouts"));
        }
        if cfg.cross_lambda.is_some_and(|l| !(0.0..=1.0).contains(&l)) {
            return Err(Error::Config("probe cross λ must be in [0, 1]"));
        }
        let sched = Schedule::new(self.net.config.k_steps, 1e-3);
        let p = self.current_psi();
        let cx = Ctx {
            sched: &sched,
            p,
            batch: cfg.batch.max(1),
        };
        let mut batches = Vec::with_capacity(2);
        let mut grads: Vec<Vec<Mat>> = Vec::with_capacity(cfg.rollouts);
        let mut cross_grads: Vec<Vec<Mat>> = Vec::new();
        let mut success = Vec::with_capacity(cfg.rollouts);
        for k in 0..cfg.rollouts {
            // A from the seed itself, B and the others from derived seeds.
            let s = cfg.seed ^ 0x5EED_B0B0_0000_0001u64.wrapping_mul(k as u64);
            progress(&format!("rollout {} of {}", k + 1, cfg.rollouts));
            let mut tracker = EpisodeTracker::new(envs.len());
            let mark = tracker.mark();
            let mut rng = ChaCha8Rng::seed_from_u64(s);
            let rollout = collect(
                &mut ChainPolicy::new(self, &sched, p),
                envs,
                self.config.steps_per_iter,
                self.net.config.action_dim,
                self.net.config.obs_dim,
                self.config.reward,
                &mut rng,
                &mut tracker,
            )?;
            let (episodes, succ, _) = tracker.since(mark);
            success.push(if episodes > 0 { succ } else { f64::NAN });
            // Advantages with GAE λ `l`, each from the scaler as the state left it.
            let advantages = |l: f32| {
                let mut scaler = self.scaler.resized(envs.len());
                (rollout.advantages(&self.critic, &self.critic_params, &mut scaler, gamma, l)).0
            };
            let adv = advantages(lambda);
            let cross_adv = cfg.cross_lambda.map(advantages);
            let batch = self.probe_batch(rollout, &adv, &cx);
            progress(&format!("gradient {} of {}", k + 1, cfg.rollouts));
            grads.push(self.probe_grad(&batch, &batch.adv, &cx));
            if let Some(a2) = cross_adv {
                let cross = self.weighted_adv(&batch.pairs, &a2);
                cross_grads.push(self.probe_grad(&batch, &cross, &cx));
            }
            if k < 2 {
                batches.push(batch);
            }
        }
        let ga = &grads[0];
        let dec = [self.net.decoder().w, self.net.decoder().b];
        let n = self.actor.tensors.len();
        let groups: [(&str, Vec<usize>); 3] = [
            ("decoder", dec.to_vec()),
            ("body", (0..n).filter(|k| !dec.contains(k)).collect()),
            ("all", (0..n).collect()),
        ];
        let mut out = Vec::with_capacity(groups.len());
        for (name, idx) in groups {
            let dot =
                |x: &[Mat], y: &[Mat]| -> f64 { idx.iter().map(|&k| dot_f64(&x[k], &y[k])).sum() };
            let gram: Vec<Vec<f64>> = grads
                .iter()
                .map(|x| grads.iter().map(|y| dot(x, y)).collect())
                .collect();
            // A and B are the first two rollouts.
            let (na, nb, ab) = (gram[0][0].sqrt(), gram[1][1].sqrt(), gram[0][1]);
            let spread = spread_of(&gram, batches[0].pairs.len());
            let cross = cfg.cross_lambda.map(|l2| {
                let gram2: Vec<Vec<f64>> = cross_grads
                    .iter()
                    .map(|x| cross_grads.iter().map(|y| dot(x, y)).collect())
                    .collect();
                let mixed: Vec<Vec<f64>> = grads
                    .iter()
                    .map(|x| cross_grads.iter().map(|y| dot(x, y)).collect())
                    .collect();
                let other = spread_of(&gram2, batches[0].pairs.len());
                let (d, se) = off_diagonal(&mixed);
                CrossSpread {
                    lambda: l2,
                    spread: other,
                    dot: d,
                    dot_se: se,
                    cosine: (spread.signal_sq > 0.0 && other.signal_sq > 0.0)
                        .then(|| d / (spread.signal_sq * other.signal_sq).sqrt()),
                }
            });
            let wn = dot(&self.actor.tensors, &self.actor.tensors).sqrt();
            let mut points = Vec::with_capacity(cfg.rel_steps.len());
            for &rho in &cfg.rel_steps {
                progress(&format!("{name}: step {rho:e}"));
                let eta = rho * wn;
                let moved = |sign: f64| -> ParamSet {
                    let mut ps = self.actor.clone();
                    let f = if na > 0.0 {
                        (sign * eta / na) as f32
                    } else {
                        0.0
                    };
                    for &k in &idx {
                        ps.tensors[k] += &ga[k] * f;
                    }
                    ps
                };
                let (fwd, back) = (moved(1.0), moved(-1.0));
                let ja = self.probe_eval(&fwd, &batches[0], &cx);
                let ja_back = self.probe_eval(&back, &batches[0], &cx);
                let jb = self.probe_eval(&fwd, &batches[1], &cx);
                let jb_back = self.probe_eval(&back, &batches[1], &cx);
                let predicted_a = eta * na;
                points.push(ProbePoint {
                    rel_step: rho,
                    step: eta,
                    gain_a: ja.gain,
                    gain_a_back: ja_back.gain,
                    predicted_a,
                    fd_ratio_a: (ja.gain - ja_back.gain) / (2.0 * predicted_a),
                    gain_b: jb.gain,
                    gain_b_back: jb_back.gain,
                    predicted_b: if na > 0.0 { eta * ab / na } else { 0.0 },
                    kl_a: ja.kl,
                    changed_a: ja.changed,
                });
            }
            out.push(ProbeGroup {
                name: name.to_string(),
                params: idx.iter().map(|&k| self.actor.tensors[k].len()).sum(),
                weight_norm: wn,
                grad_norm_a: na,
                grad_norm_b: nb,
                cosine_ab: if na > 0.0 && nb > 0.0 {
                    ab / (na * nb)
                } else {
                    0.0
                },
                spread,
                cross,
                points,
            });
        }
        Ok(ProbeReport {
            iteration: self.iteration,
            envs: envs.len(),
            steps: self.config.steps_per_iter,
            pairs: batches[0].pairs.len(),
            gamma,
            lambda,
            success,
            groups: out,
        })
    }

    /// A rollout's pairs (state order), their weighted advantages and the reference
    /// log-probabilities at the current actor.
    fn probe_batch(&self, rollout: Rollout<ChainRecord>, adv: &[f32], cx: &Ctx<'_>) -> Batch {
        let kf = self.net.config.k_finetune;
        let pairs: Vec<(usize, usize)> = (0..rollout.len())
            .flat_map(|j| (0..kf).map(move |i| (j, i)))
            .collect();
        let w = self.weighted_adv(&pairs, adv);
        let mut b = Batch {
            rollout,
            pairs,
            adv: w,
            logp0: Vec::new(),
        };
        b.logp0 = self.probe_logps(&self.actor, &b, cx);
        b
    }

    /// The advantage of every pair: the sample's advantage normalised over the rollout,
    /// discounted along the chain.
    fn weighted_adv(&self, pairs: &[(usize, usize)], adv: &[f32]) -> Vec<f32> {
        let kf = self.net.config.k_finetune;
        let n = adv.len().max(1) as f32;
        let mean = adv.iter().sum::<f32>() / n;
        let std = (adv.iter().map(|x| (x - mean) * (x - mean)).sum::<f32>() / n)
            .sqrt()
            .max(1e-8);
        pairs
            .iter()
            .map(|&(j, i)| (adv[j] - mean) / std * denoising_discount(i, kf))
            .collect()
    }

    /// Per column of `cols` (pairs of `b`): the fine-tuned step index t, the chain state
    /// x_t and the normalised state.
    fn probe_inputs(&self, b: &Batch, cols: &[(usize, usize)]) -> (Vec<usize>, Mat, Mat) {
        let kf = self.net.config.k_finetune;
        let (a, od) = (self.net.config.chunk_len(), self.net.config.obs_dim);
        let (obs, recs) = (&b.rollout.obs, &b.rollout.records);
        let t = cols.iter().map(|&(_, i)| kf - 1 - i).collect();
        let x = Mat::from_fn(a, cols.len(), |r, c| recs[cols[c].0].chain[cols[c].1][r]);
        let s = Mat::from_fn(od, cols.len(), |r, c| obs[cols[c].0][r]);
        (t, x, s)
    }

    /// The step of column `c` of a forward over `cols`: the pre-clip x0 prediction, the
    /// step mean, the std and the recorded next chain state (the log-prob's target).
    fn probe_column<'b>(
        &self,
        b: &'b Batch,
        cx: &Ctx<'_>,
        cols: &[(usize, usize)],
        (t, x, eps): (&[usize], &Mat, &Mat),
        c: usize,
    ) -> (Vec<f32>, Vec<f32>, f32, &'b [f32]) {
        let a = self.net.config.chunk_len();
        let row = cx.sched.rows[t[c]];
        let xc: Vec<f32> = (0..a).map(|q| x[(q, c)]).collect();
        let ec: Vec<f32> = (0..a).map(|q| eps[(q, c)]).collect();
        let (pre, mu) = step_mean(row, &xc, &ec);
        let (j, i) = cols[c];
        let std = train_std(row[4], self.config.min_std);
        (pre, mu, std, &b.rollout.records[j].chain[i + 1])
    }

    /// Log-probability of every pair of `b` under `ps`.
    fn probe_logps(&self, ps: &ParamSet, b: &Batch, cx: &Ctx<'_>) -> Vec<f32> {
        let mut out = Vec::with_capacity(b.pairs.len());
        for mb in b.pairs.chunks(cx.batch) {
            let rs = chunked::ranges(mb.len(), chunked::chunks_for(mb.len()));
            let parts = chunked::par_ranges(&rs, |_, r| {
                let cols = &mb[r];
                let (t, x, s) = self.probe_inputs(b, cols);
                let (eps, _) = self.net.forward(ps, &x, &t, &s, cx.p);
                (0..cols.len())
                    .map(|c| {
                        let (_, mu, std, target) =
                            self.probe_column(b, cx, cols, (&t, &x, &eps), c);
                        gaussian_logprob(target, &mu, std)
                    })
                    .collect::<Vec<f32>>()
            });
            out.extend(parts.into_iter().flatten());
        }
        out
    }

    /// J(ps) − J(θ₀) on `b`, the approximate KL and the fraction of changed pairs.
    fn probe_eval(&self, ps: &ParamSet, b: &Batch, cx: &Ctx<'_>) -> Eval {
        let lp = self.probe_logps(ps, b, cx);
        let n = lp.len().max(1) as f64;
        let (mut gain, mut kl, mut changed) = (0.0f64, 0.0f64, 0usize);
        for ((&l, &l0), &w) in lp.iter().zip(&b.logp0).zip(&b.adv) {
            let d = f64::from(l) - f64::from(l0);
            let r = d.exp();
            gain += f64::from(w) * (r - 1.0);
            kl += (r - 1.0) - d;
            changed += usize::from(l.to_bits() != l0.to_bits());
        }
        Eval {
            gain: gain / n,
            kl: kl / n,
            changed: changed as f64 / n,
        }
    }

    /// ∇J at the actor on `b`'s pairs with the pair advantages `adv` (J as in
    /// [`Finetuner::probe_eval`]; every ratio is 1 there, so dJ/dlogp = Â / P: the policy
    /// gradient the update's first step follows).
    fn probe_grad(&self, b: &Batch, adv: &[f32], cx: &Ctx<'_>) -> Vec<Mat> {
        let ps = &self.actor;
        let a = self.net.config.chunk_len();
        let total = b.pairs.len().max(1) as f32;
        let mut grads = ps.zeros_like();
        for (m, mb) in b.pairs.chunks(cx.batch).enumerate() {
            let off = m * cx.batch;
            let rs = chunked::ranges(mb.len(), chunked::chunks_for(mb.len()));
            let (_, g) = chunked::lane_grads(
                &rs,
                || ps.zeros_like(),
                |_, r, g| {
                    let cols = &mb[r.clone()];
                    let (t, x, s) = self.probe_inputs(b, cols);
                    let (eps, cache) = self.net.forward(ps, &x, &t, &s, cx.p);
                    let mut deps = Mat::zeros(a, cols.len());
                    for c in 0..cols.len() {
                        let (pre, mu, std, target) =
                            self.probe_column(b, cx, cols, (&t, &x, &eps), c);
                        // Ascent on J, written as descent on −J: dL/dlogp = −Â / P.
                        let dl = -adv[off + r.start + c] / total;
                        let dmu: Vec<f32> = gaussian_logprob_grad_mu(target, &mu, std)
                            .into_iter()
                            .map(|g| dl * g)
                            .collect();
                        let row = cx.sched.rows[t[c]];
                        for (q, d) in step_deps(row, &pre, &dmu).into_iter().enumerate() {
                            deps[(q, c)] = d;
                        }
                    }
                    self.net.backward(ps, g, &cache, &deps);
                },
            );
            for (acc, gi) in grads.iter_mut().zip(g) {
                *acc += gi;
            }
        }
        // The ascent direction of J.
        for g in &mut grads {
            *g *= -1.0;
        }
        grads
    }
}

/// What every forward of one probe shares: the schedule, the SDLI strength and the pairs
/// per forward batch.
#[derive(Clone, Copy)]
struct Ctx<'s> {
    sched: &'s Schedule,
    p: f32,
    batch: usize,
}

/// One evaluation of the objective.
struct Eval {
    gain: f64,
    kl: f64,
    changed: f64,
}

/// The mean of the off-diagonal entries of the square matrix `m` and, for 3 or more rows,
/// its jackknife standard error (leaving out one rollout's row and column at a time).
fn off_diagonal(m: &[Vec<f64>]) -> (f64, Option<f64>) {
    let r = m.len();
    let mean = |keep: &dyn Fn(usize) -> bool| -> f64 {
        let (mut sum, mut n) = (0.0f64, 0usize);
        for i in (0..r).filter(|&i| keep(i)) {
            for j in (0..r).filter(|&j| j != i && keep(j)) {
                sum += m[i][j];
                n += 1;
            }
        }
        sum / n.max(1) as f64
    };
    let se = (r >= 3).then(|| {
        let loo: Vec<f64> = (0..r).map(|k| mean(&|i| i != k)).collect();
        let c = loo.iter().sum::<f64>() / r as f64;
        ((r - 1) as f64 / r as f64 * loo.iter().map(|x| (x - c) * (x - c)).sum::<f64>()).sqrt()
    });
    (mean(&|_| true), se)
}

/// The spread of the gradients whose Gram matrix (g_i · g_j) is `gram`, at `pairs` pairs
/// per rollout.
fn spread_of(gram: &[Vec<f64>], pairs: usize) -> GradientSpread {
    let r = gram.len();
    let (signal_sq, signal_sq_se) = off_diagonal(gram);
    let mean_sq = (0..r).map(|i| gram[i][i]).sum::<f64>() / r as f64;
    let noise_sq = mean_sq - signal_sq;
    let cos: Vec<f64> = (0..r)
        .flat_map(|i| ((i + 1)..r).map(move |j| (i, j)))
        .map(|(i, j)| {
            let d = (gram[i][i] * gram[j][j]).sqrt();
            if d > 0.0 { gram[i][j] / d } else { 0.0 }
        })
        .collect();
    let n = cos.len().max(1) as f64;
    let cosine_mean = cos.iter().sum::<f64>() / n;
    let cosine_sd = (cos.iter().map(|c| (c - cosine_mean).powi(2)).sum::<f64>() / n).sqrt();
    GradientSpread {
        rollouts: r,
        signal_sq,
        signal_sq_se,
        noise_sq,
        cosine_mean,
        cosine_sd,
        pairs_for_unit_snr: (signal_sq > 0.0).then(|| pairs as f64 * noise_sq / signal_sq),
    }
}

#[cfg(test)]
mod tests {
    use super::spread_of as spread;

    #[test]
    fn the_spread_separates_a_shared_gradient_from_independent_noise() {
        // g_i = s + n_i with s = e_0 and n_i = 2·e_(i+1): every pair shares ‖s‖² = 1,
        // each gradient carries noise 4, every cosine is 1/5.
        let g: Vec<Vec<f64>> = (0..4)
            .map(|i| {
                (0..5)
                    .map(|k| f64::from(u8::from(k == 0)) + if k == i + 1 { 2.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        let gram: Vec<Vec<f64>> = g
            .iter()
            .map(|x| {
                g.iter()
                    .map(|y| x.iter().zip(y).map(|(a, b)| a * b).sum())
                    .collect()
            })
            .collect();
        let s = spread(&gram, 100);
        assert_eq!(s.rollouts, 4);
        assert!((s.signal_sq - 1.0).abs() < 1e-12, "{}", s.signal_sq);
        assert!((s.noise_sq - 4.0).abs() < 1e-12, "{}", s.noise_sq);
        assert!((s.cosine_mean - 0.2).abs() < 1e-12 && s.cosine_sd < 1e-12);
        assert!(s.signal_sq_se.expect("se with 4 rollouts") < 1e-12);
        assert!((s.pairs_for_unit_snr.expect("positive signal") - 400.0).abs() < 1e-9);
        // Two rollouts: no standard error; a negative estimate: no budget.
        let two = spread(&[vec![1.0, -0.5], vec![-0.5, 1.0]], 10);
        assert!(two.signal_sq_se.is_none() && two.pairs_for_unit_snr.is_none());
    }
}
