//! Determinism and basic physics guards: bit-identical replays, golden hashes per task,
//! zero gravity, different seeds giving different resets, and action validation.

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use sim::{Env, Params, SimError, TASK_NAMES};

/// Every task (the golden table below has one entry per task).
fn tasks() -> Vec<&'static str> {
    TASK_NAMES.to_vec()
}

/// FNV-1a over the bit patterns of every observation entry.
fn fnv(hash: &mut u64, obs: &[f32]) {
    for v in obs {
        for b in v.to_bits().to_le_bytes() {
            *hash ^= u64::from(b);
            *hash = hash.wrapping_mul(0x100_0000_01b3);
        }
    }
}

/// Runs `steps` seeded random actions from reset seed `seed`; returns the final
/// observation and the hash of all observations.
fn rollout(task: &str, seed: u64, steps: usize) -> (Vec<f32>, u64) {
    let mut env = Env::new(task, Params::default()).unwrap();
    let mut obs = env.reset(seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xA5A5);
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    fnv(&mut hash, &obs);
    for _ in 0..steps {
        let a: Vec<f32> = (0..7).map(|_| rng.random_range(-1.0..=1.0)).collect();
        obs = env.step(&a).unwrap().obs;
        fnv(&mut hash, &obs);
    }
    (obs, hash)
}

#[test]
fn same_seed_and_actions_give_bit_identical_observations_after_200_steps() {
    for task in tasks() {
        let (a, ha) = rollout(task, 11, 200);
        let (b, hb) = rollout(task, 11, 200);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(&b), "{task}: replay diverged");
        assert_eq!(ha, hb, "{task}: replay hash diverged");
    }
}

/// Golden hashes of `rollout(task, 7, 50)`. Regenerate (after an intended physics change)
/// with `SIM_PRINT_GOLDEN=1 cargo test -p sim --test determinism golden -- --nocapture`.
const GOLDEN: [(&str, u64); 5] = [
    ("hatch", 0xc81e280e0a44d05b),
    ("stow", 0xcf43764269f5abbf),
    ("cap", 0xfaa804d4cf3b8f44),
    ("panel", 0x49dab6829dd12ec6),
    ("drawer", 0xf4226ea6548f597a),
];

#[test]
fn golden_hash_per_task_matches_the_stored_value() {
    let print = std::env::var_os("SIM_PRINT_GOLDEN").is_some();
    for task in tasks() {
        let (_, h) = rollout(task, 7, 50);
        if print {
            println!("(\"{task}\", 0x{h:016x}),");
            continue;
        }
        let want = GOLDEN.iter().find(|(t, _)| *t == task).map(|(_, h)| *h);
        assert_eq!(Some(h), want, "{task}: golden hash changed (0x{h:016x})");
    }
}

#[test]
fn different_seeds_give_different_resets() {
    for task in tasks() {
        let mut env = Env::new(task, Params::default()).unwrap();
        let a = env.reset(1);
        let b = env.reset(2);
        let differ = a
            .iter()
            .zip(&b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count();
        assert!(
            differ > a.len() / 3,
            "{task}: seeds 1 and 2 differ in only {differ} entries"
        );
        let c = env.reset(1);
        assert_eq!(a, c, "{task}: reset is not a function of the seed");
    }
}

#[test]
fn untouched_free_body_keeps_its_momentum_for_10_s() {
    let params = Params::default();
    let mut cabin = sim::world::Cabin::new(&params, &[0.0; 7]);
    let pose = Pose::from_translation(Vector::new(0.5, 1.0, 1.0));
    let (body, _) = cabin.add_free_cuboid(pose, Vector::splat(0.025), 0.2);
    let v0 = Vector::new(0.02, -0.01, 0.015);
    let w0 = Vector::new(0.0, 0.0, 0.3);
    cabin.world.bodies[body].set_linvel(v0, true);
    cabin.world.bodies[body].set_angvel(w0, true);
    let steps = (10.0 / params.dt).round() as usize;
    for _ in 0..steps {
        cabin.physics_step();
    }
    let rb = &cabin.world.bodies[body];
    let v = rb.linvel();
    let w = rb.angvel();
    assert!((v - v0).length() < 1e-6, "linear velocity drifted: {v:?}");
    // The angular rate goes through rapier's per-substep rotation integration in f32: it
    // drifts by 0.04 % over 10 s with 2 solver iterations and 0.18 % with 8 (measured).
    // The bound is 0.1 % for the default parameters.
    assert!(
        (w - w0).length() < 1e-3 * w0.length(),
        "angular velocity drifted: {w:?}"
    );
    let moved = rb.translation() - pose.translation;
    assert!(
        (moved - v0 * 10.0).length() < 1e-3,
        "position {moved:?} != v0·10 s"
    );
}

#[test]
fn bad_actions_are_errors_and_out_of_range_values_are_clipped() {
    let mut env = Env::new("hatch", Params::default()).unwrap();
    assert!(matches!(env.step(&[0.0; 7]), Err(SimError::NotReset)));
    env.reset(0);
    let e = env.step(&[0.0; 6]).unwrap_err();
    assert!(
        matches!(
            e,
            SimError::ActionLength {
                expected: 7,
                got: 6
            }
        ),
        "{e}"
    );
    let e = env
        .step(&[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
        .unwrap_err();
    assert!(e.to_string().contains("entry 1"), "{e}");
    assert!(
        env.step(&[0.0, 0.0, f32::INFINITY, 0.0, 0.0, 0.0, 0.0])
            .is_err()
    );
    // Clipping: 5.0 behaves exactly like 1.0.
    let mut a = Env::new("hatch", Params::default()).unwrap();
    let mut b = Env::new("hatch", Params::default()).unwrap();
    a.reset(4);
    b.reset(4);
    let sa = a.step(&[5.0, 0.0, -9.0, 0.0, 0.0, 0.0, 3.0]).unwrap();
    let sb = b.step(&[1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]).unwrap();
    assert_eq!(sa.obs, sb.obs);
}

#[test]
fn unknown_task_name_lists_the_valid_names() {
    let e = Env::new("door", Params::default()).unwrap_err();
    let msg = e.to_string();
    for name in TASK_NAMES {
        assert!(msg.contains(name), "{msg}");
    }
    assert!(msg.contains("door"));
}
