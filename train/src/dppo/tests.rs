//! Tests of the DPPO trainer on a reach bandit (a fixed target for the first two action
//! entries): the update recomputes the rollout log-probs, the decoder scope, SDLI
//! adaptation, the BC term, and PPO raising the return with an exact resume.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::step::{gaussian_logprob, train_std};
use super::{FinetuneConfig, Finetuner, TrainScope};
use crate::Result;
use crate::diffusion::{Schedule, standard_normal};
use crate::layers::{Mat, ParamSet};
use crate::rl::{EpisodeTracker, RlEnv, RlStep};
use crate::sdp::{Sdp, SdpConfig};

/// A reach bandit: the first two action entries should hit a fixed point; reward
/// 1 − ‖a − c‖ per step, episodes of 8 steps cut by the time limit.
struct Reach {
    t: usize,
}

impl RlEnv for Reach {
    fn reset(&mut self, _seed: u64) -> Vec<f32> {
        self.t = 0;
        vec![0.1, -0.1, 0.2, 0.0]
    }
    fn step(&mut self, a: &[f32]) -> Result<RlStep> {
        self.t += 1;
        let d = ((a[0] - 0.6).powi(2) + (a[1] + 0.4).powi(2)).sqrt();
        Ok(RlStep {
            obs: vec![0.1, -0.1, 0.2, 0.0],
            reward: 1.0 - d,
            success: d < 0.1,
            terminated: false,
            truncated: self.t >= 8,
        })
    }
}

/// A small SDP for the reach task (obs 4, action 2, K = K' = 4, chunk of 4 steps).
fn reach_net(hidden: usize, cond_hidden: usize, seed: u64) -> (Sdp, ParamSet) {
    let mut c = SdpConfig::cpu_default(4, 2);
    (c.hidden, c.cond_hidden, c.k_steps, c.k_finetune, c.horizon) = (hidden, cond_hidden, 4, 4, 4);
    let mut ps = ParamSet::new();
    let net = Sdp::new(c, &mut ps, seed);
    (net, ps)
}

#[test]
fn the_update_recomputes_the_rollout_log_probs_exactly() {
    // Before any step the PPO ratio must be 1: the update's forward (one batch mixing
    // denoising steps and states) must give the log-probs the rollout recorded.
    for sdli in [false, true] {
        let (mut net, ps) = reach_net(16, 8, 7);
        net.config.k_steps = 6;
        if sdli {
            net.config.sdli = Some(crate::sdp::SdliConfig::default());
        }
        let r = (vec![-1.0; 4], vec![1.0; 4]);
        let ft = Finetuner::new(
            net,
            &ps,
            r,
            (vec![-1.0; 2], vec![1.0; 2]),
            Default::default(),
            5,
            sdli,
        )
        .expect("finetuner");
        let sched = Schedule::new(6, 1e-3);
        let s = Mat::from_fn(4, 5, |i, j| ((i * 5 + j) as f32 * 0.37).sin());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let p = if sdli { 0.2 } else { 0.0 };
        let (chains, logps) = ft.sample_chain(&sched, &s, &mut rng, p);
        let kf = ft.net.config.k_finetune;
        let pairs: Vec<(usize, usize)> = (0..5)
            .flat_map(|j| (0..kf).map(move |i| (j, i)))
            .rev()
            .collect();
        let b = pairs.len();
        let t: Vec<usize> = pairs.iter().map(|&(_, i)| kf - 1 - i).collect();
        let x = Mat::from_fn(8, b, |r, c| chains[pairs[c].0][pairs[c].1][r]);
        let sb = Mat::from_fn(4, b, |r, c| s[(r, pairs[c].0)]);
        let (eps, _) = ft.net.forward(&ft.actor, &x, &t, &sb, p);
        for (c, &(j, i)) in pairs.iter().enumerate() {
            let [c0, c1, m0, m1, sd] = sched.rows[t[c]];
            let mu: Vec<f32> = (0..8)
                .map(|r| m0 * (c0 * x[(r, c)] - c1 * eps[(r, c)]).clamp(-1.0, 1.0) + m1 * x[(r, c)])
                .collect();
            let lp = gaussian_logprob(&chains[j][i + 1], &mu, train_std(sd, ft.config.min_std));
            assert!(
                (lp - logps[j][i]).abs() < 1e-4,
                "sdli {sdli}, env {j}, step {i}: {lp} vs {}",
                logps[j][i]
            );
        }
    }
}

/// The reach settings of the learning tests: short iterations, large steps and clip range.
fn reach_config(actor_lr: f32, scope: TrainScope) -> FinetuneConfig {
    FinetuneConfig {
        steps_per_iter: 4,
        update_epochs: 4,
        minibatch: 32,
        actor_lr,
        critic_lr: 3e-3,
        critic_warmup_iters: 1,
        clip_scale: 20.0,
        gamma: 0.9,
        scope,
        ..Default::default()
    }
}

/// A fine-tuner of the 32-wide reach net over 8 environments.
fn reach_finetuner(cfg: FinetuneConfig) -> Finetuner {
    let (net, ps) = reach_net(32, 16, 3);
    let range = (vec![-1.0; 4], vec![1.0; 4]);
    Finetuner::new(
        net,
        &ps,
        range,
        (vec![-1.0; 2], vec![1.0; 2]),
        cfg,
        8,
        false,
    )
    .expect("finetuner")
}

/// `n` iterations on `envs`; the statistics of each.
fn run_iterations(
    ft: &mut Finetuner,
    envs: &mut [Reach],
    tracker: &mut EpisodeTracker,
    n: usize,
) -> Vec<super::IterStats> {
    (0..n)
        .map(|_| ft.iterate(envs, tracker).expect("iterate"))
        .collect()
}

/// Mean return of the first and of the last five iterations.
fn first_and_last(returns: &[f64]) -> (f64, f64) {
    let first: f64 = returns[..5].iter().sum::<f64>() / 5.0;
    let last: f64 = returns[returns.len() - 5..].iter().sum::<f64>() / 5.0;
    (first, last)
}

#[test]
fn decoder_scope_moves_only_the_decoder_and_still_learns() {
    let mut ft = reach_finetuner(reach_config(1e-2, TrainScope::Decoder));
    let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
    let stats = run_iterations(&mut ft, &mut envs, &mut EpisodeTracker::new(8), 40);
    let returns: Vec<f64> = stats.iter().map(|s| s.avg_return).collect();
    let gains: Vec<f64> = stats.iter().map(|s| s.surrogate_gain).collect();
    let dec = [ft.net.decoder().w, ft.net.decoder().b];
    for (k, (a, b)) in ft.actor.tensors.iter().zip(&ft.base.tensors).enumerate() {
        if dec.contains(&k) {
            assert!(a != b, "decoder tensor {k} did not move");
        } else {
            assert!(a == b, "tensor {k} moved outside the decoder");
        }
    }
    let (first, last) = first_and_last(&returns);
    assert!(
        last > first + 0.5,
        "return {first:.2} -> {last:.2}: {returns:?}"
    );
    // With exact gradients the update improves the objective it optimises.
    let positive = gains[1..].iter().filter(|g| **g > 0.0).count();
    assert!(
        positive * 4 >= 3 * (gains.len() - 1),
        "surrogate gains {gains:?}"
    );
}

#[test]
fn the_kl_target_ends_the_update_early_and_keeps_the_actor_closer() {
    // Two iterations each (one critic-only, one with actor steps) from the same start:
    // without a target every (epoch, minibatch) steps; with a small one the update stops
    // at the first minibatch past it, after at least one step.
    let run = |target_kl: f32| {
        let cfg = FinetuneConfig {
            target_kl,
            ..reach_config(1e-2, TrainScope::All)
        };
        let mut ft = reach_finetuner(cfg);
        let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
        let stats = run_iterations(&mut ft, &mut envs, &mut EpisodeTracker::new(8), 2);
        let moved: f64 = ft
            .actor
            .tensors
            .iter()
            .zip(&ft.base.tensors)
            .flat_map(|(a, b)| {
                a.iter()
                    .zip(b.iter())
                    .map(|(x, y)| f64::from(x - y).powi(2))
            })
            .sum();
        let pairs = 8 * 4 * ft.net.config.k_finetune;
        let steps = (stats[0].actor_steps, stats[1].actor_steps);
        (steps, moved.sqrt(), stats[1].approx_kl, pairs)
    };
    let ((warm, full), moved_full, kl_full, pairs) = run(FinetuneConfig::default().target_kl);
    assert_eq!(warm, 0, "the critic warm-up iteration moved the actor");
    assert_eq!(full, 4 * pairs.div_ceil(32), "steps without a target");
    let target = (kl_full / 20.0) as f32;
    let ((_, early), moved_early, _, _) = run(target);
    assert!(
        (1..full).contains(&early),
        "{early} of {full} steps at target {target:e} (KL without it {kl_full:e})"
    );
    assert!(
        moved_early < moved_full,
        "the actor moved {moved_early:e} with the target, {moved_full:e} without"
    );
}

/// Demonstrations of the reach net: the chunk is a fixed function of the state.
fn reach_windows(n: usize) -> crate::pretrain::Windows {
    let obs = Mat::from_fn(4, n, |i, j| ((i * 7 + j * 3) as f32 * 0.3).sin());
    let actions = Mat::from_fn(8, n, |i, j| 0.5 * obs[(i % 4, j)]);
    crate::pretrain::Windows { obs, actions }
}

/// The ε-MSE of the trainable copy on `w` at SDLI strength `psi` (fixed noise draws).
fn eps_mse(ft: &Finetuner, w: &crate::pretrain::Windows, psi: f32) -> f32 {
    let n = w.len();
    let sched = Schedule::new(ft.net.config.k_steps, 1e-3);
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let t: Vec<usize> = (0..n).map(|j| j % ft.net.config.k_steps).collect();
    let eps = Mat::from_fn(w.actions.nrows(), n, |_, _| standard_normal(&mut rng));
    let xt = sched.q_sample(&w.actions, &t, &eps);
    let (pred, _) = ft.net.forward(&ft.actor, &xt, &t, &w.obs, psi);
    crate::layers::mse(&pred, &eps).0
}

#[test]
fn sdli_adaptation_fits_gated_input_and_moves_both_copies() {
    let (mut net, ps) = reach_net(16, 8, 6);
    net.config.sdli = Some(crate::sdp::SdliConfig::default());
    let psi_max = crate::sdp::SdliConfig::default().psi_max;
    let windows = reach_windows(64);
    let r = (vec![-1.0; 4], vec![1.0; 4]);
    let a = (vec![-1.0; 2], vec![1.0; 2]);
    let cfg = FinetuneConfig::default();
    // Refused without an L-SDPPO state or without demonstrations.
    let mut plain = Finetuner::new(
        net.clone(),
        &ps,
        r.clone(),
        a.clone(),
        cfg.clone(),
        2,
        false,
    )
    .expect("finetuner");
    plain.set_bc_data(windows.clone());
    assert!(plain.adapt_sdli(1, 1e-3, 16, &mut |_, _| {}).is_err());
    let mut ft = Finetuner::new(net, &ps, r, a, cfg, 2, true).expect("finetuner");
    assert!(
        ft.adapt_sdli(1, 1e-3, 16, &mut |_, _| {}).is_err(),
        "no data"
    );
    ft.set_bc_data(windows.clone());
    let before = eps_mse(&ft, &windows, psi_max);
    let mut seen = Vec::new();
    let losses = ft
        .adapt_sdli(40, 3e-3, 16, &mut |e, l| seen.push((e, l)))
        .expect("adapt");
    let after = eps_mse(&ft, &windows, psi_max);
    assert_eq!(losses.len(), 40);
    assert_eq!(seen.last().map(|x| x.0), Some(40));
    assert!(after < 0.8 * before, "gated ε-MSE {before} -> {after}");
    for (b, x) in ft.base.tensors.iter().zip(&ft.actor.tensors) {
        assert_eq!(b, x, "the frozen copy takes the adapted weights");
    }
    assert!(
        ft.actor
            .tensors
            .iter()
            .zip(&ps.tensors)
            .any(|(x, p)| x != p),
        "the weights moved"
    );
}

#[test]
fn bc_term_pulls_the_trainable_copy_toward_the_demonstrations() {
    let (net, ps) = reach_net(16, 8, 5);

    let windows = reach_windows(64);
    let bc_loss = |ft: &Finetuner| eps_mse(ft, &windows, 0.0);
    let cfg = FinetuneConfig {
        steps_per_iter: 2,
        update_epochs: 2,
        minibatch: 16,
        actor_lr: 3e-3,
        critic_warmup_iters: 0,
        bc_coef: 5.0,
        bc_batch: 64,
        ..Default::default()
    };
    let r = (vec![-1.0; 4], vec![1.0; 4]);
    let mut ft = Finetuner::new(net, &ps, r, (vec![-1.0; 2], vec![1.0; 2]), cfg, 4, false)
        .expect("finetuner");
    ft.set_bc_data(windows.clone());
    let before = bc_loss(&ft);
    let mut envs: Vec<Reach> = (0..4).map(|_| Reach { t: 0 }).collect();
    let mut tracker = EpisodeTracker::new(4);
    for _ in 0..15 {
        ft.iterate(&mut envs, &mut tracker).expect("iterate");
    }
    let after = bc_loss(&ft);
    assert!(after < 0.8 * before, "BC loss {before} -> {after}");
}

#[test]
fn ppo_over_the_denoising_chain_raises_the_return_of_a_reach_task() {
    let mut ft = reach_finetuner(FinetuneConfig {
        iterations: 0,
        ..reach_config(3e-3, TrainScope::All)
    });
    let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
    let mut tracker = EpisodeTracker::new(8);
    let stats = run_iterations(&mut ft, &mut envs, &mut tracker, 40);
    let returns: Vec<f64> = stats.iter().map(|s| s.avg_return).collect();
    // Resume: a saved state continues exactly as the uninterrupted run.
    let path = std::env::temp_dir().join(format!("lsdppo-ft-{}.state", std::process::id()));
    ft.save(&path).expect("save");
    let mut resumed = Finetuner::load(&path).expect("load");
    let _ = std::fs::remove_file(&path);
    let mut t2 = EpisodeTracker::new(8);
    let a = ft.iterate(&mut envs, &mut tracker).expect("iterate");
    let b = resumed.iterate(&mut envs, &mut t2).expect("iterate");
    assert_eq!(a.avg_return.to_bits(), b.avg_return.to_bits());
    let bits = |p: &ParamSet| {
        p.tensors
            .iter()
            .flat_map(|t| t.iter().map(|v| v.to_bits()))
            .collect::<Vec<u32>>()
    };
    assert_eq!(bits(&ft.actor), bits(&resumed.actor));
    assert_eq!(bits(&ft.critic_params), bits(&resumed.critic_params));
    let (first, last) = first_and_last(&returns);
    eprintln!("return per episode {first:.2} -> {last:.2}");
    assert!(
        last > first + 0.5,
        "return per episode {first:.2} -> {last:.2}: {returns:?}"
    );
    // The metrics line keeps its key order: the shared rollout statistics first.
    let line = serde_json::to_string(&a).expect("json");
    let keys = [
        "iteration",
        "episodes",
        "success_rate",
        "avg_return",
        "approx_kl",
        "clip_frac",
        "explained_variance",
        "psi",
        "action_variance",
        "surrogate_gain",
        "rollout_s",
        "update_s",
        "actor_steps",
    ];
    let at: Vec<usize> = keys
        .iter()
        .map(|k| line.find(&format!("\"{k}\":")).expect(k))
        .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "{line}");
}

/// The actor, critic and frozen-copy bits of `ft`.
fn state_bits(ft: &Finetuner) -> Vec<u32> {
    [&ft.actor, &ft.critic_params, &ft.base]
        .iter()
        .flat_map(|p| p.tensors.iter().flat_map(|t| t.iter().map(|v| v.to_bits())))
        .collect()
}

#[test]
fn the_update_and_the_sdli_adaptation_give_the_same_bits_for_one_and_two_threads() {
    // Every gradient of the update (actor with BC and entropy terms, critic, decoder-scope
    // features) and of the SDLI adaptation is split into a fixed number of chunks summed
    // in a fixed order: the thread count must not change a bit.
    use crate::chunked::with_threads;
    for scope in [TrainScope::All, TrainScope::Decoder] {
        let run = || {
            let mut ft = reach_finetuner(FinetuneConfig {
                critic_warmup_iters: 0,
                bc_coef: 1.0,
                bc_batch: 24,
                ent_coef: 0.05,
                ..reach_config(3e-3, scope)
            });
            ft.set_bc_data(reach_windows(40));
            let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
            let mut tracker = EpisodeTracker::new(8);
            let stats = run_iterations(&mut ft, &mut envs, &mut tracker, 2);
            let kl: Vec<u64> = stats.iter().map(|s| s.approx_kl.to_bits()).collect();
            (state_bits(&ft), kl)
        };
        let (one, two) = (with_threads(1, run), with_threads(2, run));
        assert!(
            one.1.iter().any(|&k| k != 0),
            "{scope:?}: the actor was trained"
        );
        assert!(one == two, "{scope:?}: 1 and 2 threads differ");
    }
    let adapt = || {
        let (mut net, ps) = reach_net(16, 8, 6);
        net.config.sdli = Some(crate::sdp::SdliConfig::default());
        let r = (vec![-1.0; 4], vec![1.0; 4]);
        let a = (vec![-1.0; 2], vec![1.0; 2]);
        let mut ft =
            Finetuner::new(net, &ps, r, a, FinetuneConfig::default(), 2, true).expect("ft");
        ft.set_bc_data(reach_windows(50));
        let losses = ft.adapt_sdli(3, 3e-3, 16, &mut |_, _| {}).expect("adapt");
        (
            state_bits(&ft),
            losses.iter().map(|l| l.to_bits()).collect::<Vec<_>>(),
        )
    };
    assert!(
        with_threads(1, adapt) == with_threads(2, adapt),
        "SDLI adaptation"
    );
}

/// A state file of the format before `min_std` (LSDPFTU2) loads as the same state with
/// DPPO's floor of 0.1, a damaged one is refused with the format named, and one of this
/// format loads back with the floor it was saved with.
#[test]
fn a_state_of_the_earlier_format_migrates_and_min_std_survives_a_round_trip() {
    let dir = std::env::temp_dir().join(format!("lsdppo-ftfmt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("mkdir");
    let ft = reach_finetuner(FinetuneConfig {
        min_std: 0.04,
        ..reach_config(1e-3, TrainScope::All)
    });
    let old = dir.join("old.state");
    crate::files::save(
        &old,
        super::trainer::FT_MAGIC_2,
        &super::migrate::to_v2(&ft),
    )
    .expect("write format 2");
    let migrated = Finetuner::load(&old).expect("format 2 loads");
    assert_eq!(migrated.config.min_std.to_bits(), super::MIN_STD.to_bits());
    let mut want = ft.clone();
    want.config.min_std = super::MIN_STD;
    assert!(
        postcard::to_stdvec(&migrated).expect("encode")
            == postcard::to_stdvec(&want).expect("encode"),
        "every other field survives the migration"
    );
    let mut bytes = std::fs::read(&old).expect("read");
    let last = bytes.len() - 1;
    bytes[last] ^= 0x5a;
    std::fs::write(&old, &bytes).expect("write");
    let e = Finetuner::load(&old).expect_err("damaged format 2");
    assert!(e.to_string().contains("format 2"), "{e}");
    let new = dir.join("new.state");
    ft.save(&new).expect("save");
    let loaded = Finetuner::load(&new).expect("load").config.min_std;
    assert_eq!(loaded.to_bits(), 0.04f32.to_bits());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_gradient_probe_confirms_the_exact_decoder_gradient_and_leaves_the_state_alone() {
    // The decoder is linear in its weights and the log-probability smooth in μ, so a
    // central difference along its gradient must give what the gradient promises; a
    // sign or scale slip in the probe's gradient (or the update's shared step helpers)
    // moves the ratio away from 1.
    let mut ft = reach_finetuner(reach_config(1e-3, TrainScope::All));
    let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
    let mut tracker = EpisodeTracker::new(envs.len());
    run_iterations(&mut ft, &mut envs, &mut tracker, 2);
    let before = state_bits(&ft);
    let cfg = super::ProbeConfig {
        rel_steps: vec![1e-3, 1e-2],
        rollouts: 3,
        ..Default::default()
    };
    let r = ft.gradient_probe(&mut envs, &cfg, |_| {}).expect("probe");
    assert_eq!(state_bits(&ft), before, "the probe changed the state");
    assert_eq!(r.pairs, 8 * 4 * ft.net.config.k_finetune);
    let names: Vec<&str> = r.groups.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["decoder", "body", "all"]);
    assert_eq!(r.groups[0].params + r.groups[1].params, r.groups[2].params);
    assert_eq!(r.success.len(), 3);
    assert!(
        r.groups
            .iter()
            .all(|g| g.spread.rollouts == 3 && g.spread.signal_sq_se.is_some())
    );
    let dec = &r.groups[0];
    assert!(dec.grad_norm_a > 0.0, "no decoder gradient");
    let small = &dec.points[0];
    assert!(
        (small.fd_ratio_a - 1.0).abs() < 0.05,
        "decoder central difference / gradient = {} (gain {} back {} predicted {})",
        small.fd_ratio_a,
        small.gain_a,
        small.gain_a_back,
        small.predicted_a
    );
    assert!(small.gain_a > 0.0 && small.gain_a_back < 0.0);
    // Not every pair: where every element's log-density sits at its clamp or every x0
    // prediction is clipped, the log-prob does not depend on ε̂ (74 % of the pairs change
    // on this net).
    assert!(
        small.changed_a > 0.5,
        "a decoder step changes most pairs: {}",
        small.changed_a
    );
    // The same seed gives the same report.
    let again = ft.gradient_probe(&mut envs, &cfg, |_| {}).expect("probe");
    assert_eq!(
        serde_json::to_string(&r).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
    let bad = super::ProbeConfig {
        rel_steps: vec![f64::NAN],
        ..Default::default()
    };
    assert!(ft.gradient_probe(&mut envs, &bad, |_| {}).is_err());
    let one = super::ProbeConfig {
        rollouts: 1,
        ..Default::default()
    };
    assert!(ft.gradient_probe(&mut envs, &one, |_| {}).is_err());
    // Held against its own λ, the cross products are the spread itself.
    let own = super::ProbeConfig {
        cross_lambda: Some(ft.config.lambda),
        ..cfg.clone()
    };
    let c = ft.gradient_probe(&mut envs, &own, |_| {}).expect("probe");
    for g in &c.groups {
        let x = g.cross.expect("cross");
        assert_eq!(x.dot.to_bits(), g.spread.signal_sq.to_bits(), "{}", g.name);
        assert_eq!(x.spread, g.spread);
        if let Some(cos) = x.cosine {
            assert!((cos - 1.0).abs() < 1e-9, "{cos}");
        }
    }
    assert!(r.groups.iter().all(|g| g.cross.is_none()));
    let bad_lambda = super::ProbeConfig {
        lambda: Some(1.5),
        ..Default::default()
    };
    assert!(ft.gradient_probe(&mut envs, &bad_lambda, |_| {}).is_err());
    // Another λ changes the advantages, hence the gradient, not the rollouts.
    let other = super::ProbeConfig {
        lambda: Some(0.5),
        ..cfg.clone()
    };
    let o = ft.gradient_probe(&mut envs, &other, |_| {}).expect("probe");
    assert_eq!(o.success, r.success);
    assert!((o.lambda - 0.5).abs() < 1e-6);
    assert!(o.groups[0].grad_norm_a.to_bits() != r.groups[0].grad_norm_a.to_bits());
}
