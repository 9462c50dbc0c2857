//! The `stow` expert: catch the drifting cube, carry it to the container's opening, put it
//! in, let it come to rest, release and back out.
//!
//! What it is for: the phase machine over the observation (layout in `sim::tasks::stow`):
//! catch → carry (cube to a point in front of the opening) → insert (slowly, to the
//! placement spot, deeper than the hand can reach) → settle (the hand pressed against the
//! container's front until the cube is nearly at rest) → release (still pressed) →
//! retreat. A lost grasp during the carry goes back to the catch; a cube that ends up outside after the
//! release is caught again. Modes: the approach side of the catch (front, from above,
//! from below) times the placement height inside the container (low, middle, high).
//! What it is not for: catching and carrying (the shared [`super::carry`] core), motion
//! (the [`super::Motion`] QP) or episode bookkeeping.

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::Vector;
use sim::Env;

use super::carry::{Carrier, carry, catch_modes};
use super::{FINE, Goal, Robot, TRANSIT, Timer, carrot, descend, v3};
use crate::Result;
use crate::mpc::SolveStats;
use crate::policy::Expert;

/// Placement heights inside the container (z offset from the opening's centre), m.
const PLACES: [f32; 3] = [-0.025, 0.0, 0.025];
const MODES: [&str; 9] = catch_modes!("low", "mid", "high");
/// Depth of the placement spot behind the opening, m. The hand cannot take the cube
/// there: with the cube in the pads the hand stops about 4 cm inside the opening (the
/// cube's centre at ≈ 4.8 cm; medians over the 209 releases of 200 demonstrations), held
/// back by the container's front. Aiming deeper than it can go keeps the hand pressed
/// against that stop while the cube settles and the fingers open ([`PUSH`]).
const DEPTH: f32 = 0.07;
/// How far past the placement spot the settle and the release aim, m. In zero g a cube let
/// go by a moving hand keeps the hand's speed; a hand pressed against the container does
/// not move. With noise of std 0.03 in these phases (a stand-in for a learned policy's
/// wobble) the earlier expert (spot at a reachable 4.5 cm, hand held still while opening)
/// kept 39 of 60 attempts and this one 50 of 60; at 0.06 both about 35; 60 of 60 either
/// way without it (`RELEASE_NOISE=… expert_sweep seeds stow 60 0.1 0 0`, side by side).
const PUSH: f32 = 0.005;
/// Control steps after the release before a cube that is not at rest is caught again.
const RETRY: u32 = 16;
/// Cube speed counted as at rest, m/s (the task's threshold is 0.01).
const REST: f32 = 0.01;
/// Retreat speed, m per control step.
const RETREAT: f32 = 0.02;
/// Distance in front of the opening the cube is carried to first, m.
const FRONT: f32 = 0.07;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Catch,
    Carry,
    Insert,
    Settle,
    Release,
    Retreat,
}

/// The stow expert.
#[derive(Debug)]
pub(crate) struct Stow {
    carrier: Carrier,
    phase: Phase,
    timer: Timer,
}

impl Stow {
    /// A stow expert (mode drawn at reset).
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            carrier: Carrier::new(&MODES, PLACES.len())?,
            phase: Phase::Catch,
            timer: Timer::default(),
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
    }
}

impl Expert for Stow {
    fn reset(&mut self, _env: &Env, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.carrier.reset(obs, rng);
        self.enter(Phase::Catch);
    }

    fn act(&mut self, _env: &Env, obs: &[f32]) -> Result<[f32; 7]> {
        let robot = Robot::read(obs);
        let cube = v3(obs, 9);
        let vel = v3(obs, 16);
        let opening = cube - v3(obs, 25);
        let inside = obs[29] > 0.5;
        let obj = self.carrier.cube(cube, vel);
        let lift = Vector::new(0.0, 0.0, PLACES[self.carrier.variant()]);
        let front = opening + Vector::new(FRONT, 0.0, 0.0) + lift;
        let place = opening - Vector::new(DEPTH, 0.0, 0.0) + lift;
        let pushed = place - Vector::new(PUSH, 0.0, 0.0);
        let home = self.carrier.base.home;
        if matches!(self.phase, Phase::Carry | Phase::Insert | Phase::Settle)
            && !self.carrier.holding(&robot, &obj)
        {
            self.enter(Phase::Catch);
        }
        let command = match self.phase {
            Phase::Catch => {
                let (command, caught) = self.carrier.catching(&robot, &obj, home);
                if caught {
                    self.enter(Phase::Carry);
                }
                command
            }
            Phase::Carry => {
                if (front - cube).length() < 0.008 {
                    self.enter(Phase::Insert);
                }
                (Goal::at(carry(&robot, cube, front), home), TRANSIT, 1.0)
            }
            Phase::Insert => {
                if (place - cube).length() < 0.005 || (inside && self.timer.tick(30)) {
                    self.enter(Phase::Settle);
                }
                let to = descend(cube, place, Vector::X, 0.01);
                (Goal::at(carry(&robot, cube, to), home), FINE, 1.0)
            }
            Phase::Settle => {
                if vel.length() < 0.003 || self.timer.tick(30) {
                    self.enter(Phase::Release);
                }
                (Goal::at(carry(&robot, cube, pushed), home), FINE, 1.0)
            }
            Phase::Release => {
                // Open while the hand stays pressed against the container's front (the goal
                // is still beyond where it can go), then back out once the fingers are open.
                if robot.open() || self.timer.tick(6) {
                    self.enter(Phase::Retreat);
                }
                (Goal::at(carry(&robot, cube, pushed), home), FINE, -1.0)
            }
            Phase::Retreat => {
                // A cube that did not stay inside, or does not come to rest there, is
                // caught again and released once more.
                if self.timer.tick(RETRY) && (!inside || vel.length() > REST) {
                    self.carrier.catch_again();
                    self.enter(Phase::Catch);
                }
                let out = place + Vector::new(0.14, 0.0, 0.0);
                (
                    Goal::at(carrot(robot.ee, out, RETREAT), home),
                    TRANSIT,
                    -1.0,
                )
            }
        };
        self.carrier.base.act(&robot, command)
    }

    fn delicate(&self) -> bool {
        matches!(self.phase, Phase::Settle | Phase::Release | Phase::Retreat)
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Catch => self.carrier.catch_phase(),
            Phase::Carry => "carry",
            Phase::Insert => "insert",
            Phase::Settle => "settle",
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
