//! The low-level controller: 7-D action → end-effector target → joint rate commands.
//!
//! What it is for: the robosuite `OSC_POSE` delta convention (delta position × 0.05 m,
//! world-frame delta axis-angle × 0.5 rad, relative to the current pose at each control
//! step; gripper −1 open … +1 close) turned into joint velocity motor targets by a
//! resolved-rate law run every physics step. What it is not for: choosing actions.
//!
//! The law, per physics step: twist = clamp(k_pos·e_p, v_max) ⊕ clamp(k_rot·e_r, ω_max);
//! q̇ = Jᵀ(JJᵀ + λ²I)⁻¹·twist + N·k_null·(q_home − q), with N = I − Jᵀ(JJᵀ + λ²I)⁻¹J the
//! (damped) null-space projector; then a joint-limit barrier (each q̇_i is kept inside
//! k_limit·(limit ∓ margin − q_i)) and a uniform scaling so no joint exceeds its Panda
//! velocity limit. Joint motors follow q̇ up to the Panda torque caps (87/12 N·m). The
//! gains and caps are in [`Params`].

use nalgebra::{SMatrix, SVector};
use rapier3d::prelude::*;

use crate::params::Params;
use crate::robot::{ARM_DOF, Q_HI, Q_HOME, Q_LO, QDOT_MAX, Robot};

/// The end-effector target the resolved-rate law tracks, and the gripper command.
#[derive(Debug, Clone, Copy)]
pub struct Controller {
    /// Target end-effector position, m (cabin frame).
    pub target_pos: Vector,
    /// Target end-effector orientation (cabin frame).
    pub target_rot: Rotation,
    /// Gripper command in [-1, 1]: −1 open, +1 close.
    pub gripper: f32,
}

/// Rotation vector (axis × angle, shortest way) of a unit quaternion.
pub fn rotation_vector(q: Rotation) -> Vector {
    let q = if q.w < 0.0 { -q } else { q };
    let v = Vector::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-9 {
        return v * 2.0;
    }
    let angle = 2.0 * s.atan2(q.w);
    v * (angle / s)
}

fn clamp_norm(v: Vector, max: f32) -> Vector {
    let n = v.length();
    if n > max { v * (max / n) } else { v }
}

impl Controller {
    /// A controller holding the given pose with the gripper open.
    pub fn holding(pose: &Pose) -> Self {
        Self {
            target_pos: pose.translation,
            target_rot: pose.rotation,
            gripper: -1.0,
        }
    }

    /// Applies one (already clipped) 7-D action relative to the current pose `ee`.
    pub fn set_action(&mut self, ee: &Pose, action: &[f32; 7], params: &Params) {
        let dp = Vector::new(action[0], action[1], action[2]) * params.pos_scale;
        let dr = Vector::new(action[3], action[4], action[5]) * params.rot_scale;
        self.target_pos = ee.translation + dp;
        self.target_rot = (Rotation::from_scaled_axis(dr) * ee.rotation).normalize();
        self.gripper = action[6];
    }

    /// Joint rate command for the current state (the law in the module docs).
    pub fn joint_rates(
        &self,
        robot: &Robot,
        world: &PhysicsWorld,
        params: &Params,
    ) -> [f32; ARM_DOF] {
        let ee = robot.ee_pose(world);
        let q = robot.q(world);
        let e_p = clamp_norm(
            (self.target_pos - ee.translation) * params.k_pos,
            params.max_lin_speed,
        );
        let e_r = clamp_norm(
            rotation_vector(self.target_rot * ee.rotation.inverse()) * params.k_rot,
            params.max_ang_speed,
        );
        let twist = SVector::<f32, 6>::new(e_p.x, e_p.y, e_p.z, e_r.x, e_r.y, e_r.z);
        let j = robot.jacobian(world);
        let lam2 = params.dls_damping * params.dls_damping;
        let a = j * j.transpose() + SMatrix::<f32, 6, 6>::identity() * lam2;
        let Some(chol) = a.cholesky() else {
            return [0.0; ARM_DOF];
        };
        let jpinv = j.transpose() * chol.inverse();
        let mut qdot = jpinv * twist;
        let null = SMatrix::<f32, ARM_DOF, ARM_DOF>::identity() - jpinv * j;
        let mut home = SVector::<f32, ARM_DOF>::zeros();
        for i in 0..ARM_DOF {
            home[i] = params.k_null * (Q_HOME[i] - q[i]);
        }
        qdot += null * home;
        let mut out = [0.0; ARM_DOF];
        let mut scale = 1.0f32;
        for i in 0..ARM_DOF {
            let hi = params.k_limit * (Q_HI[i] - params.limit_margin - q[i]);
            let lo = params.k_limit * (Q_LO[i] + params.limit_margin - q[i]);
            out[i] = qdot[i].min(hi.max(0.0)).max(lo.min(0.0));
            scale = scale.max(out[i].abs() / QDOT_MAX[i]);
        }
        for v in &mut out {
            *v /= scale;
        }
        out
    }

    /// Writes the joint and finger motor commands for one physics step.
    pub fn apply(&self, robot: &Robot, world: &mut PhysicsWorld, params: &Params) {
        let qdot = self.joint_rates(robot, world, params);
        robot.set_joint_rates(world, &qdot);
        robot.set_gripper(world, self.gripper, params.finger_speed);
    }
}
