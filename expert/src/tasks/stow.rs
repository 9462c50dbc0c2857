//! The `stow` expert: catch the drifting cube, carry it to the container's opening, put it
//! in, let it come to rest, release and back out.
//!
//! What it is for: the phase machine over the observation (layout in `sim::tasks::stow`):
//! catch → carry (cube to a point in front of the opening) → insert (slowly, to the
//! placement spot) → settle (until the cube is nearly at rest) → release → retreat. A lost
//! grasp during the carry goes back to the catch; a cube that ends up outside after the
//! release is caught again. Modes: the approach side of the catch (front, from above,
//! from below) times the placement height inside the container (low, middle, high).
//! What it is not for: motion (the [`super::Motion`] QP) or episode bookkeeping.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};
use sim::Env;

use super::catch::{Catch, Object};
use super::{FINE, Goal, MATCH, Motion, Robot, TRANSIT, Timer, carrot, descend, v3};
use crate::Result;
use crate::mpc::SolveStats;
use crate::policy::Expert;

/// Catch stand-offs (offset from the grasp point, m) of the approach modes.
pub(crate) const APPROACHES: [Vector; 3] = [
    Vector::new(0.08, 0.0, 0.0),
    Vector::new(0.07, 0.0, 0.04),
    Vector::new(0.07, 0.0, -0.04),
];
/// Placement heights inside the container (z offset from the opening's centre), m.
const PLACES: [f32; 3] = [-0.025, 0.0, 0.025];
const MODES: [&str; 9] = [
    "front/low",
    "front/mid",
    "front/high",
    "above/low",
    "above/mid",
    "above/high",
    "below/low",
    "below/mid",
    "below/high",
];
/// Depth of the placement spot behind the opening, m.
const DEPTH: f32 = 0.045;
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
    motion: Motion,
    catch: Catch,
    phase: Phase,
    timer: Timer,
    mode: usize,
    home: Rotation,
}

impl Stow {
    /// A stow expert (mode drawn at reset).
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            motion: Motion::new()?,
            catch: Catch::new(APPROACHES[0]),
            phase: Phase::Catch,
            timer: Timer::default(),
            mode: 0,
            home: Rotation::IDENTITY,
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
    }
}

impl Expert for Stow {
    fn reset(&mut self, _env: &Env, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.mode = rng.random_range(0..MODES.len());
        self.catch = Catch::new(APPROACHES[self.mode / PLACES.len()]);
        self.phase = Phase::Catch;
        self.timer.restart();
        self.home = Robot::read(obs).rot;
        self.motion.reset();
    }

    fn act(&mut self, _env: &Env, obs: &[f32]) -> Result<[f32; 7]> {
        let robot = Robot::read(obs);
        let cube = v3(obs, 9);
        let vel = v3(obs, 16);
        let opening = cube - v3(obs, 25);
        let inside = obs[29] > 0.5;
        let obj = Object {
            grasp: self.catch.cube_grasp(cube),
            vel,
        };
        let lift = Vector::new(0.0, 0.0, PLACES[self.mode % PLACES.len()]);
        let front = opening + Vector::new(FRONT, 0.0, 0.0) + lift;
        let place = opening - Vector::new(DEPTH, 0.0, 0.0) + lift;
        // Moving the held cube to `p` means moving the gripper by `p − cube`.
        let carry = |p: Vector| robot.ee + (p - cube);
        if matches!(self.phase, Phase::Carry | Phase::Insert | Phase::Settle)
            && !self.catch.keep(&robot, &obj)
        {
            self.enter(Phase::Catch);
        }
        let (goal, weights, grip) = match self.phase {
            Phase::Catch => match self.catch.step(&robot, &obj, self.home) {
                Some(g) => g,
                None => {
                    self.enter(Phase::Carry);
                    (Goal::at(robot.ee, self.home), MATCH, 1.0)
                }
            },
            Phase::Carry => {
                if (front - cube).length() < 0.008 {
                    self.enter(Phase::Insert);
                }
                (Goal::at(carry(front), self.home), TRANSIT, 1.0)
            }
            Phase::Insert => {
                if (place - cube).length() < 0.005 || (inside && self.timer.tick(30)) {
                    self.enter(Phase::Settle);
                }
                let to = descend(cube, place, Vector::X, 0.01);
                (Goal::at(carry(to), self.home), FINE, 1.0)
            }
            Phase::Settle => {
                if vel.length() < 0.003 || self.timer.tick(30) {
                    self.enter(Phase::Release);
                }
                (Goal::at(carry(place), self.home), FINE, 1.0)
            }
            Phase::Release => {
                // Open with the hand held still (one step, then back out).
                if self.timer.tick(0) {
                    self.enter(Phase::Retreat);
                }
                (Goal::at(robot.ee, self.home), TRANSIT, -1.0)
            }
            Phase::Retreat => {
                // A cube that did not stay inside, or does not come to rest there, is
                // caught again and released once more.
                if self.timer.tick(RETRY) && (!inside || vel.length() > REST) {
                    self.catch.restart();
                    self.enter(Phase::Catch);
                }
                let out = place + Vector::new(0.14, 0.0, 0.0);
                (
                    Goal::at(carrot(robot.ee, out, RETREAT), self.home),
                    TRANSIT,
                    -1.0,
                )
            }
        };
        self.motion.act(&robot, &goal, weights, grip)
    }

    fn delicate(&self) -> bool {
        matches!(self.phase, Phase::Settle | Phase::Release | Phase::Retreat)
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Catch => self.catch.phase().name(),
            Phase::Carry => "carry",
            Phase::Insert => "insert",
            Phase::Settle => "settle",
            Phase::Release => "release",
            Phase::Retreat => "retreat",
        }
    }

    fn mode(&self) -> &'static str {
        MODES[self.mode]
    }

    fn qp_stats(&self) -> &SolveStats {
        self.motion.stats()
    }
}
