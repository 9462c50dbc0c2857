//! Tests of Gaussian PPO on a reach bandit: orthogonal initialisation, the per-minibatch
//! KL stop, and PPO raising the return with an exact resume.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::rl::RlStep;

/// Reach: actions 0 and 1 should hit (0.6, −0.4); 8 steps per episode.
struct Reach {
    t: usize,
}

impl RlEnv for Reach {
    fn reset(&mut self, _seed: u64) -> Vec<f32> {
        self.t = 0;
        vec![0.3, -0.2, 0.1]
    }
    fn step(&mut self, a: &[f32]) -> Result<RlStep> {
        self.t += 1;
        let d = ((a[0] - 0.6).powi(2) + (a[1] + 0.4).powi(2)).sqrt();
        Ok(RlStep {
            obs: vec![0.3, -0.2, 0.1],
            reward: 1.0 - d,
            success: d < 0.1,
            terminated: false,
            truncated: self.t >= 8,
        })
    }
}

#[test]
fn orthogonal_init_gives_orthonormal_rows_or_columns() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut ps = ParamSet::new();
    let net = Gbc::new(&mut ps, 6, 2, &[8], (-5.0, 1.0), &mut rng);
    orthogonal_init(&net, &mut ps, 0.01, &mut rng);
    let w = &ps.tensors[net.layers[0].w]; // 8 × 6: orthonormal columns × √2
    let g = w.transpose() * w;
    for i in 0..6 {
        for j in 0..6 {
            let want = if i == j { 2.0 } else { 0.0 };
            assert!(
                (g[(i, j)] - want).abs() < 1e-4,
                "({i}, {j}) = {}",
                g[(i, j)]
            );
        }
    }
}

#[test]
fn the_kl_stop_ends_the_update_at_the_first_minibatch_past_the_limit() {
    // 8 envs × 4 steps = 32 samples in minibatches of 8: up to 4 steps per epoch.
    let run = |target_kl: f32| {
        let cfg = PpoConfig {
            steps_per_iter: 4,
            minibatch: 8,
            update_epochs: 3,
            actor_lr: 3e-3,
            target_kl,
            ..Default::default()
        };
        let mut ppo = GaussPpo::from_scratch("reach", 3, 2, 2, &[16], 8, cfg);
        let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
        ppo.iterate(&mut envs, &mut EpisodeTracker::new(8))
            .expect("iterate");
        ppo.actor_opt.step
    };
    // No limit: every minibatch of every epoch steps.
    assert_eq!(run(f32::INFINITY), 12);
    // A tiny limit: the first minibatch sees ratio 1 (KL 0) and steps; the second
    // already exceeds it and ends the update.
    assert_eq!(run(1e-12), 1);
}

#[test]
fn ppo_raises_the_return_of_a_reach_task_and_resumes_exactly() {
    let cfg = PpoConfig {
        steps_per_iter: 4,
        minibatch: 16,
        actor_lr: 3e-3,
        gamma: 0.9,
        ..Default::default()
    };
    let mut ppo = GaussPpo::from_scratch("reach", 3, 2, 2, &[32, 32], 8, cfg);
    let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
    let mut tracker = EpisodeTracker::new(8);
    let mut returns = Vec::new();
    for _ in 0..40 {
        returns.push(
            ppo.iterate(&mut envs, &mut tracker)
                .expect("iterate")
                .rl
                .avg_return,
        );
    }
    let first = returns[..5].iter().sum::<f64>() / 5.0;
    let last = returns[35..].iter().sum::<f64>() / 5.0;
    assert!(last > first + 1.0, "{first:.2} -> {last:.2}: {returns:?}");
    let path = std::env::temp_dir().join(format!("lsdppo-ppo-{}.state", std::process::id()));
    ppo.save(&path).expect("save");
    let mut back = GaussPpo::load(&path).expect("load");
    let _ = std::fs::remove_file(&path);
    let mut t2 = EpisodeTracker::new(8);
    let a = ppo.iterate(&mut envs, &mut tracker).expect("iterate");
    let b = back.iterate(&mut envs, &mut t2).expect("iterate");
    assert_eq!(a.rl.avg_return.to_bits(), b.rl.avg_return.to_bits());
    assert!(ppo.params == back.params);
    let mut wrong: Vec<Reach> = (0..3).map(|_| Reach { t: 0 }).collect();
    assert!(
        ppo.iterate(&mut wrong, &mut EpisodeTracker::new(3))
            .is_err()
    );
}

#[test]
fn ppo_gives_the_same_bits_for_one_and_two_threads() {
    // Actor and critic gradients come in fixed chunks summed in a fixed order.
    let run = || {
        let cfg = PpoConfig {
            steps_per_iter: 4,
            minibatch: 16,
            actor_lr: 3e-3,
            critic_warmup_iters: 0,
            ..Default::default()
        };
        let mut ppo = GaussPpo::from_scratch("reach", 3, 2, 2, &[32, 32], 8, cfg);
        let mut envs: Vec<Reach> = (0..8).map(|_| Reach { t: 0 }).collect();
        let mut tracker = EpisodeTracker::new(8);
        for _ in 0..3 {
            ppo.iterate(&mut envs, &mut tracker).expect("iterate");
        }
        let bits = |p: &ParamSet| -> Vec<u32> {
            p.tensors
                .iter()
                .flat_map(|t| t.iter().map(|v| v.to_bits()))
                .collect()
        };
        (bits(&ppo.params), bits(&ppo.critic_params))
    };
    let one = crate::chunked::with_threads(1, run);
    assert!(one == crate::chunked::with_threads(2, run));
}
