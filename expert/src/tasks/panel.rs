//! The `panel` expert: press the green button, then the red one, then pull the plug.
//!
//! What it is for: the phase machine over the observation (layout in `sim::tasks::panel`):
//! for each button, a stand-off in front of it, then a press with the closed fingers
//! until its progress flag latches (backing off and pressing again if it does not); then
//! a stand-off in front of the plug, reach, grip and pull it out along +x, re-gripping if
//! it slips. Modes: the side every part is approached from (front, from above, from
//! below). What it is not for: motion (the [`super::Motion`] QP).

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::Vector;
use sim::Env;

use super::{Base, FINE, Goal, Robot, TRANSIT, Timer, carrot, v3};
use crate::Result;
use crate::mpc::SolveStats;
use crate::policy::Expert;

/// Stand-off offsets from a part of the approach modes, m.
const STANDOFFS: [Vector; 3] = [
    Vector::new(0.05, 0.0, 0.0),
    Vector::new(0.045, 0.0, 0.03),
    Vector::new(0.045, 0.0, -0.03),
];
const MODES: [&str; 3] = ["front", "above", "below"];
/// Eef goal in front of a button's cap centre while pressing, m: the pad tips
/// (`PAD_HALF[2]` beyond the eef) end 9 mm behind the cap's face (12 mm in front of its
/// centre), within the 10 mm travel.
const PRESS: f32 = 0.012 + sim::robot::PAD_HALF[2] - 0.009;
/// Where the plug head is gripped, in front of its centre, m (pad tips clear the panel).
const GRIP_AT: f32 = 0.008;
/// How far ahead of the plug the pull aims, m.
const PULL: f32 = 0.03;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Stand-off in front of button 0 (green) or 1 (red).
    Front(usize),
    /// Pressing button 0 or 1.
    Press(usize),
    PlugFront,
    PlugReach,
    PlugGrip,
    Pull,
    Regrip,
}

/// The panel expert.
#[derive(Debug)]
pub(crate) struct Panel {
    base: Base,
    phase: Phase,
    timer: Timer,
}

impl Panel {
    /// A panel expert (mode drawn at reset).
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            base: Base::new(&MODES)?,
            phase: Phase::Front(0),
            timer: Timer::default(),
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
    }
}

impl Expert for Panel {
    fn reset(&mut self, _env: &Env, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.base.reset(obs, rng);
        self.enter(Phase::Front(0));
    }

    fn act(&mut self, _env: &Env, obs: &[f32]) -> Result<[f32; 7]> {
        let robot = Robot::read(obs);
        let buttons = [v3(obs, 9), v3(obs, 12)];
        let plug = v3(obs, 15);
        let flags = [obs[30] > 0.5, obs[31] > 0.5];
        let standoff = STANDOFFS[self.base.mode];
        let grip_at = plug + Vector::new(GRIP_AT, 0.0, 0.0);
        let near = |p: Vector, tol: f32| (p - robot.ee).length() < tol;
        let home = self.base.home;
        let (pos, weights, grip) = match self.phase {
            Phase::Front(i) => {
                if flags[i] {
                    self.enter(if i == 0 {
                        Phase::Front(1)
                    } else {
                        Phase::PlugFront
                    });
                } else if near(buttons[i] + standoff, 0.008) {
                    self.enter(Phase::Press(i));
                }
                (buttons[i] + standoff, TRANSIT, 1.0)
            }
            Phase::Press(i) => {
                if flags[i] {
                    self.enter(if i == 0 {
                        Phase::Front(1)
                    } else {
                        Phase::PlugFront
                    });
                } else if self.timer.tick(40) {
                    self.enter(Phase::Front(i));
                }
                let to = buttons[i] + Vector::new(PRESS, 0.0, 0.0);
                (carrot(robot.ee, to, 0.012), FINE, 1.0)
            }
            Phase::PlugFront => {
                if near(plug + standoff, 0.008) && robot.open() {
                    self.enter(Phase::PlugReach);
                }
                (plug + standoff, TRANSIT, -1.0)
            }
            Phase::PlugReach => {
                if near(grip_at, 0.005) {
                    self.enter(Phase::PlugGrip);
                } else if self.timer.tick(40) {
                    self.enter(Phase::Regrip);
                }
                (carrot(robot.ee, grip_at, 0.012), FINE, -1.0)
            }
            Phase::PlugGrip => {
                if self.timer.tick(8) {
                    let held = robot.closed_on_object() && near(grip_at, 0.015);
                    self.enter(if held { Phase::Pull } else { Phase::Regrip });
                }
                (grip_at, FINE, 1.0)
            }
            Phase::Pull => {
                if !near(grip_at, 0.02) || !robot.closed_on_object() {
                    self.enter(Phase::Regrip);
                }
                (grip_at + Vector::new(PULL, 0.0, 0.0), FINE, 1.0)
            }
            Phase::Regrip => {
                if robot.open() && self.timer.tick(3) {
                    self.enter(Phase::PlugFront);
                }
                (carrot(robot.ee, plug + standoff, 0.01), FINE, -1.0)
            }
        };
        self.base.act(&robot, (Goal::at(pos, home), weights, grip))
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Front(0) => "green-front",
            Phase::Front(_) => "red-front",
            Phase::Press(0) => "press-green",
            Phase::Press(_) => "press-red",
            Phase::PlugFront => "plug-front",
            Phase::PlugReach => "plug-reach",
            Phase::PlugGrip => "plug-grip",
            Phase::Pull => "pull",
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
