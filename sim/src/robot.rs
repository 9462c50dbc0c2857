//! The Panda-like 7-DOF arm and its two-finger gripper, built as one rapier multibody.
//!
//! What it is for: building the arm on the cabin wall (public Panda kinematics and joint
//! limits), reading its state (joint angles and rates, end-effector pose, geometric
//! Jacobian, finger openings) and writing joint velocity and finger commands. What it is
//! not for: deciding those commands — that is [`crate::controller`].
//!
//! Mounting: the base sits on the wall at the cabin origin with the first joint axis along
//! +x (out of the wall). The Panda base frame's x axis points along cabin +z and its y
//! axis along cabin −y, so the familiar "table" workspace of a Panda becomes the volume in
//! front of the wall, and the home pose points the gripper back at the wall (−x).
//!
//! Link frames are the modified-DH frames; each link's centre of mass is its frame origin
//! except the last link, whose mass includes the hand. Colliders are capsules between
//! successive joint origins, a palm box and two finger pads. Multibody self-contacts are
//! off and no link ever sleeps.

use rapier3d::prelude::*;

use crate::params::Params;

/// Number of arm joints.
pub const ARM_DOF: usize = 7;

/// Modified-DH parameters per joint: (a_{i-1}, d_i, α_{i-1}) in m and rad (Panda).
const DH: [(f32, f32, f32); ARM_DOF] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -std::f32::consts::FRAC_PI_2),
    (0.0, 0.316, std::f32::consts::FRAC_PI_2),
    (0.0825, 0.0, std::f32::consts::FRAC_PI_2),
    (-0.0825, 0.384, -std::f32::consts::FRAC_PI_2),
    (0.0, 0.0, std::f32::consts::FRAC_PI_2),
    (0.088, 0.0, std::f32::consts::FRAC_PI_2),
];
/// Flange offset along the last joint axis, m.
const FLANGE_D: f32 = 0.107;
/// Depth of the end-effector point (centre of the finger pads) beyond the flange, m.
pub const EE_DEPTH: f32 = 0.10;

/// Lower joint limits, rad (Panda).
pub const Q_LO: [f32; ARM_DOF] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper joint limits, rad (Panda).
pub const Q_HI: [f32; ARM_DOF] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits, rad/s (Panda).
pub const QDOT_MAX: [f32; ARM_DOF] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Joint torque limits used as motor force caps, N·m (Panda).
pub const TORQUE_MAX: [f32; ARM_DOF] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// The home posture, rad.
pub const Q_HOME: [f32; ARM_DOF] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
/// Link masses, kg (link 7 includes the hand).
const LINK_MASS: [f32; ARM_DOF] = [2.74, 2.74, 2.38, 2.43, 3.5, 1.47, 1.27];
/// Capsule radius per link, m.
const LINK_RADIUS: [f32; ARM_DOF] = [0.055, 0.055, 0.05, 0.05, 0.045, 0.045, 0.04];
/// Finger travel (opening of each finger from the centre line), m.
pub const FINGER_MAX: f32 = 0.04;
/// Opening of each finger above which the hand counts as fully open, m: within 2 mm of
/// [`FINGER_MAX`] (0.038). This is what a controller that commanded "open" waits for
/// before it moves in on something (the experts use it); it is not part of any task's
/// success predicate (that is [`RELEASE_OPENING`]).
pub const FULLY_OPEN: f32 = FINGER_MAX - 0.002;
/// Opening of each finger at or above which a task's success predicate counts a held
/// object as let go (stow and cap), m (0.03): a hand still opening past it already counts,
/// so it is well below [`FULLY_OPEN`].
pub const RELEASE_OPENING: f32 = 0.03;
/// Finger pad half extents (width, thickness, length), m.
pub const PAD_HALF: [f32; 3] = [0.01, 0.005, 0.025];
/// Mass of each finger, kg.
const FINGER_MASS: f32 = 0.05;
/// Damping factor of the joint velocity motors (acceleration-based, 1/s): large, so the
/// motor tracks its target rate up to the torque cap.
const JOINT_MOTOR_FACTOR: f32 = 1.0e4;
/// Damping of the finger velocity motors (force-based, N·s/m).
const FINGER_MOTOR_FACTOR: f32 = 1000.0;

/// Collision group of the robot's colliders.
pub const GROUP_ROBOT: Group = Group::GROUP_1;

/// Handles of the arm's bodies, joints and colliders.
#[derive(Debug, Clone)]
pub struct Robot {
    /// The fixed base on the wall (multibody root).
    pub base: RigidBodyHandle,
    /// Links 1..7 (link 7 carries the hand).
    pub links: [RigidBodyHandle; ARM_DOF],
    /// Left (+y of the hand) and right finger bodies.
    pub fingers: [RigidBodyHandle; 2],
    /// Finger pad colliders, same order as `fingers`.
    pub pad_colliders: [ColliderHandle; 2],
    /// All robot colliders (links, palm, pads).
    pub colliders: Vec<ColliderHandle>,
    joints: [MultibodyJointHandle; ARM_DOF],
    finger_joints: [MultibodyJointHandle; 2],
}

/// Rotation of the arm base in the cabin frame (see the module docs).
pub fn base_rotation() -> Rotation {
    Rotation::from_mat3(&rapier3d::glamx::Mat3::from_cols(
        Vector::Z,
        -Vector::Y,
        Vector::X,
    ))
}

/// Pose of the hand frame in the link-7 frame: flange offset, then the Panda's −45° turn.
fn hand_in_link7() -> Pose {
    Pose::from_parts(
        Vector::new(0.0, 0.0, FLANGE_D),
        Rotation::from_rotation_z(-std::f32::consts::FRAC_PI_4),
    )
}

/// Pose of the end-effector point in the link-7 frame.
pub fn ee_in_link7() -> Pose {
    hand_in_link7() * Pose::from_translation(Vector::new(0.0, 0.0, EE_DEPTH))
}

/// Fixed part of the DH transform from frame i-1 to frame i (joint angle excluded).
fn dh_fixed(i: usize) -> Pose {
    let (a, d, alpha) = DH[i];
    let rot = Rotation::from_rotation_x(alpha);
    Pose::from_parts(rot * Vector::new(a, 0.0, d), rot)
}

fn link_collider(from: Vector, to: Vector, radius: f32) -> ColliderBuilder {
    if (to - from).length() < 1e-6 {
        ColliderBuilder::ball(radius).translation(from)
    } else {
        ColliderBuilder::capsule_from_endpoints(from, to, radius)
    }
}

fn robot_groups() -> InteractionGroups {
    InteractionGroups::new(GROUP_ROBOT, Group::ALL, InteractionTestMode::And)
}

impl Robot {
    /// Builds the arm at the home posture plus `q_offset` (rad), gripper open.
    pub fn build(world: &mut PhysicsWorld, params: &Params, q_offset: &[f32; ARM_DOF]) -> Self {
        let base_pose = Pose::from_rotation(base_rotation());
        let base = world.insert_body(RigidBodyBuilder::fixed().pose(base_pose));
        let mut colliders = Vec::new();
        let base_col = ColliderBuilder::capsule_from_endpoints(
            Vector::new(0.0, 0.0, 0.06),
            Vector::new(0.0, 0.0, 0.28),
            0.06,
        )
        .collision_groups(robot_groups())
        .density(0.0);
        colliders.push(world.insert_collider(base_col, Some(base)));

        let mut parent = base;
        let mut links = [base; ARM_DOF];
        let mut joints = Vec::with_capacity(ARM_DOF);
        // Rotates the joint's x axis (rapier's revolute axis) onto the DH z axis.
        let x_to_z = Pose::from_rotation(Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2));
        let mut pose = base_pose;
        for i in 0..ARM_DOF {
            pose *= dh_fixed(i);
            let inertia = if i == ARM_DOF - 1 {
                MassProperties::new(
                    Vector::new(0.0, 0.0, 0.12),
                    LINK_MASS[i],
                    Vector::splat(0.01),
                )
            } else {
                MassProperties::new(Vector::ZERO, LINK_MASS[i], Vector::splat(0.02))
            };
            let body = RigidBodyBuilder::dynamic()
                .pose(pose)
                .additional_mass_properties(inertia)
                .can_sleep(false)
                .linear_damping(0.0)
                .angular_damping(0.0);
            let h = world.insert_body(body);
            // Capsule from this joint to the next joint's origin (or the flange).
            let next = if i + 1 < ARM_DOF {
                dh_fixed(i + 1).translation
            } else {
                Vector::new(0.0, 0.0, FLANGE_D - 0.02)
            };
            let col = link_collider(Vector::ZERO, next, LINK_RADIUS[i])
                .collision_groups(robot_groups())
                .density(0.0);
            colliders.push(world.insert_collider(col, Some(h)));
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(dh_fixed(i) * x_to_z)
                .local_frame2(x_to_z)
                .limits(JointAxis::AngX, [Q_LO[i], Q_HI[i]])
                .motor_velocity(JointAxis::AngX, 0.0, JOINT_MOTOR_FACTOR)
                .motor_max_force(JointAxis::AngX, TORQUE_MAX[i])
                .build();
            let jh = world
                .insert_multibody_joint(parent, h, joint)
                .expect("a fresh chain always forms a valid multibody");
            joints.push(jh);
            links[i] = h;
            parent = h;
        }
        let link7 = links[ARM_DOF - 1];
        let hand = hand_in_link7();
        // Palm box between the flange and the finger pads.
        let palm = ColliderBuilder::cuboid(0.025, 0.09, 0.03)
            .position(hand * Pose::from_translation(Vector::new(0.0, 0.0, 0.03)))
            .friction(params.friction)
            .collision_groups(robot_groups())
            .density(0.0);
        colliders.push(world.insert_collider(palm, Some(link7)));

        let mut fingers = [base; 2];
        let mut pads = [ColliderHandle::invalid(); 2];
        let mut finger_joints = Vec::with_capacity(2);
        for (k, side) in [1.0f32, -1.0].into_iter().enumerate() {
            // Joint x axis along ±hand y: the coordinate is the finger's opening.
            let x_to_side = Pose::from_rotation(Rotation::from_rotation_z(
                side * std::f32::consts::FRAC_PI_2,
            ));
            let anchor = hand
                * Pose::from_translation(Vector::new(0.0, side * PAD_HALF[1], EE_DEPTH))
                * x_to_side;
            let body = RigidBodyBuilder::dynamic()
                .pose(world.bodies[link7].position() * anchor * x_to_side.inverse())
                .additional_mass_properties(MassProperties::new(
                    Vector::ZERO,
                    FINGER_MASS,
                    Vector::splat(2e-5),
                ))
                .can_sleep(false);
            let h = world.insert_body(body);
            let pad = ColliderBuilder::cuboid(PAD_HALF[0], PAD_HALF[1], PAD_HALF[2])
                .friction(params.friction)
                .collision_groups(robot_groups())
                .density(0.0);
            pads[k] = world.insert_collider(pad, Some(h));
            colliders.push(pads[k]);
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                .local_frame1(anchor)
                .local_frame2(x_to_side)
                .limits(JointAxis::LinX, [0.0, FINGER_MAX])
                .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                .motor_velocity(JointAxis::LinX, 0.0, FINGER_MOTOR_FACTOR)
                .motor_max_force(JointAxis::LinX, params.finger_force)
                .build();
            let jh = world
                .insert_multibody_joint(link7, h, joint)
                .expect("fingers attach to the chain's last link");
            finger_joints.push(jh);
            fingers[k] = h;
        }

        let robot = Self {
            base,
            links,
            fingers,
            pad_colliders: pads,
            colliders,
            joints: joints.try_into().expect("seven joints"),
            finger_joints: finger_joints.try_into().expect("two finger joints"),
        };
        let mut q0 = [0.0; ARM_DOF];
        for i in 0..ARM_DOF {
            q0[i] = (Q_HOME[i] + q_offset[i]).clamp(Q_LO[i] + 0.01, Q_HI[i] - 0.01);
        }
        robot.set_configuration(world, &q0, [FINGER_MAX; 2]);
        robot
    }

    /// Moves the arm to joint angles `q` and fingers to `fingers` (from zero coordinates
    /// right after building), updating the link bodies.
    fn set_configuration(&self, world: &mut PhysicsWorld, q: &[f32; ARM_DOF], fingers: [f32; 2]) {
        let (mb, _) = world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("arm joint exists");
        mb.set_self_contacts_enabled(false);
        let mut disp = vec![0.0; mb.ndofs()];
        for link in mb.links() {
            let rb = link.rigid_body_handle();
            if let Some(i) = self.links.iter().position(|h| *h == rb) {
                disp[link.assembly_id()] = q[i];
            } else if let Some(k) = self.fingers.iter().position(|h| *h == rb) {
                disp[link.assembly_id()] = fingers[k];
            }
        }
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&world.bodies, true);
        mb.update_rigid_bodies(&mut world.bodies, true);
    }

    /// Current arm joint angles, rad.
    pub fn q(&self, world: &PhysicsWorld) -> [f32; ARM_DOF] {
        let mut q = [0.0; ARM_DOF];
        for (i, h) in self.joints.iter().enumerate() {
            let (mb, id) = world.multibody_joints.get(*h).expect("arm joint exists");
            q[i] = mb.link(id).expect("link exists").joint.coords()[3];
        }
        q
    }

    /// Current finger openings (left, right), m.
    pub fn finger_positions(&self, world: &PhysicsWorld) -> [f32; 2] {
        let mut f = [0.0; 2];
        for (k, h) in self.finger_joints.iter().enumerate() {
            let (mb, id) = world.multibody_joints.get(*h).expect("finger joint exists");
            f[k] = mb.link(id).expect("link exists").joint.coords()[0];
        }
        f
    }

    /// Pose of the end-effector point (between the finger pads) in the cabin frame.
    pub fn ee_pose(&self, world: &PhysicsWorld) -> Pose {
        *world.bodies[self.links[ARM_DOF - 1]].position() * ee_in_link7()
    }

    /// Geometric Jacobian of the end-effector point (rows: linear 3, angular 3) in the
    /// cabin frame, from the current link poses.
    pub fn jacobian(&self, world: &PhysicsWorld) -> nalgebra::SMatrix<f32, 6, ARM_DOF> {
        let p_ee = self.ee_pose(world).translation;
        let mut j = nalgebra::SMatrix::<f32, 6, ARM_DOF>::zeros();
        for (i, h) in self.links.iter().enumerate() {
            let pose = world.bodies[*h].position();
            let z = pose.rotation * Vector::Z;
            let lin = z.cross(p_ee - pose.translation);
            for r in 0..3 {
                j[(r, i)] = lin[r];
                j[(r + 3, i)] = z[r];
            }
        }
        j
    }

    /// Sets the target rate of every arm joint motor, rad/s.
    pub fn set_joint_rates(&self, world: &mut PhysicsWorld, qdot: &[f32; ARM_DOF]) {
        for (i, h) in self.joints.iter().enumerate() {
            let (mb, id) = world
                .multibody_joints
                .get_mut(*h)
                .expect("arm joint exists");
            let link = mb.link_mut(id).expect("link exists");
            link.joint
                .data
                .set_motor_velocity(JointAxis::AngX, qdot[i], JOINT_MOTOR_FACTOR);
        }
    }

    /// Sets the finger motors: `close` in [-1, 1] (−1 open … +1 close) scales the finger
    /// speed; the force cap is fixed at build time.
    pub fn set_gripper(&self, world: &mut PhysicsWorld, close: f32, speed: f32) {
        for h in &self.finger_joints {
            let (mb, id) = world
                .multibody_joints
                .get_mut(*h)
                .expect("finger joint exists");
            let link = mb.link_mut(id).expect("link exists");
            link.joint.data.set_motor_velocity(
                JointAxis::LinX,
                -close * speed,
                FINGER_MOTOR_FACTOR,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gripper thresholds were literals (0.038 in the experts, 0.03 in the stow and
    /// cap predicates) before they were defined here; demonstrations depend on their bits.
    #[test]
    fn gripper_thresholds_keep_their_former_bits() {
        assert_eq!(FULLY_OPEN.to_bits(), 0.038_f32.to_bits());
        assert_eq!(RELEASE_OPENING.to_bits(), 0.03_f32.to_bits());
        const { assert!(RELEASE_OPENING < FULLY_OPEN && FULLY_OPEN < FINGER_MAX) };
    }
}
