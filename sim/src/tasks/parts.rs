//! Scene parts several tasks share: drifting, tumbling free objects, open boxes, detents
//! and the hold counter of "for 5 steps" predicates.
//!
//! What it is for: seeded placement (a point jittered per axis; a free object's pose), the
//! seeded drift/tumble reset of free objects (0.5–2 cm/s in a random direction, 0.1–0.5
//! rad/s about a random axis, or a task's own tumble range), the `FreeObject` handle
//! with what the stow, cap and drawer tasks read from it (pose, velocities, pinch,
//! release, its observation block), the 4 cm cube of stow and drawer, an open box built
//! from five plates and the "inside the box" test, a `Detent` on a prismatic joint
//! (panel plug, drawer slide), and the `Hold` counter. What it is not for: task rewards
//! or stages, which stay in each task's module beside their documented formulas.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::{HOLD_STEPS, jitter, push_quat, push_vec, random_direction};
use crate::robot::RELEASE_OPENING;
use crate::world::{Cabin, joint_coord};

/// Drift speed range of free objects at reset, m/s.
pub const DRIFT: [f32; 2] = [0.005, 0.02];
/// Tumble rate range of free objects at reset, rad/s.
pub const TUMBLE: [f32; 2] = [0.1, 0.5];

/// Half edge of the free cube of stow and drawer, m (its 6.9 cm body diagonal fits the
/// 8 cm finger gap in any orientation).
pub const CUBE_HALF: f32 = 0.02;
/// Mass of the free cube, kg.
pub const CUBE_MASS: f32 = 0.2;

/// Gives a free body a seeded drift and tumble.
pub fn set_drift(cabin: &mut Cabin, body: RigidBodyHandle, rng: &mut ChaCha8Rng) {
    set_drift_tumbling(cabin, body, rng, TUMBLE);
}

/// Gives a free body a seeded drift ([`DRIFT`]) and a tumble in `tumble` (rad/s): the
/// drift direction, its speed, the tumble axis and its rate are drawn in that order.
pub fn set_drift_tumbling(
    cabin: &mut Cabin,
    body: RigidBodyHandle,
    rng: &mut ChaCha8Rng,
    tumble: [f32; 2],
) {
    let v = random_direction(rng) * rng.random_range(DRIFT[0]..=DRIFT[1]);
    let w = random_direction(rng) * rng.random_range(tumble[0]..=tumble[1]);
    let rb = &mut cabin.world.bodies[body];
    rb.set_linvel(v, true);
    rb.set_angvel(w, true);
}

/// `centre` (m) moved by a uniform draw in ±`spread` (m) per axis, drawn x, y, z.
pub fn jittered(rng: &mut ChaCha8Rng, centre: [f32; 3], spread: [f32; 3]) -> Vector {
    Vector::new(
        centre[0] + jitter(rng, spread[0]),
        centre[1] + jitter(rng, spread[1]),
        centre[2] + jitter(rng, spread[2]),
    )
}

/// A free object's reset pose: `centre` jittered by ±`spread` m per axis, then a random
/// orientation turned by up to `max_angle` rad.
pub fn free_pose(rng: &mut ChaCha8Rng, centre: [f32; 3], spread: f32, max_angle: f32) -> Pose {
    let p = jittered(rng, centre, [spread; 3]);
    Pose::from_parts(p, random_rotation(rng, max_angle))
}

/// Pose of `body` (identity before the scene is built).
pub(crate) fn body_pose(cabin: &Cabin, body: Option<RigidBodyHandle>) -> Pose {
    body.map_or(Pose::IDENTITY, |b| *cabin.world.bodies[b].position())
}

/// Position of `body`, m (zero before the scene is built).
pub(crate) fn body_position(cabin: &Cabin, body: Option<RigidBodyHandle>) -> Vector {
    body.map_or(Vector::ZERO, |b| cabin.world.bodies[b].translation())
}

/// A random orientation (uniform axis, angle up to `max_angle` rad).
pub fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f32) -> Rotation {
    Rotation::from_axis_angle(random_direction(rng), rng.random_range(0.0..=max_angle))
}

/// An open box fixed to the cabin: `pose` is the centre of its interior, the opening faces
/// the pose's +x axis, `inner` are the interior half extents and `wall` the plate
/// thickness, m. Returns the fixed body.
pub fn open_box(cabin: &mut Cabin, pose: Pose, inner: Vector, wall: f32) -> RigidBodyHandle {
    let body = cabin.add_fixed(pose);
    box_plates(cabin, body, inner, wall, 0.0);
    body
}

/// Adds the five plates of an open box (interior centred on the body origin, opening
/// toward +x) to `body`, with the given plate density, kg/m³.
pub fn box_plates(
    cabin: &mut Cabin,
    body: RigidBodyHandle,
    inner: Vector,
    wall: f32,
    density: f32,
) -> Vec<ColliderHandle> {
    let t = wall * 0.5;
    let (hx, hy, hz) = (inner.x, inner.y, inner.z);
    let plates = [
        (
            Vector::new(-hx - t, 0.0, 0.0),
            Vector::new(t, hy + wall, hz + wall),
        ),
        (Vector::new(0.0, hy + t, 0.0), Vector::new(hx, t, hz + wall)),
        (
            Vector::new(0.0, -hy - t, 0.0),
            Vector::new(hx, t, hz + wall),
        ),
        (Vector::new(0.0, 0.0, hz + t), Vector::new(hx, hy, t)),
        (Vector::new(0.0, 0.0, -hz - t), Vector::new(hx, hy, t)),
    ];
    plates
        .into_iter()
        .map(|(at, half)| cabin.add_part(body, Pose::from_translation(at), half, density))
        .collect()
}

/// True when point `p` (cabin frame) lies inside the box interior given by `pose`/`inner`.
pub fn inside(pose: &Pose, inner: Vector, p: Vector) -> bool {
    let l = pose.inverse_transform_point(p);
    l.x.abs() <= inner.x && l.y.abs() <= inner.y && l.z.abs() <= inner.z
}

/// A free object the robot catches: its body, the collider the fingers must pinch to hold
/// it, and every collider it is made of (for the "nothing of the robot touches it" part
/// of a release). Empty (`Default`) until the scene is built.
#[derive(Debug, Default, Clone)]
pub(crate) struct FreeObject {
    held_by: Option<(RigidBodyHandle, ColliderHandle)>,
    parts: Vec<ColliderHandle>,
}

impl FreeObject {
    /// An object with body `body`, held by its collider `grip`, made of `parts`.
    pub(crate) fn new(
        body: RigidBodyHandle,
        grip: ColliderHandle,
        parts: Vec<ColliderHandle>,
    ) -> Self {
        Self {
            held_by: Some((body, grip)),
            parts,
        }
    }

    /// The free cube ([`CUBE_HALF`], [`CUBE_MASS`]) at a reset pose around `centre` (±3 cm,
    /// any orientation), drifting and tumbling.
    pub(crate) fn cube(cabin: &mut Cabin, rng: &mut ChaCha8Rng, centre: [f32; 3]) -> Self {
        let pose = free_pose(rng, centre, 0.03, std::f32::consts::PI);
        let (body, col) = cabin.add_free_cuboid(pose, Vector::splat(CUBE_HALF), CUBE_MASS);
        set_drift(cabin, body, rng);
        Self::new(body, col, vec![col])
    }

    /// The body, once built.
    pub(crate) fn body(&self) -> Option<RigidBodyHandle> {
        self.held_by.map(|(b, _)| b)
    }

    /// Pose of the object (identity before the scene is built).
    pub(crate) fn pose(&self, cabin: &Cabin) -> Pose {
        body_pose(cabin, self.body())
    }

    /// Position of the object, m.
    pub(crate) fn position(&self, cabin: &Cabin) -> Vector {
        body_position(cabin, self.body())
    }

    /// Linear (m/s) and angular (rad/s) velocity of the object.
    pub(crate) fn velocity(&self, cabin: &Cabin) -> (Vector, Vector) {
        self.body().map_or((Vector::ZERO, Vector::ZERO), |b| {
            let rb = &cabin.world.bodies[b];
            (rb.linvel(), rb.angvel())
        })
    }

    /// Both finger pads touch the grip collider.
    pub(crate) fn pinched(&self, cabin: &Cabin) -> bool {
        self.held_by.is_some_and(|(_, c)| cabin.pinched(c))
    }

    /// Let go: both fingers open at least [`RELEASE_OPENING`] and no robot collider touches
    /// any part of the object.
    pub(crate) fn released(&self, cabin: &Cabin) -> bool {
        let fingers = cabin.robot.finger_positions(&cabin.world);
        fingers.iter().all(|f| *f >= RELEASE_OPENING)
            && !self.parts.iter().any(|c| cabin.robot_touches(*c))
    }

    /// Appends the object's motion block to an observation: position 3, quaternion 4,
    /// linear velocity 3, angular velocity 3.
    pub(crate) fn push_motion(&self, cabin: &Cabin, out: &mut Vec<f32>) {
        let pose = self.pose(cabin);
        let (v, w) = self.velocity(cabin);
        push_vec(out, pose.translation);
        push_quat(out, pose.rotation);
        push_vec(out, v);
        push_vec(out, w);
    }

    /// The body, for seeded disturbances.
    pub(crate) fn free_bodies(&self) -> Vec<RigidBodyHandle> {
        self.body().into_iter().collect()
    }

    /// The body with its grip collider, for the grasp-stabilising constraint.
    pub(crate) fn graspable(&self) -> Vec<(RigidBodyHandle, ColliderHandle)> {
        self.held_by.into_iter().collect()
    }
}

/// Stage of a catch-and-place task (stow, cap): 3 once the object is in place, 2 while it
/// is pinched, else 0. The grasp stage 1 of their stage lists is not told apart from the
/// carry: a pinched object counts as being carried.
pub(crate) fn place_stage(pinched: bool, placed: bool) -> u32 {
    if placed {
        3
    } else if pinched {
        2
    } else {
        0
    }
}

/// A counter of consecutive control steps a predicate held ("… for 5 steps").
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct Hold(u32);

impl Hold {
    /// Counts one more step if `holds`, else starts over.
    pub(crate) fn count(&mut self, holds: bool) {
        if holds {
            self.0 += 1;
        } else {
            self.0 = 0;
        }
    }

    /// The predicate held for [`HOLD_STEPS`] steps in a row.
    pub(crate) fn done(&self) -> bool {
        self.0 >= HOLD_STEPS
    }
}

/// A detent on a prismatic joint driven by a force-based velocity motor with target speed
/// 0: over its first `travel` (m) the motor holds with up to `hold` (N), beyond that only
/// `friction` (N) resists. Engaged (`Default` is disengaged with zero forces, for a task not
/// yet built).
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct Detent {
    travel: f32,
    hold: f32,
    friction: f32,
    engaged: bool,
}

impl Detent {
    /// An engaged detent.
    pub(crate) fn new(travel: f32, hold: f32, friction: f32) -> Self {
        Self {
            travel,
            hold,
            friction,
            engaged: true,
        }
    }

    /// The joint's motor with the detent engaged: force-based, target speed 0 with
    /// damping 200, force capped at `hold`.
    pub(crate) fn motor(&self, joint: GenericJointBuilder) -> GenericJointBuilder {
        joint
            .motor_model(JointAxis::LinX, MotorModel::ForceBased)
            .motor_velocity(JointAxis::LinX, 0.0, 200.0)
            .motor_max_force(JointAxis::LinX, self.hold)
    }

    /// Before a physics step: engages or frees the detent from the joint's coordinate and
    /// sets the motor's force cap when that changes.
    pub(crate) fn substep(&mut self, cabin: &mut Cabin, joint: MultibodyJointHandle) {
        let engaged = joint_coord(&cabin.world, joint, 0) < self.travel;
        if engaged != self.engaged {
            self.engaged = engaged;
            let force = if engaged { self.hold } else { self.friction };
            if let Some(j) = cabin.joint_mut(joint) {
                j.set_motor_max_force(JointAxis::LinX, force);
            }
        }
    }
}
