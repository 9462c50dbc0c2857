//! Task V, `drawer`: open a drawer, stow a tumbling cube in it and close it again.
//!
//! What it is for: the scene (a wall cabinet whose drawer — an open box with interior
//! 0.08 (depth, x) × 0.20 (y) × 0.16 (z) m, 1 kg, opening toward the arm — slides along +y
//! on a prismatic joint with travel 0…0.25 m, held shut by a 3 N detent for its first
//! centimetre and then sliding against 0.5 N of friction; a fixed cover over the closed
//! drawer keeps its interior shut; a handle bar stands on the drawer's +y end; a 4 cm,
//! 0.2 kg cube drifts and tumbles nearby), the reset distribution, observation, reward and
//! success. What it is not for: the order of the stages.
//!
//! Stages: 0 open the drawer (opening ≥ 0.15 m latches "opened") → 1 catch the cube and
//! place it in → 2 cube inside, push the drawer shut. Success, held for 5 consecutive
//! control steps: cube centre inside the drawer interior and drawer opening < 0.01 m.
//! Longest horizon of the five tasks: 600 control steps by default.
//!
//! Observation (obs_dim 30 = 9 robot + 21): drawer opening 1, handle position 3, eef −
//! handle 3, cube position 3, eef − cube 3, cube − drawer interior centre 3, cube linear
//! velocity 3, opened flag 1, cube-inside flag 1.
//!
//! Reward: stage 0: 0.15·reach(handle) + 0.15·min(opening/0.15, 1); stage 1: 0.3 +
//! 0.1·reach(cube) + 0.1·pinched + 0.15·pinched·(1 − tanh(5·d(cube, goal))); stage 2:
//! 0.65 + 0.1·reach(handle) + 0.2·(1 − opening/0.25) — below 0.95 without success.
//!
//! Reset: closed drawer interior centre (0.10, −0.20, 0.33) m ± 1 cm; cube at
//! (0.32, 0.02, 0.56) m ± 3 cm (clear of the arm while it opens the drawer), random orientation, drift and tumble as in `stow`.

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::parts::{Detent, FreeObject, Hold, body_pose, box_plates, inside, jittered};
use super::{Task, push_vec, reach};
use crate::world::{Cabin, joint_coord};

/// Interior half extents of the drawer (depth, width, height), m.
const INNER: [f32; 3] = [0.04, 0.10, 0.08];
const WALL: f32 = 0.01;
const DRAWER_MASS: f32 = 1.0;
const TRAVEL: f32 = 0.25;
/// Opening that latches the "opened" stage, m.
pub const OPENED: f32 = 0.15;
/// Opening below which the drawer counts as closed, m.
pub const CLOSED: f32 = 0.01;
const DETENT_TRAVEL: f32 = 0.01;
const DETENT_FORCE: f32 = 3.0;
const SLIDE_FRICTION: f32 = 0.5;
/// Handle bar half extents and its centre in the drawer frame, m.
const HANDLE: [f32; 3] = [0.03, 0.01, 0.04];
const HANDLE_AT: [f32; 3] = [INNER[0] + 0.03, INNER[1] + 0.5 * WALL, 0.0];

/// State of the drawer task.
#[derive(Debug, Default)]
pub(crate) struct Drawer {
    slide: Option<MultibodyJointHandle>,
    drawer: Option<RigidBodyHandle>,
    cube: FreeObject,
    handle: Option<ColliderHandle>,
    detent: Detent,
    opening: f32,
    opened: bool,
    inside: bool,
    pinched: bool,
    hold: Hold,
}

impl Drawer {
    fn drawer_pose(&self, cabin: &Cabin) -> Pose {
        body_pose(cabin, self.drawer)
    }
    fn handle_pos(&self, cabin: &Cabin) -> Vector {
        self.drawer_pose(cabin)
            .transform_point(Vector::from(HANDLE_AT))
    }
    fn cube_pos(&self, cabin: &Cabin) -> Vector {
        self.cube.position(cabin)
    }
}

impl Task for Drawer {
    fn name(&self) -> &'static str {
        "drawer"
    }
    fn object_obs_dim(&self) -> usize {
        21
    }
    fn max_episode_steps(&self) -> usize {
        600
    }

    fn build(&mut self, cabin: &mut Cabin, rng: &mut ChaCha8Rng) {
        *self = Self {
            detent: Detent::new(DETENT_TRAVEL, DETENT_FORCE, SLIDE_FRICTION),
            ..Self::default()
        };
        let c = jittered(rng, [0.10, -0.20, 0.33], [0.01; 3]);
        let cabinet = cabin.add_fixed(Pose::from_translation(c));
        // Cover over the closed drawer, 2 mm above its rim, leaving the handle free.
        let cover_half = Vector::new(
            0.005,
            0.5 * (INNER[1] + WALL + 0.02 + INNER[1] - 0.015),
            INNER[2] + WALL,
        );
        let cover_y = -(INNER[1] + WALL + 0.02) + cover_half.y;
        cabin.add_part(
            cabinet,
            Pose::from_translation(Vector::new(INNER[0] + 0.002 + cover_half.x, cover_y, 0.0)),
            cover_half,
            0.0,
        );
        let drawer = cabin.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_translation(c))
                .can_sleep(false),
        );
        let plate_volume = 2.0 * WALL * (INNER[1] + WALL) * 2.0 * (INNER[2] + WALL);
        let density = DRAWER_MASS / (5.0 * plate_volume);
        box_plates(cabin, drawer, Vector::from(INNER), WALL, density);
        self.handle = Some(cabin.add_part(
            drawer,
            Pose::from_translation(Vector::from(HANDLE_AT)),
            Vector::from(HANDLE),
            density,
        ));
        // Slide along +y: the joint's x axis is turned onto y.
        let x_to_y = Pose::from_rotation(Rotation::from_rotation_z(std::f32::consts::FRAC_PI_2));
        let joint = self
            .detent
            .motor(
                GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                    .local_frame1(x_to_y)
                    .local_frame2(x_to_y)
                    .limits(JointAxis::LinX, [0.0, TRAVEL]),
            )
            .build();
        self.slide = cabin.world.insert_multibody_joint(cabinet, drawer, joint);
        self.drawer = Some(drawer);
        self.cube = FreeObject::cube(cabin, rng, [0.32, 0.02, 0.56]);
    }

    fn substep(&mut self, cabin: &mut Cabin) {
        let Some(slide) = self.slide else { return };
        self.detent.substep(cabin, slide);
    }

    fn update(&mut self, cabin: &Cabin) {
        self.opening = self.slide.map_or(0.0, |h| joint_coord(&cabin.world, h, 0));
        if self.opening >= OPENED {
            self.opened = true;
        }
        if self.cube.body().is_none() {
            return;
        }
        self.pinched = self.cube.pinched(cabin);
        self.inside = inside(
            &self.drawer_pose(cabin),
            Vector::from(INNER),
            self.cube_pos(cabin),
        );
        self.hold.count(self.inside && self.opening < CLOSED);
    }

    fn observe(&self, cabin: &Cabin, out: &mut Vec<f32>) {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let handle = self.handle_pos(cabin);
        let cube = self.cube_pos(cabin);
        let (v, _) = self.cube.velocity(cabin);
        out.push(self.opening);
        push_vec(out, handle);
        push_vec(out, ee - handle);
        push_vec(out, cube);
        push_vec(out, ee - cube);
        push_vec(out, cube - self.drawer_pose(cabin).translation);
        push_vec(out, v);
        out.push(f32::from(u8::from(self.opened)));
        out.push(f32::from(u8::from(self.inside)));
    }

    fn shaped_reward(&self, cabin: &Cabin) -> f32 {
        let ee = cabin.robot.ee_pose(&cabin.world).translation;
        let d_handle = (ee - self.handle_pos(cabin)).length();
        let cube = self.cube_pos(cabin);
        match self.stage() {
            0 => 0.15 * reach(d_handle) + 0.15 * (self.opening / OPENED).clamp(0.0, 1.0),
            1 => {
                let pinched = f32::from(u8::from(self.pinched));
                let d_goal = (cube - self.drawer_pose(cabin).translation).length();
                0.3 + 0.1 * reach((ee - cube).length())
                    + 0.1 * pinched
                    + 0.15 * pinched * (1.0 - (5.0 * d_goal).tanh())
            }
            _ => 0.65 + 0.1 * reach(d_handle) + 0.2 * (1.0 - self.opening / TRAVEL).clamp(0.0, 1.0),
        }
    }

    fn success(&self) -> bool {
        self.hold.done()
    }

    fn stage(&self) -> u32 {
        if self.inside {
            2
        } else if self.opened {
            1
        } else {
            0
        }
    }

    fn object_pose(&self, cabin: &Cabin) -> Pose {
        self.cube.pose(cabin)
    }

    fn free_object(&self) -> Option<&FreeObject> {
        Some(&self.cube)
    }

    fn graspable(&self) -> Vec<(RigidBodyHandle, ColliderHandle)> {
        let mut graspable = self.cube.graspable();
        graspable.extend(self.drawer.zip(self.handle));
        graspable
    }
}
