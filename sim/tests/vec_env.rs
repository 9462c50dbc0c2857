//! VecEnv: parallel stepping matches sequential envs bit for bit, auto-reset reports the
//! finished episode's final observation, batch sizes are checked.

use sim::vec_env::episode_seed;
use sim::{Env, Params, SimError, VecEnv};

#[test]
fn vec_env_matches_single_envs_and_auto_resets() {
    let n = 3;
    let len = 4;
    let mut venv = VecEnv::new("panel", Params::default(), n, 2)
        .unwrap()
        .map_envs(|e| e.with_max_episode_steps(len));
    let first = venv.reset(9);
    let mut singles: Vec<Env> = (0..n)
        .map(|_| {
            Env::new("panel", Params::default())
                .unwrap()
                .with_max_episode_steps(len)
        })
        .collect();
    for (i, env) in singles.iter_mut().enumerate() {
        assert_eq!(env.reset(episode_seed(9, i, 0)), first[i]);
    }
    let action = |i: usize, t: usize| {
        vec![
            0.3 * (i as f32 - 1.0),
            0.2,
            -0.1 * t as f32,
            0.0,
            0.1,
            0.0,
            1.0,
        ]
    };
    for t in 0..len + 2 {
        let actions: Vec<Vec<f32>> = (0..n).map(|i| action(i, t)).collect();
        let out = venv.step(&actions).unwrap();
        for i in 0..n {
            let s = singles[i].step(&actions[i]).unwrap();
            let ended = s.truncated || s.terminated;
            assert_eq!(out.steps[i].reward.to_bits(), s.reward.to_bits());
            if ended {
                assert_eq!(
                    out.final_obs[i].as_ref(),
                    Some(&s.obs),
                    "final obs of env {i}"
                );
                let next = singles[i].reset(episode_seed(9, i, 1));
                assert_eq!(out.steps[i].obs, next, "auto-reset obs of env {i}");
            } else {
                assert!(out.final_obs[i].is_none());
                assert_eq!(out.steps[i].obs, s.obs);
            }
        }
    }
    let mut bad = vec![vec![0.0; 7]; n];
    bad[2][3] = f32::NAN;
    assert!(matches!(
        venv.step(&bad),
        Err(SimError::NonFiniteAction { index: 3, .. })
    ));
    let e = venv.step(&[vec![0.0; 7]]).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::BatchSize {
                expected: 3,
                got: 1,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn episode_seeds_differ_across_envs_and_episodes() {
    let mut seen = std::collections::HashSet::new();
    for i in 0..8 {
        for k in 0..8 {
            assert!(seen.insert(episode_seed(5, i, k)));
        }
    }
}
