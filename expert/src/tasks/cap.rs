//! The `cap` expert: catch the drifting lid by its knob, align it above the container's
//! mouth, lower it onto the rim, press, release and back away.
//!
//! What it is for: the phase machine over the observation (layout in `sim::tasks::cap`):
//! catch (shared with stow and drawer) → align (lid to a point on the mouth axis, turned
//! to the nearest quarter turn of the mouth's orientation) → descend (slowly, along the
//! mouth axis) → press (a few mm into the seat so the lid is pinned on the rim whatever
//! the jitter) → release → retreat. A lost grasp goes back to the catch; a lid that is
//! not seated after the release is caught again. Modes: the approach side of the catch
//! (front, from above, from below) times the height of the alignment point above the
//! mouth (near, far). What it is not for: catching and carrying (the shared
//! [`super::carry`] core) or motion (the [`super::Motion`] QP).

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};
use sim::Env;

use super::carry::{Carrier, carry, catch_modes};
use super::catch::Object;
use super::{FINE, Goal, Robot, TRANSIT, Timer, carrot, descend, quat, v3};
use crate::Result;
use crate::mpc::SolveStats;
use crate::policy::Expert;

/// Heights of the alignment point above the seat, m.
const HEIGHTS: [f32; 2] = [0.04, 0.07];
const MODES: [&str; 6] = catch_modes!("near", "far");
/// Grasp point beyond the knob's centre along the lid axis, m. The pads reach 2.5 cm
/// past the grasp point toward the plate and the hand keeps its home orientation, so the
/// tips clear the plate's face by this less 5 mm, and the 9 cm plate tilted by θ comes
/// 4.5 cm·tan θ nearer at its edges: at 1 cm the tips touched a lid tilted by more than
/// about 6° (it starts tilted by up to 10° and turns), and each touch pushed the lid on;
/// at 1.5 cm they clear it to about 12°, and the pads still cover 3 of the knob's 4 cm.
const KNOB_OUT: f32 = 0.015;
/// How far past the seat the press aims, m.
const PRESS: f32 = 0.002;
/// Height above the seat the lid is held at before the release, m.
const RELAX: f32 = 0.0005;
/// Control steps the press is eased off for (more lets a noisy hand lift the lid).
const RELAX_STEPS: u32 = 1;
/// Descent speed, m per control step.
const DESCEND_STEP: f32 = 0.004;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Catch,
    Align,
    Descend,
    Press,
    Relax,
    Release,
    Retreat,
}

/// The cap expert.
#[derive(Debug)]
pub(crate) struct Cap {
    carrier: Carrier,
    phase: Phase,
    timer: Timer,
    seated: Timer,
}

impl Cap {
    /// A cap expert (mode drawn at reset).
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            carrier: Carrier::new(&MODES, HEIGHTS.len())?.guard_pushes(true),
            phase: Phase::Catch,
            timer: Timer::default(),
            seated: Timer::default(),
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
        self.seated.restart();
    }
}

/// The quarter turn of `mouth` about its own x axis closest to `lid`.
fn nearest_fit(mouth: Rotation, lid: Rotation) -> Rotation {
    let mut best = mouth;
    let mut best_angle = f32::INFINITY;
    for k in 0..4 {
        let r = mouth * Rotation::from_rotation_x(k as f32 * std::f32::consts::FRAC_PI_2);
        let a = r.angle_between(lid);
        if a < best_angle {
            best = r;
            best_angle = a;
        }
    }
    best
}

impl Expert for Cap {
    fn reset(&mut self, _env: &Env, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.carrier.reset(obs, rng);
        self.enter(Phase::Catch);
    }

    fn act(&mut self, _env: &Env, obs: &[f32]) -> Result<[f32; 7]> {
        let robot = Robot::read(obs);
        let lid = v3(obs, 9);
        let lid_rot = quat(obs, 12);
        let vel = v3(obs, 16);
        let knob = robot.ee - v3(obs, 22);
        let seat = lid - v3(obs, 25);
        let mouth = (lid_rot * quat(obs, 28)).normalize();
        let seated = obs[33] > 0.5;
        let axis = mouth * Vector::X;
        let obj = Object {
            grasp: knob + lid_rot * Vector::X * KNOB_OUT,
            vel,
        };
        // The gripper turn that brings the lid onto its nearest fit with the mouth.
        let fit = nearest_fit(mouth, lid_rot);
        let align = (fit * lid_rot.inverse() * robot.rot).normalize();
        let tilt = fit.angle_between(lid_rot);
        let above = seat + axis * HEIGHTS[self.carrier.variant()];
        let pressed = seat - axis * PRESS;
        if matches!(self.phase, Phase::Align | Phase::Descend | Phase::Press)
            && !self.carrier.holding(&robot, &obj)
        {
            self.enter(Phase::Catch);
        }
        let command = match self.phase {
            Phase::Catch => {
                // Once caught, hold still at the hand's current orientation.
                let (command, caught) = self.carrier.catching(&robot, &obj, robot.rot);
                if caught {
                    self.enter(Phase::Align);
                }
                command
            }
            Phase::Align => {
                let off = (above - lid).length();
                let late = self.timer.tick(60);
                if (off < 0.004 && tilt < 0.03) || (late && off < 0.008 && tilt < 0.05) {
                    self.enter(Phase::Descend);
                }
                (
                    Goal::at(carry(&robot, lid, above), align).turning(0.15),
                    TRANSIT,
                    1.0,
                )
            }
            Phase::Descend => {
                // Lower the lid onto the mouth and keep a light push along its axis: the
                // lip has 2 mm of clearance a side, less than a noisy hand's jitter, and
                // drops in as soon as the jitter centres it.
                let height = (lid - seat).dot(axis);
                let lateral = (lid - seat - axis * height).length();
                if height < 0.002 || seated {
                    self.enter(Phase::Press);
                } else if lateral > 0.015 || tilt > 0.1 || self.timer.tick(100) {
                    self.enter(Phase::Align);
                }
                (
                    Goal::at(
                        carry(&robot, lid, descend(lid, pressed, axis, DESCEND_STEP)),
                        align,
                    )
                    .turning(0.05),
                    FINE,
                    1.0,
                )
            }
            Phase::Press => {
                if seated {
                    if self.seated.tick(2) {
                        self.enter(Phase::Relax);
                    }
                } else {
                    self.seated.restart();
                }
                if self.timer.tick(30) {
                    // Not seating: lift back to the alignment point and try again.
                    self.enter(Phase::Align);
                }
                (
                    Goal::at(carry(&robot, lid, pressed), align).turning(0.05),
                    FINE,
                    1.0,
                )
            }
            Phase::Relax => {
                // Ease off the press before letting go: a lid pressed into the rim is
                // pushed back out at the contact's corrective speed once released.
                if self.timer.tick(RELAX_STEPS) {
                    self.enter(Phase::Release);
                }
                (
                    Goal::at(carry(&robot, lid, seat + axis * RELAX), align).turning(0.05),
                    FINE,
                    1.0,
                )
            }
            Phase::Release => {
                if robot.open() && self.timer.tick(2) {
                    self.enter(Phase::Retreat);
                }
                // Keep the lid at the eased-off height while the fingers open: the pads
                // still touch the knob for a few steps and drag the lid with the hand, so
                // the hand follows the lid's position (closed loop) rather than holding
                // its own. Both succeed without noise; with noise of std 0.03 in these
                // phases (a stand-in for a learned policy's wobble) holding its own pose
                // kept 39 of 60 attempts and this 58 of 60, at 0.06 31 and 52
                // (`RELEASE_NOISE=… expert_sweep seeds cap 60 0.1 0 0`, side by side).
                (
                    Goal::at(carry(&robot, lid, seat + axis * RELAX), align).turning(0.05),
                    FINE,
                    -1.0,
                )
            }
            Phase::Retreat => {
                if !seated && self.timer.tick(12) {
                    self.carrier.catch_again();
                    self.enter(Phase::Catch);
                }
                let out = seat + axis * 0.15;
                (Goal::at(carrot(robot.ee, out, 0.01), robot.rot), FINE, -1.0)
            }
        };
        self.carrier.base.act(&robot, command)
    }

    fn delicate(&self) -> bool {
        matches!(
            self.phase,
            Phase::Press | Phase::Relax | Phase::Release | Phase::Retreat
        )
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Catch => self.carrier.catch_phase(),
            Phase::Align => "align",
            Phase::Descend => "descend",
            Phase::Press => "press",
            Phase::Relax => "relax",
            Phase::Release => "release",
            Phase::Retreat => "retreat",
        }
    }

    fn mode(&self) -> &'static str {
        self.carrier.base.mode_name()
    }

    fn mode_names(&self) -> &'static [&'static str] {
        self.carrier.base.mode_names()
    }

    fn restrict_modes(&mut self, names: &[String]) -> Result<()> {
        self.carrier.base.restrict_modes(names)
    }

    fn qp_stats(&self) -> &SolveStats {
        self.carrier.base.stats()
    }
}
