//! Simulation parameters: physics step, substeps, controller gains and force limits.
//!
//! What it is for: one place, with units, for every number that shapes the physics and the
//! low-level controller, shared by all tasks. What it is not for: task-specific numbers
//! (object sizes, reset ranges), which live in each task module.
//!
//! The defaults were chosen by measurement (`lsdppo bench sim`, the controller tests and
//! the 20-seed scripted sweep in `sim/tests/scripted.rs`): dt = 5 ms with 10 physics
//! steps per 20 Hz control step and 2 solver iterations. Alternatives measured on the
//! same machine (release build, random actions, a second job sharing the 2 cores):
//! - dt = 10 ms, 5 steps: about twice the throughput, but the scripted capping sequence
//!   then seated the lid on 1 of 20 seeds (20 of 20 at 5 ms) — rejected.
//! - 1 solver iteration: ≈ 1.4× the throughput (hatch 3685 vs 2543 control steps/s) with
//!   the same scripted success (drawer 17/20 vs 18/20); kept at 2 for margin in contact.
//! - Contact phases are the expensive part: with 12 iterations while touching, scripted
//!   contact-heavy episodes ran at ≈ 430–620 control steps/s (stow, cap, drawer) against
//!   ≈ 2000+ with random actions. Rapier's 4 internal PGS iterations with 4 extra solver
//!   iterations in contact ran those ≈ 1.5× faster but cost 30–40 % on random actions and
//!   dropped scripted stowing to 18/20 seeds — not adopted.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SimError};

/// Physics and controller parameters. Field docs give units and defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Params {
    /// Physics time step, s; default 0.005 (200 Hz).
    pub dt: f32,
    /// Physics steps per control step; default 10, so control runs at 1/(dt·substeps) = 20 Hz.
    pub substeps: usize,
    /// Rapier solver iterations per physics step; default 2.
    pub solver_iterations: usize,
    /// Extra solver iterations while the robot touches a graspable object; default 10
    /// (12 in all). With 2 iterations a squeezed object is not converged and is kicked at
    /// ≈ 2 cm/s when released. Scripted sequences over 20 seeds (stow/cap/drawer) reached
    /// success on 18/13/18 seeds with 8 iterations in all, 19/20/17 with 10, 20/20/18 with
    /// 12 and 16. Rapier applies the largest count to the whole world, so it is on only
    /// during contact; a physics step holding an object costs ≈ 4–5× a free one.
    pub free_object_iterations: usize,
    /// Relative motion below which rapier may reuse a pair's old contact points instead of
    /// recomputing them, m; default 0 (off). Rapier's default of 5 cm left stale contact
    /// normals that blocked a lid 3 mm above its seat.
    pub contact_recycle: f32,
    /// Natural frequency of contact constraints between dynamic bodies, Hz; default 150.
    /// Rapier's default (30 Hz) is mass-scaled and lets a 15 N finger sink ≈ 5 mm into a
    /// light object; 150 Hz keeps that below 0.5 mm. Contacts with fixed bodies use twice
    /// this value.
    pub contact_hz: f32,
    /// Penetration rapier tolerates without correcting it, m; default 0.001 (rapier's
    /// default of 5 mm is too coarse for millimetre seating).
    pub allowed_penetration: f32,
    /// Cap on the speed at which penetrations are pushed apart, m/s; default 0.02, so
    /// releasing a squeezed object does not spit it out.
    pub max_corrective_speed: f32,
    /// Action scale for the position part, m per unit action; default 0.05.
    pub pos_scale: f32,
    /// Action scale for the rotation part (axis-angle), rad per unit action; default 0.5.
    pub rot_scale: f32,
    /// Resolved-rate position gain, 1/s; default 20.
    pub k_pos: f32,
    /// Resolved-rate orientation gain, 1/s; default 15.
    pub k_rot: f32,
    /// Cap on the commanded end-effector speed, m/s; default 1.0.
    pub max_lin_speed: f32,
    /// Cap on the commanded end-effector angular speed, rad/s; default 3.0.
    pub max_ang_speed: f32,
    /// Damping of the damped least-squares inverse, (m or rad); default 0.05.
    pub dls_damping: f32,
    /// Null-space gain pulling the joints toward the home posture, 1/s; default 1.0.
    pub k_null: f32,
    /// Margin kept from every joint limit, rad; default 0.05.
    pub limit_margin: f32,
    /// Gain of the joint-limit velocity barrier, 1/s; default 10.
    pub k_limit: f32,
    /// Finger closing/opening speed, m/s; default 0.15.
    pub finger_speed: f32,
    /// Force cap of each finger motor, N; default 15.
    pub finger_force: f32,
    /// Friction coefficient of finger pads and graspable parts; default 1.0.
    pub friction: f32,
    /// Whether the grasp-stabilising constraint may engage (only while both fingers touch
    /// the object and the gripper closes); default true.
    pub grasp_assist: bool,
    /// Seeded air-flow disturbance on free objects (cube, lid): each control step, with
    /// probability 0.1, an impulse of this magnitude (N·s) in a random direction, drawn
    /// from the episode's seeded generator; 0 disables; default 0 (0.004 N·s changes a
    /// 0.2 kg cube's velocity by 2 cm/s).
    pub disturbance: f32,
}

impl Default for Params {
    fn default() -> Self {
        Self {
            dt: 0.005,
            substeps: 10,
            solver_iterations: 2,
            contact_hz: 150.0,
            contact_recycle: 0.0,
            free_object_iterations: 10,
            allowed_penetration: 0.001,
            max_corrective_speed: 0.02,
            pos_scale: 0.05,
            rot_scale: 0.5,
            k_pos: 20.0,
            k_rot: 15.0,
            max_lin_speed: 1.0,
            max_ang_speed: 3.0,
            dls_damping: 0.05,
            k_null: 1.0,
            limit_margin: 0.05,
            k_limit: 10.0,
            finger_speed: 0.15,
            finger_force: 15.0,
            friction: 1.0,
            grasp_assist: true,
            disturbance: 0.0,
        }
    }
}

impl Params {
    /// Control period, s: `dt · substeps` (0.05 by default).
    pub fn control_dt(&self) -> f32 {
        self.dt * self.substeps as f32
    }

    /// Checks that the numbers make sense before a world is built from them.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("dt", self.dt),
            ("contact_hz", self.contact_hz),
            ("allowed_penetration", self.allowed_penetration),
            ("max_corrective_speed", self.max_corrective_speed),
            ("pos_scale", self.pos_scale),
            ("rot_scale", self.rot_scale),
            ("k_pos", self.k_pos),
            ("k_rot", self.k_rot),
            ("max_lin_speed", self.max_lin_speed),
            ("max_ang_speed", self.max_ang_speed),
            ("finger_speed", self.finger_speed),
            ("finger_force", self.finger_force),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(SimError::InvalidParams(format!(
                    "{name} must be > 0, got {v}"
                )));
            }
        }
        if self.substeps == 0 || self.solver_iterations == 0 {
            return Err(SimError::InvalidParams(
                "substeps and solver_iterations must be at least 1".into(),
            ));
        }
        if !(self.disturbance.is_finite() && self.disturbance >= 0.0) {
            return Err(SimError::InvalidParams(format!(
                "disturbance must be >= 0, got {}",
                self.disturbance
            )));
        }
        Ok(())
    }
}
