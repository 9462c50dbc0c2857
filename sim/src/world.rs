//! The cabin world: a zero-gravity rapier world holding the arm, its controller and the
//! task's scene objects.
//!
//! What it is for: building the common scene (gravity exactly zero, fixed step, solver
//! iterations from [`Params`]), stepping physics with the controller run every physics
//! step, and small builders for the bodies tasks add. What it is not for: task logic
//! (rewards, stages, resets), which lives in [`crate::tasks`].

use rapier3d::prelude::*;

use crate::controller::Controller;
use crate::params::Params;
use crate::robot::{ARM_DOF, Robot};

/// Contact impulse per physics step above which two colliders count as touching, N·s
/// (1e-5 N·s at dt = 5 ms is a 2 mN contact force).
pub const TOUCH_IMPULSE: f32 = 1e-5;

/// Collision group of scene objects (everything that is not the robot).
pub const GROUP_SCENE: Group = Group::GROUP_2;

/// The zero-g world with the arm in it.
pub struct Cabin {
    /// The rapier world (gravity zero).
    pub world: PhysicsWorld,
    /// The arm and gripper.
    pub robot: Robot,
    /// The end-effector target and gripper command.
    pub controller: Controller,
    /// Physics and controller parameters.
    pub params: Params,
    /// Simulated time since reset, s.
    pub time: f64,
}

impl std::fmt::Debug for Cabin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Cabin")
            .field("bodies", &self.world.bodies.len())
            .field("time", &self.time)
            .finish_non_exhaustive()
    }
}

impl Cabin {
    /// Builds an empty cabin with the arm at home plus `q_offset`.
    pub fn new(params: &Params, q_offset: &[f32; ARM_DOF]) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::ZERO;
        world.integration_parameters.dt = params.dt;
        let ip = &mut world.integration_parameters;
        ip.num_solver_iterations = params.solver_iterations;
        ip.contact_softness.natural_frequency = params.contact_hz;
        ip.static_contact_softness.natural_frequency = 2.0 * params.contact_hz;
        ip.normalized_allowed_linear_error = params.allowed_penetration;
        ip.normalized_max_corrective_velocity = params.max_corrective_speed;
        ip.contact_recycling = params.contact_recycle > 0.0;
        ip.normalized_contact_recycle_distance = params.contact_recycle;
        let robot = Robot::build(&mut world, params, q_offset);
        let controller = Controller::holding(&robot.ee_pose(&world));
        Self {
            world,
            robot,
            controller,
            params: params.clone(),
            time: 0.0,
        }
    }

    /// One physics step: controller law, then rapier.
    pub fn physics_step(&mut self) {
        self.controller
            .apply(&self.robot, &mut self.world, &self.params);
        self.world.step();
        self.time += f64::from(self.params.dt);
    }

    /// Adds a free (dynamic, never sleeping) cuboid with the given half extents and mass.
    pub fn add_free_cuboid(
        &mut self,
        pose: Pose,
        half: Vector,
        mass: f32,
    ) -> (RigidBodyHandle, ColliderHandle) {
        let body = RigidBodyBuilder::dynamic().pose(pose).can_sleep(false);
        let col = ColliderBuilder::cuboid(half.x, half.y, half.z)
            .mass(mass)
            .friction(self.params.friction)
            .collision_groups(scene_groups());
        self.world.insert(body, col)
    }

    /// Adds a cuboid collider to `body` at `pose` (body frame).
    pub fn add_part(
        &mut self,
        body: RigidBodyHandle,
        pose: Pose,
        half: Vector,
        density: f32,
    ) -> ColliderHandle {
        let col = ColliderBuilder::cuboid(half.x, half.y, half.z)
            .position(pose)
            .density(density)
            .friction(self.params.friction)
            .collision_groups(scene_groups());
        self.world.insert_collider(col, Some(body))
    }

    /// Adds a fixed body at `pose` (cabin frame), without colliders.
    pub fn add_fixed(&mut self, pose: Pose) -> RigidBodyHandle {
        self.world.insert_body(RigidBodyBuilder::fixed().pose(pose))
    }

    /// The joint description of a multibody joint, for changing limits or motors.
    pub fn joint_mut(&mut self, h: MultibodyJointHandle) -> Option<&mut GenericJoint> {
        let (mb, id) = self.world.multibody_joints.get_mut(h)?;
        mb.link_mut(id).map(|l| &mut l.joint.data)
    }

    /// Turns off contacts between the links of the multibody that `joint` belongs to (a
    /// mechanism's parts touch their own frame by design).
    pub fn disable_self_contacts(&mut self, joint: MultibodyJointHandle) {
        if let Some((mb, _)) = self.world.multibody_joints.get_mut(joint) {
            mb.set_self_contacts_enabled(false);
        }
    }

    /// True when collider `a` presses on collider `b`: the pair's contact impulse in the
    /// last physics step exceeds [`TOUCH_IMPULSE`]. (Rapier keeps speculative contacts a
    /// few cm apart as "active", so activity alone does not mean touching.)
    pub fn touching(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        self.world.narrow_phase.contact_pair(a, b).is_some_and(|p| {
            p.has_any_active_contact() && p.total_impulse_magnitude() > TOUCH_IMPULSE
        })
    }

    /// True when any robot collider touches collider `c`.
    pub fn robot_touches(&self, c: ColliderHandle) -> bool {
        self.robot.colliders.iter().any(|r| self.touching(*r, c))
    }

    /// True when both finger pads touch collider `c`.
    pub fn pinched(&self, c: ColliderHandle) -> bool {
        self.robot
            .pad_colliders
            .iter()
            .all(|p| self.touching(*p, c))
    }
}

/// Coordinate `i` of a multibody joint (3 = the angle of a revolute joint, 0 = the travel
/// of a prismatic joint); 0 for a stale handle.
pub fn joint_coord(world: &PhysicsWorld, h: MultibodyJointHandle, i: usize) -> f32 {
    world
        .multibody_joints
        .get(h)
        .and_then(|(mb, id)| mb.link(id).map(|l| l.joint.coords()[i]))
        .unwrap_or(0.0)
}

/// Interaction groups of scene colliders: they collide with everything.
pub fn scene_groups() -> InteractionGroups {
    InteractionGroups::new(GROUP_SCENE, Group::ALL, InteractionTestMode::And)
}
