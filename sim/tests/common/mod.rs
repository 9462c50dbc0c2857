//! Helpers shared by the integration tests: small proportional laws that scripted action
//! sequences use. They read the observation (state-sufficient) and drive the env only
//! through `step(&action)`.
#![allow(dead_code)]

use rapier3d::prelude::*;
use sim::{Env, Step};

/// Position part of an action that moves the eef toward `target` (m).
pub(crate) fn toward(ee: Vector, target: Vector, gain: f32) -> [f32; 3] {
    let d = (target - ee) * (gain / 0.05);
    [d.x, d.y, d.z]
}

/// Reads a 3-vector from an observation.
pub(crate) fn v3(obs: &[f32], i: usize) -> Vector {
    Vector::new(obs[i], obs[i + 1], obs[i + 2])
}

/// Reads the eef orientation from an observation.
pub(crate) fn quat(obs: &[f32]) -> Rotation {
    Rotation::from_xyzw(obs[3], obs[4], obs[5], obs[6])
}

/// Rotation part of an action that turns the eef toward `target`.
pub(crate) fn turn_toward(current: Rotation, target: Rotation, gain: f32) -> [f32; 3] {
    let r = sim::controller::rotation_vector(target * current.inverse()) * (gain / 0.5);
    [r.x, r.y, r.z]
}

/// Assembles an action.
pub(crate) fn action(p: [f32; 3], r: [f32; 3], grip: f32) -> [f32; 7] {
    [p[0], p[1], p[2], r[0], r[1], r[2], grip]
}

/// Steps and checks the reward convention on the way.
pub(crate) fn step(env: &mut Env, a: &[f32; 7]) -> Step {
    let s = env.step(a).expect("valid action");
    assert!(
        (0.0..=1.0).contains(&s.reward),
        "reward {} outside [0, 1]",
        s.reward
    );
    if s.success {
        assert_eq!(
            s.reward.to_bits(),
            1.0f32.to_bits(),
            "reward must be exactly 1 on success"
        );
    } else {
        assert!(
            s.reward < 1.0,
            "reward {} reached 1 without success",
            s.reward
        );
    }
    s
}
