//! Task IV, `panel`: press the green button, then the red one, then pull the plug.
//!
//! What it is for: the scene (a wall panel whose face is at x ≈ 0.12 m with two
//! spring-return push buttons — prismatic along −x, travel 0.01 m, spring 200 N/m,
//! activation at 0.006 m — and a plug in a socket, prismatic along +x, travel 0.04 m,
//! held by a 6 N detent for its first 0.01 m and then sliding against 0.3 N of friction),
//! the latched progress flags, observation, reward and success. What it is not for: the
//! order in which to do things — the flags only latch in the right order.
//!
//! Flags: green done (green depth ≥ 0.006); red done (red depth ≥ 0.006 after green);
//! plug out (plug travel ≥ 0.03 after red). Success: red done and plug travel ≥ 0.03.
//!
//! Stages: 0 press green → 1 press red → 2 pull the plug.
//!
//! Observation (obs_dim 33 = 9 robot + 24): green cap position 3, red cap position 3,
//! plug head position 3, eef − green 3, eef − red 3, eef − plug 3, green depth 1, red
//! depth 1, plug travel 1, flags green/red/plug 3 (0 or 1).
//!
//! Reward: stage 0: 0.15·reach(green); stage 1: 0.25 + 0.15·reach(red); stage 2: 0.5 +
//! 0.15·reach(plug) + 0.3·min(travel/0.03, 1) — below 0.95 without success.
//!
//! Reset: panel centre (0.12, 0, 0.40) m jittered by ±1 cm in x and ±3 cm in y and z.

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::parts::{Detent, body_pose, body_position, jittered};
use super::{Task, push_vec, reach};
use crate::world::{Cabin, joint_coord};

/// Button depth that activates it, m.
pub const ACTIVATION: f32 = 0.006;
/// Button travel, m.
const TRAVEL: f32 = 0.01;
/// Plug travel that counts as pulled out, m.
pub const PLUG_OUT: f32 = 0.03;
const PLUG_MAX: f32 = 0.04;
const DETENT_TRAVEL: f32 = 0.01;
const DETENT_FORCE: f32 = 6.0;
const PLUG_FRICTION: f32 = 0.3;
const SPRING: f32 = 200.0;
/// Density of caps and plug, kg/m³ (≈ 45 g each): light parts make soft contacts.
const PART_DENSITY: f32 = 2000.0;
/// Cap half extents (x, y, z), m; the cap's front face is `CAP[0]` in front of its centre.
const CAP: [f32; 3] = [0.012, 0.015, 0.015];
/// Plug head half extents, m.
const PLUG: [f32; 3] = [0.02, 0.012, 0.012];

/// State of the panel task.
#[derive(Debug, Default)]
pub(crate) struct Panel {
    joints: Vec<MultibodyJointHandle>,
    bodies: Vec<RigidBodyHandle>,
    plug_collider: Option<ColliderHandle>,
    detent: Detent,
    depth: [f32; 2],
    plug: f32,
    flags: [bool; 3],
}

impl Panel {
    fn pos(&self, cabin: &Cabin, i: usize) -> Vector {
        body_position(cabin, self.bodies.get(i).copied())
    }
    fn read(&self, cabin: &Cabin) -> ([f32; 2], f32) {
        let c = |i: usize| {
            self.joints
                .get(i)
                .map_or(0.0, |h| joint_coord(&cabin.world, *h, 0))
        };
        ([c(0), c(1)], c(2))
    }
}

impl Task for Panel {
    fn name(&self) -> &'static str {
        "panel"
    }
    fn object_obs_dim(&self) -> usize {
        24
    }
    fn max_episode_steps(&self) -> usize {
        400
    }

    fn build(&mut self, cabin: &mut Cabin, rng: &mut ChaCha8Rng) {
        *self = Self {
            detent: Detent::new(DETENT_TRAVEL, DETENT_FORCE, PLUG_FRICTION),
            ..Self::default()
        };
        let centre = jittered(rng, [0.12, 0.0, 0.40], [0.01, 0.03, 0.03]);
        let plate = cabin.add_fixed(Pose::from_translation(centre));
        cabin.add_part(
            plate,
            Pose::from_translation(Vector::new(-0.01, 0.0, 0.0)),
            Vector::new(0.01, 0.2, 0.1),
            0.0,
        );
        // Buttons press toward −x: their joint axis is −x so the coordinate is the depth.
        let minus_x = Pose::from_rotation(Rotation::from_rotation_z(std::f32::consts::PI));
        let slots = [
            (Vector::new(CAP[0], 0.1, 0.0), true),
            (Vector::new(CAP[0], 0.0, 0.0), true),
            (Vector::new(PLUG[0], -0.1, 0.0), false),
        ];
        for (offset, is_button) in slots {
            let body = cabin.world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::from_translation(centre + offset))
                    .can_sleep(false),
            );
            let half = if is_button { CAP } else { PLUG };
            let col = cabin.add_part(body, Pose::IDENTITY, Vector::from(half), PART_DENSITY);
            if !is_button {
                self.plug_collider = Some(col);
            }
            let joint = if is_button {
                GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                    .local_frame1(Pose::from_translation(offset) * minus_x)
                    .local_frame2(minus_x)
                    .limits(JointAxis::LinX, [0.0, TRAVEL])
                    .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                    .motor_position(JointAxis::LinX, 0.0, SPRING, 5.0)
                    .build()
            } else {
                self.detent
                    .motor(
                        GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                            .local_frame1(Pose::from_translation(offset))
                            .local_frame2(Pose::IDENTITY)
                            .limits(JointAxis::LinX, [0.0, PLUG_MAX]),
                    )
                    .build()
            };
            let h = cabin
                .world
                .insert_multibody_joint(plate, body, joint)
                .expect("panel parts attach to the fixed plate");
            self.joints.push(h);
            self.bodies.push(body);
        }
        cabin.disable_self_contacts(self.joints[0]);
    }

    fn substep(&mut self, cabin: &mut Cabin) {
        if let Some(&plug) = self.joints.get(2) {
            self.detent.substep(cabin, plug);
        }
    }

    fn update(&mut self, cabin: &Cabin) {
        let (depth, plug) = self.read(cabin);
        self.depth = depth;
        self.plug = plug;
        if depth[0] >= ACTIVATION {
            self.flags[0] = true;
        }
        if self.flags[0] && depth[1] >= ACTIVATION {
            self.flags[1] = true;
        }
        if self.flags[1] && plug >= PLUG_OUT {
            self.flags[2] = true;
        }
    }

    fn observe(&self, cabin: &Cabin, out: &mut Vec<f32>) {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let p: Vec<Vector> = (0..3).map(|i| self.pos(cabin, i)).collect();
        for v in &p {
            push_vec(out, *v);
        }
        for v in &p {
            push_vec(out, ee - *v);
        }
        out.extend_from_slice(&[self.depth[0], self.depth[1], self.plug]);
        out.extend(self.flags.iter().map(|f| f32::from(u8::from(*f))));
    }

    fn shaped_reward(&self, cabin: &Cabin) -> f32 {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let d = |i: usize| (ee - self.pos(cabin, i)).length();
        match self.stage() {
            0 => 0.15 * reach(d(0)),
            1 => 0.25 + 0.15 * reach(d(1)),
            _ => 0.5 + 0.15 * reach(d(2)) + 0.3 * (self.plug / PLUG_OUT).clamp(0.0, 1.0),
        }
    }

    fn success(&self) -> bool {
        self.flags[1] && self.plug >= PLUG_OUT
    }

    fn stage(&self) -> u32 {
        u32::from(self.flags[0]) + u32::from(self.flags[1])
    }

    fn object_pose(&self, cabin: &Cabin) -> Pose {
        body_pose(cabin, self.bodies.get(2).copied())
    }

    fn graspable(&self) -> Vec<(RigidBodyHandle, ColliderHandle)> {
        self.bodies
            .get(2)
            .copied()
            .zip(self.plug_collider)
            .into_iter()
            .collect()
    }
}
