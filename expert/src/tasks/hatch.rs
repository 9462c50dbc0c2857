//! The `hatch` expert: grasp the lever handle, turn it past the latch, swing the hatch.
//!
//! What it is for: the phase machine over the observation (layout in `sim::tasks::hatch`):
//! approach a stand-off in front of the handle → reach → grip → turn the handle about the
//! panel normal until the latch frees → swing the hatch by pulling the handle along its
//! arc, turning the gripper with the hinge. A slipped grasp re-opens and re-approaches
//! along the hatch's current normal. Modes: the side the handle is approached from
//! (front, from above, from below). What it is not for: motion (the [`super::Motion`] QP).

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};
use sim::Env;

use super::{Base, FINE, Goal, Robot, TRANSIT, Timer, carrot, v3};
use crate::Result;
use crate::mpc::SolveStats;
use crate::policy::Expert;

/// Stand-off offsets (in the closed hatch's frame) of the approach modes, m.
const STANDOFFS: [Vector; 3] = [
    Vector::new(0.07, 0.0, 0.0),
    Vector::new(0.06, 0.0, 0.035),
    Vector::new(0.06, 0.0, -0.035),
];
const MODES: [&str; 3] = ["front", "above", "below"];
/// Handle angle at which the turn ends (the latch frees at 0.6 rad).
const TURNED: f32 = 0.75;
/// Handle angle the turn aims for, rad.
const TURN_AIM: f32 = 0.9;
/// Largest planned turn per step while turning the handle, rad.
const TURN_STEP: f32 = 0.08;
/// How far ahead along the arc the swing pulls the handle, m.
const PULL: f32 = 0.03;
/// Distance from the handle beyond which the grasp counts as slipped, m.
const SLIP: f32 = 0.025;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Approach,
    Reach,
    Grip,
    Turn,
    Swing,
    Regrip,
}

/// The hatch expert.
#[derive(Debug)]
pub(crate) struct Hatch {
    base: Base,
    phase: Phase,
    timer: Timer,
    slip: Timer,
    /// Gripper orientation and hinge angle when the turn ended.
    turned: (Rotation, f32),
}

impl Hatch {
    /// A hatch expert (mode drawn at reset).
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            base: Base::new(&MODES)?,
            phase: Phase::Approach,
            timer: Timer::default(),
            slip: Timer::default(),
            turned: (Rotation::IDENTITY, 0.0),
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
        self.slip.restart();
    }
}

impl Expert for Hatch {
    fn reset(&mut self, _env: &Env, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.base.reset(obs, rng);
        self.turned = (self.base.home, 0.0);
        self.enter(Phase::Approach);
    }

    fn act(&mut self, _env: &Env, obs: &[f32]) -> Result<[f32; 7]> {
        let robot = Robot::read(obs);
        let handle = v3(obs, 12);
        let hinge = obs[21];
        let lever = obs[22];
        // The hatch frame turns about the hinge axis (+z): approach along its normal.
        let swing = Rotation::from_rotation_z(hinge);
        let normal = swing * Vector::X;
        let standoff = handle + swing * STANDOFFS[self.base.mode];
        let grasp_rot = swing * self.base.home;
        let dist = (handle - robot.ee).length();
        if matches!(self.phase, Phase::Turn | Phase::Swing) {
            let lost = dist > SLIP || robot.fingers.iter().all(|f| *f < 0.004);
            if lost && self.slip.tick(2) {
                self.enter(Phase::Regrip);
            } else if !lost {
                self.slip.restart();
            }
        }
        let command = match self.phase {
            Phase::Approach => {
                if (standoff - robot.ee).length() < 0.01 && robot.open() {
                    self.enter(Phase::Reach);
                }
                let goal = Goal::at(standoff, grasp_rot).behind(-normal, handle + normal * 0.03);
                (goal, TRANSIT, -1.0)
            }
            Phase::Reach => {
                if dist < 0.004 {
                    self.enter(Phase::Grip);
                } else if self.timer.tick(40) {
                    self.enter(Phase::Regrip);
                }
                (
                    Goal::at(carrot(robot.ee, handle, 0.015), grasp_rot),
                    FINE,
                    -1.0,
                )
            }
            Phase::Grip => {
                if self.timer.tick(8) {
                    if robot.closed_on_object() {
                        self.enter(Phase::Turn);
                    } else {
                        self.enter(Phase::Regrip);
                    }
                }
                (Goal::at(handle, grasp_rot), FINE, 1.0)
            }
            Phase::Turn => {
                if lever > TURNED || hinge > 0.03 {
                    self.turned = (robot.rot, hinge);
                    self.enter(Phase::Swing);
                }
                let want = Rotation::from_axis_angle(normal, TURN_AIM - lever) * robot.rot;
                (Goal::at(handle, want).turning(TURN_STEP), FINE, 1.0)
            }
            Phase::Swing => {
                let (rot0, hinge0) = self.turned;
                let want = Rotation::from_rotation_z(hinge - hinge0) * rot0;
                (Goal::at(handle + normal * PULL, want), FINE, 1.0)
            }
            Phase::Regrip => {
                if robot.open() && self.timer.tick(4) {
                    self.enter(Phase::Approach);
                }
                (
                    Goal::at(carrot(robot.ee, standoff, 0.01), robot.rot),
                    FINE,
                    -1.0,
                )
            }
        };
        self.base.act(&robot, command)
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Approach => "approach",
            Phase::Reach => "reach",
            Phase::Grip => "grip",
            Phase::Turn => "turn",
            Phase::Swing => "swing",
            Phase::Regrip => "regrip",
        }
    }

    fn mode(&self) -> &'static str {
        self.base.mode_name()
    }

    fn mode_names(&self) -> &'static [&'static str] {
        self.base.mode_names()
    }

    fn restrict_modes(&mut self, names: &[String]) -> Result<()> {
        self.base.restrict_modes(names)
    }

    fn qp_stats(&self) -> &SolveStats {
        self.base.stats()
    }
}
