//! Task I, `hatch`: open a latched hatch by turning its handle, then swinging it open.
//!
//! What it is for: the scene (a 0.40 × 0.40 × 0.02 m, 2 kg panel on a revolute hinge along
//! its +y edge, axis +z, limits 0…1.5 rad, and a 0.12 m lever handle on its own revolute
//! joint normal to the panel, limits 0…1.2 rad, with a light return spring), its reset
//! distribution, observation, reward and success. What it is not for: how to open it.
//!
//! Latch: the hinge is held at 0 (limits [0, 0]) until the handle is turned past 0.6 rad;
//! once the hatch has opened past 0.02 rad the bolt is clear and the hinge stays free.
//!
//! Stages: 0 reach the handle → 1 turn the handle past the latch → 2 swing the hatch.
//! Success: hinge angle > 0.3 rad.
//!
//! Observation (obs_dim 23 = 9 robot + 14): hatch centre position 3, handle position 3,
//! eef − hatch 3, eef − handle 3, hinge angle 1, handle angle 1.
//!
//! Reward: 0.25·(1 − tanh(10·d_handle)) + 0.25·min(handle/0.6, 1) + 0.45·min(hinge/0.3, 1),
//! which stays below 0.95 without success; 1 while successful.
//!
//! Reset: hatch centre (0.10, 0, 0.42) m jittered by ±1 cm in x and ±3 cm in y and z.

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::parts::{body_pose, body_position, jittered};
use super::{Task, push_vec, reach};
use crate::world::Cabin;

const HALF: [f32; 3] = [0.01, 0.2, 0.2];
const MASS: f32 = 2.0;
const HINGE_MAX: f32 = 1.5;
const HANDLE_MAX: f32 = 1.2;
/// Handle angle that frees the latch, rad.
pub const LATCH_ANGLE: f32 = 0.6;
/// Hinge angle counted as success, rad.
pub const SUCCESS_ANGLE: f32 = 0.3;
/// Handle pivot in the panel frame, m.
const HANDLE_PIVOT: [f32; 3] = [0.045, -0.13, 0.0];
const HANDLE_SPRING: f32 = 0.3;
const HINGE_FRICTION: f32 = 0.5;

/// State of the hatch task.
#[derive(Debug, Default)]
pub(crate) struct Hatch {
    hinge: Option<MultibodyJointHandle>,
    handle: Option<MultibodyJointHandle>,
    panel_body: Option<RigidBodyHandle>,
    handle_body: Option<RigidBodyHandle>,
    latched: bool,
    hinge_angle: f32,
    handle_angle: f32,
}

fn coord(world: &PhysicsWorld, h: Option<MultibodyJointHandle>, i: usize) -> f32 {
    h.map_or(0.0, |h| crate::world::joint_coord(world, h, i))
}

impl Hatch {
    fn handle_pos(&self, cabin: &Cabin) -> Vector {
        body_position(cabin, self.handle_body)
    }
    fn panel_pos(&self, cabin: &Cabin) -> Vector {
        body_position(cabin, self.panel_body)
    }
}

impl Task for Hatch {
    fn name(&self) -> &'static str {
        "hatch"
    }
    fn object_obs_dim(&self) -> usize {
        14
    }
    fn max_episode_steps(&self) -> usize {
        300
    }

    fn build(&mut self, cabin: &mut Cabin, rng: &mut ChaCha8Rng) {
        *self = Self {
            latched: true,
            ..Self::default()
        };
        let centre = jittered(rng, [0.10, 0.0, 0.42], [0.01, 0.03, 0.03]);
        let hinge_pos = centre + Vector::new(0.0, HALF[1], 0.0);
        let frame = cabin.add_fixed(Pose::from_translation(hinge_pos));
        let panel = cabin.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_translation(centre))
                .can_sleep(false),
        );
        let density = MASS / (8.0 * HALF[0] * HALF[1] * HALF[2]);
        cabin.add_part(panel, Pose::IDENTITY, Vector::from(HALF), density);
        let x_to_z = Pose::from_rotation(Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2));
        let hinge = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(x_to_z)
            .local_frame2(Pose::from_translation(Vector::new(0.0, HALF[1], 0.0)) * x_to_z)
            .limits(JointAxis::AngX, [0.0, 0.0])
            .motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .motor_velocity(JointAxis::AngX, 0.0, 100.0)
            .motor_max_force(JointAxis::AngX, HINGE_FRICTION)
            .build();
        self.hinge = cabin.world.insert_multibody_joint(frame, panel, hinge);
        let pivot = Vector::from(HANDLE_PIVOT);
        let handle = cabin.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_translation(centre + pivot))
                .can_sleep(false),
        );
        cabin.add_part(
            handle,
            Pose::IDENTITY,
            Vector::new(0.012, 0.012, 0.06),
            800.0,
        );
        cabin.add_part(
            handle,
            Pose::from_translation(Vector::new(-0.02, 0.0, 0.0)),
            Vector::new(0.017, 0.008, 0.008),
            800.0,
        );
        let lever = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(Pose::from_translation(pivot))
            .local_frame2(Pose::IDENTITY)
            .limits(JointAxis::AngX, [0.0, HANDLE_MAX])
            .motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .motor_position(JointAxis::AngX, 0.0, HANDLE_SPRING, 0.02)
            .build();
        self.handle = cabin.world.insert_multibody_joint(panel, handle, lever);
        if let Some(hinge) = self.hinge {
            cabin.disable_self_contacts(hinge);
        }
        self.panel_body = Some(panel);
        self.handle_body = Some(handle);
    }

    fn substep(&mut self, cabin: &mut Cabin) {
        let hinge = coord(&cabin.world, self.hinge, 3);
        let handle = coord(&cabin.world, self.handle, 3);
        let latched = handle < LATCH_ANGLE && hinge < 0.02;
        if latched != self.latched {
            self.latched = latched;
            let limits = if latched {
                [0.0, 0.0]
            } else {
                [0.0, HINGE_MAX]
            };
            if let Some(joint) = self.hinge.and_then(|h| cabin.joint_mut(h)) {
                joint.set_limits(JointAxis::AngX, limits);
            }
        }
    }

    fn update(&mut self, cabin: &Cabin) {
        self.hinge_angle = coord(&cabin.world, self.hinge, 3);
        self.handle_angle = coord(&cabin.world, self.handle, 3);
    }

    fn observe(&self, cabin: &Cabin, out: &mut Vec<f32>) {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let panel = self.panel_pos(cabin);
        let handle = self.handle_pos(cabin);
        push_vec(out, panel);
        push_vec(out, handle);
        push_vec(out, ee - panel);
        push_vec(out, ee - handle);
        out.push(self.hinge_angle);
        out.push(self.handle_angle);
    }

    fn shaped_reward(&self, cabin: &Cabin) -> f32 {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let d = (ee - self.handle_pos(cabin)).length();
        0.25 * reach(d)
            + 0.25 * (self.handle_angle / LATCH_ANGLE).clamp(0.0, 1.0)
            + 0.45 * (self.hinge_angle / SUCCESS_ANGLE).clamp(0.0, 1.0)
    }

    fn success(&self) -> bool {
        self.hinge_angle > SUCCESS_ANGLE
    }

    fn stage(&self) -> u32 {
        if self.hinge_angle > 0.02 || !self.latched {
            2
        } else if self.handle_angle > 0.05 {
            1
        } else {
            0
        }
    }

    fn object_pose(&self, cabin: &Cabin) -> Pose {
        body_pose(cabin, self.handle_body)
    }
}
