//! Scene parts several tasks share: drifting, tumbling free objects and open boxes.
//!
//! What it is for: the seeded drift/tumble reset of free objects (0.5–2 cm/s in a random
//! direction, 0.1–0.5 rad/s about a random axis), an open box built from five plates, and
//! the "inside the box" test. What it is not for: task rewards or stages.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::random_direction;
use crate::world::Cabin;

/// Drift speed range of free objects at reset, m/s.
pub const DRIFT: [f32; 2] = [0.005, 0.02];
/// Tumble rate range of free objects at reset, rad/s.
pub const TUMBLE: [f32; 2] = [0.1, 0.5];

/// Gives a free body a seeded drift and tumble.
pub fn set_drift(cabin: &mut Cabin, body: RigidBodyHandle, rng: &mut ChaCha8Rng) {
    let v = random_direction(rng) * rng.random_range(DRIFT[0]..=DRIFT[1]);
    let w = random_direction(rng) * rng.random_range(TUMBLE[0]..=TUMBLE[1]);
    let rb = &mut cabin.world.bodies[body];
    rb.set_linvel(v, true);
    rb.set_angvel(w, true);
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
