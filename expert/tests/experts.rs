//! The task experts through the generation path: most seeded attempts succeed under the
//! default DART noise, modes differ across seeds, and an attempt is deterministic.

use std::collections::BTreeSet;

use expert::generate::{GenConfig, Outcome, run_attempt};

/// Attempts per task in the success test (each a full episode in the dev profile).
const ATTEMPTS: usize = 6;

fn successes(task: &str, noise: f32) -> usize {
    let mut cfg = GenConfig::new(task);
    cfg.noise = noise;
    let mut ok = 0;
    for i in 0..ATTEMPTS {
        let a = run_attempt(&cfg, i).expect("attempt runs");
        assert_ne!(
            a.outcome,
            Outcome::QpFailure,
            "{task} attempt {i}: QP failed"
        );
        if a.outcome == Outcome::Success {
            ok += 1;
        } else {
            eprintln!("{task} attempt {i} ({}) failed: {:?}", a.mode, a.outcome);
        }
    }
    ok
}

/// Asserts that at least `min` of the attempts succeed with DART noise `noise`.
fn check_task(task: &str, noise: f32, min: usize) {
    let ok = successes(task, noise);
    assert!(
        ok >= min,
        "{task}: only {ok}/{ATTEMPTS} attempts succeeded with noise {noise}"
    );
}

#[test]
fn hatch_expert_opens_the_hatch_under_noise() {
    check_task("hatch", 0.1, ATTEMPTS - 1);
}

#[test]
fn panel_expert_completes_the_sequence_under_noise() {
    check_task("panel", 0.1, ATTEMPTS - 1);
}

// The free-object tasks run under the same DART noise; generation suspends it while the
// expert settles or releases the object (`Expert::delicate`).

#[test]
fn stow_expert_stows_the_cube_under_noise() {
    check_task("stow", 0.1, ATTEMPTS - 1);
}

#[test]
fn cap_expert_seats_the_lid_under_noise() {
    check_task("cap", 0.1, ATTEMPTS - 1);
}

#[test]
fn drawer_expert_opens_stows_and_shuts_under_noise() {
    check_task("drawer", 0.1, ATTEMPTS - 1);
}

#[test]
fn free_object_experts_also_work_on_clean_actions() {
    for task in ["stow", "cap", "drawer"] {
        check_task(task, 0.0, ATTEMPTS - 1);
    }
}

#[test]
fn modes_differ_across_seeds() {
    for task in sim::TASK_NAMES {
        let cfg = GenConfig::new(task);
        let modes: BTreeSet<&str> = (0..10)
            .map(|i| {
                let mut env = sim::Env::new(task, sim::Params::default()).expect("env");
                let seed = expert::generate::attempt_seed(cfg.seed, i);
                let obs = env.reset(seed);
                let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
                let mut ex = expert::make_expert(task).expect("expert");
                ex.reset(&env, &obs, &mut rng);
                ex.mode()
            })
            .collect();
        assert!(
            modes.len() >= 2,
            "{task}: one mode over 10 seeds: {modes:?}"
        );
    }
}

#[test]
fn a_mode_restriction_draws_only_the_named_modes_and_refuses_unknown_names() {
    for task in sim::TASK_NAMES {
        let names = expert::make_expert(task).expect("expert").mode_names();
        // The last mode alone, then the first and last together.
        for keep in [
            vec![names[names.len() - 1]],
            vec![names[0], names[names.len() - 1]],
        ] {
            let drawn: BTreeSet<&str> = (0..12)
                .map(|i| {
                    let mut env = sim::Env::new(task, sim::Params::default()).expect("env");
                    let obs = env.reset(i);
                    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(i);
                    let mut ex = expert::make_expert(task).expect("expert");
                    let owned: Vec<String> = keep.iter().map(|m| (*m).to_owned()).collect();
                    ex.restrict_modes(&owned).expect("known modes");
                    ex.reset(&env, &obs, &mut rng);
                    ex.mode()
                })
                .collect();
            let want: BTreeSet<&str> = keep.iter().copied().collect();
            assert_eq!(drawn, want, "{task}: modes drawn under {keep:?}");
        }
        let mut ex = expert::make_expert(task).expect("expert");
        let err = ex
            .restrict_modes(&["sideways".to_owned()])
            .expect_err("unknown mode refused");
        let msg = err.to_string();
        assert!(msg.contains("sideways") && msg.contains(names[0]), "{msg}");
        assert!(
            ex.restrict_modes(&[]).is_err(),
            "{task}: empty list refused"
        );
    }
    // Through generation: an unknown name fails before any attempt runs.
    let mut cfg = GenConfig::new("cap");
    cfg.episodes = 1;
    cfg.modes = vec!["nowhere".to_owned()];
    assert!(expert::generate(&cfg, &|_, _| {}).is_err());
}

#[test]
fn a_release_noise_outside_zero_to_one_is_refused_by_name() {
    for bad in [f32::NAN, -0.1, 1.5] {
        let mut cfg = GenConfig::new("cap");
        cfg.episodes = 1;
        cfg.release_noise = bad;
        let err = expert::generate(&cfg, &|_, _| {}).expect_err("refused");
        assert!(err.to_string().contains("release noise"), "{bad}: {err}");
    }
}

#[test]
fn same_seed_gives_identical_actions() {
    for task in ["hatch", "cap"] {
        let mut cfg = GenConfig::new(task);
        cfg.max_episode_steps = Some(80);
        let a = run_attempt(&cfg, 3).expect("attempt");
        let b = run_attempt(&cfg, 3).expect("attempt");
        assert_eq!(a.mode, b.mode);
        assert_eq!(a.episode.actions.len(), b.episode.actions.len());
        for (x, y) in a.episode.actions.iter().zip(&b.episode.actions) {
            let bits = |v: &Vec<f32>| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(x), bits(y), "{task}: actions differ");
        }
    }
}
