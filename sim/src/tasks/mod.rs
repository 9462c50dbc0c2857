//! The five cabin tasks behind one internal trait, and the public [`TaskSpec`].
//!
//! What it is for: the shape every task shares — scene building with a seeded reset
//! distribution, per-physics-step mechanisms (latches, detents), the object part of the
//! observation, the staged shaped reward and the success predicate — and lookup by name.
//! What it is not for: the robot part of the observation and the episode bookkeeping,
//! which [`crate::env::Env`] owns.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};
use crate::world::Cabin;

pub mod cap;
pub mod drawer;
pub mod hatch;
pub mod panel;
pub mod parts;
pub mod stow;

/// Length of the robot part of every observation: eef position 3, quaternion 4, fingers 2.
pub const ROBOT_OBS: usize = 9;
/// Action length of every task.
pub const ACTION_DIM: usize = 7;
/// Consecutive control steps a "seated"/"at rest" predicate must hold to count.
pub const HOLD_STEPS: u32 = 5;

/// What a policy needs to know about a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSpec {
    /// Task name, one of [`crate::TASK_NAMES`].
    pub name: String,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length (7).
    pub action_dim: usize,
    /// Episode length in control steps.
    pub max_episode_steps: usize,
    /// Control period, s.
    pub control_dt: f32,
}

/// The internal interface each task implements.
pub(crate) trait Task: Send + std::fmt::Debug {
    /// Task name.
    fn name(&self) -> &'static str;
    /// Length of the object part of the observation.
    fn object_obs_dim(&self) -> usize;
    /// Default episode length, control steps.
    fn max_episode_steps(&self) -> usize;
    /// Adds the scene objects to a fresh cabin, drawing the reset from `rng`.
    fn build(&mut self, cabin: &mut Cabin, rng: &mut ChaCha8Rng);
    /// Called before every physics step (latches, detents, springs).
    fn substep(&mut self, _cabin: &mut Cabin) {}
    /// Called after every control step: updates stage flags and hold counters.
    fn update(&mut self, cabin: &Cabin);
    /// Appends the object features to `out`.
    fn observe(&self, cabin: &Cabin, out: &mut Vec<f32>);
    /// Shaped stage reward in [0, 1) (the env returns 1 while the task succeeds).
    fn shaped_reward(&self, cabin: &Cabin) -> f32;
    /// The success predicate (after `update`).
    fn success(&self) -> bool;
    /// Current stage index (0-based), for info and plots.
    fn stage(&self) -> u32;
    /// Pose of the main object, for recording and plots.
    fn object_pose(&self, cabin: &Cabin) -> Pose;
    /// The free object to catch, if the task has one.
    fn free_object(&self) -> Option<&parts::FreeObject> {
        None
    }
    /// Free bodies that seeded disturbances may push (by default the free object's).
    fn free_bodies(&self) -> Vec<RigidBodyHandle> {
        self.free_object()
            .map_or_else(Vec::new, parts::FreeObject::free_bodies)
    }
    /// Bodies (with the collider to pinch) the grasp-stabilising constraint may hold (by
    /// default the free object).
    fn graspable(&self) -> Vec<(RigidBodyHandle, ColliderHandle)> {
        self.free_object()
            .map_or_else(Vec::new, parts::FreeObject::graspable)
    }
}

/// Builds a task by name.
pub(crate) fn make(name: &str) -> Result<Box<dyn Task>> {
    match name {
        "drawer" => Ok(Box::new(drawer::Drawer::default())),
        "hatch" => Ok(Box::new(hatch::Hatch::default())),
        "cap" => Ok(Box::new(cap::Cap::default())),
        "panel" => Ok(Box::new(panel::Panel::default())),
        "stow" => Ok(Box::new(stow::Stow::default())),
        _ => Err(SimError::UnknownTask {
            name: name.to_owned(),
        }),
    }
}

/// Position of task `name` in [`crate::TASK_NAMES`] (0 = `hatch` … 4 = `drawer`): the task
/// id callers store, for example in an exported model's header. An unknown name is
/// [`SimError::UnknownTask`].
pub fn task_index(name: &str) -> Result<usize> {
    crate::TASK_NAMES
        .iter()
        .position(|t| *t == name)
        .ok_or_else(|| SimError::UnknownTask {
            name: name.to_owned(),
        })
}

/// Uniform sample in [-r, r].
pub(crate) fn jitter(rng: &mut ChaCha8Rng, r: f32) -> f32 {
    rng.random_range(-r..=r)
}

/// A random unit vector.
pub(crate) fn random_direction(rng: &mut ChaCha8Rng) -> Vector {
    loop {
        let v = Vector::new(jitter(rng, 1.0), jitter(rng, 1.0), jitter(rng, 1.0));
        let n = v.length();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// Reach shaping term robosuite uses: 1 − tanh(10·d).
pub(crate) fn reach(d: f32) -> f32 {
    1.0 - (10.0 * d).tanh()
}

/// Appends a vector to an observation.
pub(crate) fn push_vec(out: &mut Vec<f32>, v: Vector) {
    out.extend_from_slice(&[v.x, v.y, v.z]);
}

/// Appends a quaternion (x, y, z, w) with w ≥ 0 to an observation.
pub(crate) fn push_quat(out: &mut Vec<f32>, q: Rotation) {
    let q = if q.w < 0.0 { -q } else { q };
    out.extend_from_slice(&[q.x, q.y, q.z, q.w]);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_index_follows_task_names_and_rejects_unknown_names() {
        for (i, name) in crate::TASK_NAMES.iter().enumerate() {
            assert_eq!(task_index(name).unwrap(), i);
            assert_eq!(make(name).unwrap().name(), *name);
        }
        assert_eq!(task_index("cap").unwrap(), 2);
        for bad in ["", "Cap", "cap ", "rocket"] {
            match task_index(bad) {
                Err(SimError::UnknownTask { name }) => assert_eq!(name, bad),
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }
}
