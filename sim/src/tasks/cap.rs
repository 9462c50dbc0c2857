//! Task III, `cap`: catch a drifting lid and seat it on a container fixed to the cabin.
//!
//! What it is for: the scene (a 0.1 kg lid — a 0.09 × 0.09 × 0.01 m plate with a
//! 0.066 m square lip underneath that fits the 0.07 m square mouth with 2 mm clearance a
//! side, and a 4 cm knob on top to grasp it by — drifting at 0.5–2 cm/s and turning at
//! 0.05–0.15 rad/s; an open container whose mouth faces the arm), the reset distribution,
//! observation, reward and success. What it is not for: how to seat the lid.
//!
//! Stages: 0 intercept/reach the knob → 1 grasp → 2 align above the mouth and descend →
//! 3 seated (release). Success, held for 5 consecutive control steps: lid centre within
//! 5 mm of the mouth axis, tilt ≤ 5°, plate resting on the rim (height within 3 mm),
//! gripper open and no robot contact with the lid.
//!
//! Observation (obs_dim 34 = 9 robot + 25): lid position 3, quaternion 4, linear velocity
//! 3, angular velocity 3, eef − knob 3, lid − seat 3 (seat = where a seated lid's centre
//! is), mouth orientation relative to the lid as a quaternion 4, pinched flag 1 (both
//! pads squeeze the knob), seated flag 1 (the geometric part of the predicate).
//!
//! Reward: 0.2·reach(eef, knob) + 0.15·pinched + 0.3·pinched·(1 − tanh(10·d(lid, seat)))
//! + 0.1·pinched·(1 − tilt/π) + 0.2·seated, below 0.95 without success.
//!
//! Reset: lid at (0.34, 0.12, 0.40) m ± 3 cm, knob toward +x tilted by up to 10°; the
//! container's interior centre at (0.10, −0.15, 0.40) m ± 1 cm.

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::parts::{
    FreeObject, Hold, free_pose, jittered, open_box, place_stage, set_drift_tumbling,
};
use super::{Task, push_quat, push_vec, reach};
use crate::world::Cabin;

const PLATE: [f32; 3] = [0.005, 0.045, 0.045];
const LIP: [f32; 3] = [0.005, 0.033, 0.033];
const KNOB: [f32; 3] = [0.02, 0.012, 0.012];
const LID_MASS: f32 = 0.1;
/// Interior half extents of the container, m (mouth 0.07 × 0.07).
const INNER: [f32; 3] = [0.04, 0.035, 0.035];
/// Lateral offset allowed when seated, m.
pub const MAX_OFFSET: f32 = 0.005;
/// Tilt allowed when seated, rad (5°).
pub const MAX_TILT: f32 = 5.0 * std::f32::consts::PI / 180.0;
/// Height tolerance of the seated plate, m.
pub const MAX_HEIGHT: f32 = 0.003;
/// Tumble rate range of the lid at reset, rad/s.
const LID_TUMBLE: [f32; 2] = [0.05, 0.15];

/// State of the cap task.
#[derive(Debug, Default)]
pub(crate) struct Cap {
    /// The lid, held by its knob.
    lid: FreeObject,
    container: Pose,
    pinched: bool,
    seated: bool,
    tilt: f32,
    hold: Hold,
}

impl Cap {
    /// Where a seated lid's centre is: plate resting on the rim.
    fn seat(&self) -> Vector {
        self.container
            .transform_point(Vector::new(INNER[0] + PLATE[0], 0.0, 0.0))
    }
    fn knob_pos(&self, cabin: &Cabin) -> Vector {
        self.lid
            .pose(cabin)
            .transform_point(Vector::new(PLATE[0] + KNOB[0], 0.0, 0.0))
    }
}

impl Task for Cap {
    fn name(&self) -> &'static str {
        "cap"
    }
    fn object_obs_dim(&self) -> usize {
        25
    }
    fn max_episode_steps(&self) -> usize {
        400
    }

    fn build(&mut self, cabin: &mut Cabin, rng: &mut ChaCha8Rng) {
        *self = Self::default();
        let c = jittered(rng, [0.10, -0.15, 0.40], [0.01; 3]);
        self.container = Pose::from_translation(c);
        open_box(cabin, self.container, Vector::from(INNER), 0.01);
        let pose = free_pose(rng, [0.34, 0.12, 0.40], 0.03, 10f32.to_radians());
        let lid = cabin
            .world
            .insert_body(RigidBodyBuilder::dynamic().pose(pose).can_sleep(false));
        let volume = |h: [f32; 3]| 8.0 * h[0] * h[1] * h[2];
        let density = LID_MASS / (volume(PLATE) + volume(LIP) + volume(KNOB));
        let plate = cabin.add_part(lid, Pose::IDENTITY, Vector::from(PLATE), density);
        let lip = cabin.add_part(
            lid,
            Pose::from_translation(Vector::new(-PLATE[0] - LIP[0], 0.0, 0.0)),
            Vector::from(LIP),
            density,
        );
        let knob = cabin.add_part(
            lid,
            Pose::from_translation(Vector::new(PLATE[0] + KNOB[0], 0.0, 0.0)),
            Vector::from(KNOB),
            density,
        );
        set_drift_tumbling(cabin, lid, rng, LID_TUMBLE);
        self.lid = FreeObject::new(lid, knob, vec![plate, lip, knob]);
    }

    fn update(&mut self, cabin: &Cabin) {
        if self.lid.body().is_none() {
            return;
        }
        self.pinched = self.lid.pinched(cabin);
        let pose = self.lid.pose(cabin);
        let local = self.container.inverse_transform_point(pose.translation);
        let axis = pose.rotation * Vector::X;
        let mouth_axis = self.container.rotation * Vector::X;
        self.tilt = axis.dot(mouth_axis).clamp(-1.0, 1.0).acos();
        let offset = Vector::new(0.0, local.y, local.z).length();
        let height = (local.x - (INNER[0] + PLATE[0])).abs();
        self.seated = offset <= MAX_OFFSET && self.tilt <= MAX_TILT && height <= MAX_HEIGHT;
        self.hold.count(self.seated && self.lid.released(cabin));
    }

    fn observe(&self, cabin: &Cabin, out: &mut Vec<f32>) {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let pose = self.lid.pose(cabin);
        self.lid.push_motion(cabin, out);
        push_vec(out, ee - self.knob_pos(cabin));
        push_vec(out, pose.translation - self.seat());
        push_quat(out, pose.rotation.inverse() * self.container.rotation);
        out.push(f32::from(u8::from(self.pinched)));
        out.push(f32::from(u8::from(self.seated)));
    }

    fn shaped_reward(&self, cabin: &Cabin) -> f32 {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let pinched = f32::from(u8::from(self.pinched));
        let d = (self.lid.pose(cabin).translation - self.seat()).length();
        0.2 * reach((ee - self.knob_pos(cabin)).length())
            + 0.15 * pinched
            + 0.3 * pinched * (1.0 - (10.0 * d).tanh())
            + 0.1 * pinched * (1.0 - self.tilt / std::f32::consts::PI)
            + 0.2 * f32::from(u8::from(self.seated))
    }

    fn success(&self) -> bool {
        self.hold.done()
    }

    fn stage(&self) -> u32 {
        place_stage(self.pinched, self.seated)
    }

    fn object_pose(&self, cabin: &Cabin) -> Pose {
        self.lid.pose(cabin)
    }

    fn free_object(&self) -> Option<&FreeObject> {
        Some(&self.lid)
    }
}
