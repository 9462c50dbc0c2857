//! Task II, `stow`: catch a drifting, tumbling cube and leave it at rest inside an open
//! container fixed to the cabin.
//!
//! What it is for: the scene (a 4 cm, 0.2 kg cube (its 6.9 cm body diagonal fits the 8 cm finger gap in any orientation) drifting at 0.5–2 cm/s and tumbling at
//! 0.1–0.5 rad/s; an open box with interior 0.10 (depth, x) × 0.18 × 0.16 m whose opening
//! faces the arm), the reset distribution, observation, reward and success. What it is not
//! for: how to catch the cube.
//!
//! Stages: 0 intercept/reach → 1 grasp → 2 carry to the opening → 3 inside (release and
//! retreat). Success, held for 5 consecutive control steps: cube centre inside the
//! interior, no robot collider touching it, gripper open (both fingers ≥ 0.03 m) and cube
//! speed relative to the container < 1 cm/s.
//!
//! Observation (obs_dim 30 = 9 robot + 21): cube position 3, quaternion 4, linear velocity
//! 3, angular velocity 3, eef − cube 3, cube − container opening 3, pinched flag 1 (both
//! pads touch the cube), inside flag 1.
//!
//! Reward: 0.25·reach(eef, cube) + 0.15·pinched + 0.3·pinched·(1 − tanh(5·d(cube, goal)))
//! + 0.25·inside, below 0.95 without success; goal = 3 cm inside the opening.
//!
//! Reset: cube at (0.34, 0.12, 0.40) m ± 3 cm per axis with a random orientation; the
//! container's interior centre at (0.10, −0.20, 0.36) m ± 1 cm.

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::parts::{FreeObject, Hold, inside, jittered, open_box, place_stage};
use super::{Task, push_vec, reach};
use crate::world::Cabin;

/// Interior half extents of the container (depth, width, height), m.
pub const INNER: [f32; 3] = [0.05, 0.09, 0.08];
/// Relative speed below which the cube counts as at rest, m/s.
pub const REST_SPEED: f32 = 0.01;

/// State of the stow task.
#[derive(Debug, Default)]
pub(crate) struct Stow {
    cube: FreeObject,
    container: Pose,
    pinched: bool,
    inside: bool,
    hold: Hold,
}

impl Stow {
    /// Centre of the container's opening (cabin frame).
    fn opening(&self) -> Vector {
        self.container
            .transform_point(Vector::new(INNER[0], 0.0, 0.0))
    }
    /// Where the cube should go: 3 cm inside the opening.
    fn goal(&self) -> Vector {
        self.container
            .transform_point(Vector::new(INNER[0] - 0.03, 0.0, 0.0))
    }
}

impl Task for Stow {
    fn name(&self) -> &'static str {
        "stow"
    }
    fn object_obs_dim(&self) -> usize {
        21
    }
    fn max_episode_steps(&self) -> usize {
        400
    }

    fn build(&mut self, cabin: &mut Cabin, rng: &mut ChaCha8Rng) {
        *self = Self::default();
        let c = jittered(rng, [0.10, -0.20, 0.36], [0.01; 3]);
        self.container = Pose::from_translation(c);
        open_box(cabin, self.container, Vector::from(INNER), 0.01);
        self.cube = FreeObject::cube(cabin, rng, [0.34, 0.12, 0.40]);
    }

    fn update(&mut self, cabin: &Cabin) {
        if self.cube.body().is_none() {
            return;
        }
        self.pinched = self.cube.pinched(cabin);
        let p = self.cube.position(cabin);
        self.inside = inside(&self.container, Vector::from(INNER), p);
        let at_rest = self.cube.velocity(cabin).0.length() < REST_SPEED;
        self.hold
            .count(self.inside && at_rest && self.cube.released(cabin));
    }

    fn observe(&self, cabin: &Cabin, out: &mut Vec<f32>) {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let pose = self.cube.pose(cabin);
        self.cube.push_motion(cabin, out);
        push_vec(out, ee - pose.translation);
        push_vec(out, pose.translation - self.opening());
        out.push(f32::from(u8::from(self.pinched)));
        out.push(f32::from(u8::from(self.inside)));
    }

    fn shaped_reward(&self, cabin: &Cabin) -> f32 {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let p = self.cube.pose(cabin).translation;
        let pinched = f32::from(u8::from(self.pinched));
        0.25 * reach((ee - p).length())
            + 0.15 * pinched
            + 0.3 * pinched * (1.0 - (5.0 * (p - self.goal()).length()).tanh())
            + 0.25 * f32::from(u8::from(self.inside))
    }

    fn success(&self) -> bool {
        self.hold.done()
    }

    fn stage(&self) -> u32 {
        place_stage(self.pinched, self.inside)
    }

    fn object_pose(&self, cabin: &Cabin) -> Pose {
        self.cube.pose(cabin)
    }

    fn free_object(&self) -> Option<&FreeObject> {
        Some(&self.cube)
    }
}
