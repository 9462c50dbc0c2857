//! The `drawer` expert: open the drawer by its handle, catch the tumbling cube, put it in
//! the drawer, release, and push the drawer shut.
//!
//! What it is for: the phase machine over the observation (layout in `sim::tasks::drawer`):
//! handle stand-off → reach → grip → pull open → let go → back off (out in front of the
//! cube) → catch (shared; closing in along the approach axis) → above the drawer (over
//! the handle's top from its side) → lower in (palm beside the handle) → release → back
//! out → shove the handle shut with the closed fingers. Fallbacks: a handle that slips while pulling is gripped again; a lost
//! cube is caught again; a cube that leaves the drawer before it is shut is caught again
//! (re-opening the drawer first if it is no longer open enough). Modes: the approach side
//! of the catch (front, from above, from below) times the drop spot in the drawer (far
//! end, high, far and high). What it is not for: catching and carrying (the shared
//! [`super::carry`] core) or motion (the [`super::Motion`] QP).

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::Vector;
use sim::Env;

use super::carry::{Carrier, carry, catch_modes};
use super::{FINE, Goal, Robot, TRANSIT, Timer, carrot, descend, v3};
use crate::Result;
use crate::mpc::SolveStats;
use crate::policy::Expert;

/// Drop spots (offsets from the drawer's interior centre, m): toward the far end, high,
/// far and high. Not toward the handle end (the 18 cm palm would sit on the handle) and
/// not low (out of the arm's reach with the gripper pointing at the wall). All 3 cm
/// further from the handle than the expert itself needs: a pretrained policy pushed the
/// drawer shut with its palm on the handle bar in 8 of its 16 failures over 30 episodes
/// (`PUSHES=1 release_probe BLOB drawer 30`: the eef 7–10 cm from the handle along y while
/// carrying the cube, where [`PALM_CLEAR`] allows 10.5 cm), so the demonstrations keep a
/// wider margin than the expert's own 5 mm; [`OPEN_TO`] grew by as much so the far spots
/// stay as far from the cabinet's cover.
const SPOTS: [Vector; 3] = [
    Vector::new(0.0, -0.06, 0.0),
    Vector::new(0.0, -0.03, 0.03),
    Vector::new(0.0, -0.06, 0.03),
];
const MODES: [&str; 9] = catch_modes!("far", "high", "far-high");
/// Where the handle bar is gripped, in front of its centre (near its top), m.
const GRIP_AT: Vector = Vector::new(0.018, 0.0, 0.0);
/// Stand-off in front of the handle, m.
const HANDLE_FRONT: Vector = Vector::new(0.06, 0.0, 0.0);
/// Where the eef shoves the handle from: beside its outer (+y) face (half width 1 cm;
/// closed pads reach 1 cm either side of the eef), level with its upper half, m.
const SHOVE_AT: Vector = Vector::new(0.01, 0.025, 0.0);
/// How far past the handle face the shove aims each step, m.
const SHOVE_STEP: f32 = 0.03;
/// Opening at which the pull stops, m (the task latches "opened" at 0.15; travel 0.25).
const OPEN_TO: f32 = 0.23;
/// Opening below which a cube that escaped needs the drawer opened again, m.
const REOPEN: f32 = 0.15;
/// Height of the drop point above the drawer's interior centre, m.
const DROP_DEPTH: f32 = 0.005;
/// Lateral distance from the point above the drop beyond which the cube is carried over
/// at [`CLEAR`] above it, m.
const SIDE_CLEAR: f32 = 0.03;
/// Extra height of the carry over the drawer, m.
const CLEAR: f32 = 0.05;
/// Control steps of lowering without the cube inside before it is lifted and lowered again.
const LOWER_LIMIT: u32 = 60;
/// Height above the cube (along x) the hand backs off to from the handle before the catch,
/// m: the catch's stand-offs are 7–8 cm out, the pad tips reach 2.5 cm beyond the eef.
const CATCH_FRONT: f32 = 0.1;
/// Height above the drop point the cube is carried to first, m.
const ABOVE: f32 = 0.06;
/// Distance along y from the handle's centre within which a carried cube counts as on the
/// handle's side of the drawer, m: the handle's half width (0.01), a tumbling cube's
/// reach from its centre (up to 0.035) and a margin.
const HANDLE_SIDE: f32 = 0.06;
/// Height above the handle's centre a cube on the handle's side is carried at before it
/// moves across to the drop point, m: the bar stands 3 cm above its centre, a cube's
/// corners reach 3.5 cm from its centre, and a margin.
const HANDLE_TOP: f32 = 0.08;
/// Offset along y from the handle's centre beyond which the eef may not go toward the
/// handle while it carries the cube into the drawer, m: the palm is 18 cm wide along the
/// hand's y (world y at home; half width 0.09) and the handle bar 2 cm (half 0.01), and
/// the bar stands 6 cm above the rim on the +y end wall, so a hand lowered more than
/// 5 mm to +y of the drawer's centre line puts its palm on the bar's top and stalls with
/// the cube above the rim (the `high` spot is on the centre line, and an off-centre grasp
/// shifts the hand by up to a centimetre). 5 mm margin.
const PALM_CLEAR: f32 = -(0.09 + 0.01 + 0.005);

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Front,
    Reach,
    Grip,
    Pull,
    LetGo,
    BackOff,
    Catch,
    Above,
    Lower,
    Release,
    Out,
    /// Above the handle's outer (+y) side, fingers closed.
    ShoveFront,
    /// Pushing the handle toward −y until the drawer is shut.
    Shove,
}

/// The drawer expert.
#[derive(Debug)]
pub(crate) struct Drawer {
    carrier: Carrier,
    phase: Phase,
    timer: Timer,
    outside: Timer,
    /// Steps of the current lowering with the cube outside the drawer.
    lowering: Timer,
}

impl Drawer {
    /// A drawer expert (mode drawn at reset).
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            carrier: Carrier::new(&MODES, SPOTS.len())?.close_on_axis(true),
            phase: Phase::Front,
            timer: Timer::default(),
            outside: Timer::default(),
            lowering: Timer::default(),
        })
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
        self.lowering.restart();
    }
}

impl Expert for Drawer {
    fn reset(&mut self, _env: &Env, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.carrier.reset(obs, rng);
        self.outside.restart();
        self.enter(Phase::Front);
    }

    fn act(&mut self, _env: &Env, obs: &[f32]) -> Result<[f32; 7]> {
        let robot = Robot::read(obs);
        let opening = obs[9];
        let handle = v3(obs, 10);
        let cube = v3(obs, 16);
        let drawer = cube - v3(obs, 22);
        let vel = v3(obs, 25);
        let inside = obs[29] > 0.5;
        let obj = self.carrier.cube(cube, vel);
        let mut drop = drawer + Vector::new(DROP_DEPTH, 0.0, 0.0) + SPOTS[self.carrier.variant()];
        // Keep the palm beside the handle: the cube goes where, with the hand's offset
        // from it, the eef stays PALM_CLEAR to −y of the handle's centre.
        drop.y = drop.y.min(handle.y + PALM_CLEAR + (cube.y - robot.ee.y));
        let grip_at = handle + GRIP_AT;
        let near = |p: Vector, tol: f32| (p - robot.ee).length() < tol;
        // A cube that left the drawer after the release is caught again.
        if matches!(self.phase, Phase::Out | Phase::ShoveFront | Phase::Shove) {
            if !inside && self.outside.tick(4) {
                self.outside.restart();
                self.carrier.catch_again();
                self.enter(if opening < REOPEN {
                    Phase::Front
                } else {
                    Phase::Catch
                });
            } else if inside {
                self.outside.restart();
            }
        }
        if matches!(self.phase, Phase::Above | Phase::Lower) && !self.carrier.holding(&robot, &obj)
        {
            self.enter(Phase::Catch);
        }
        let home = self.carrier.base.home;
        let command = match self.phase {
            Phase::Front => {
                if near(handle + HANDLE_FRONT, 0.008) && robot.open() {
                    self.enter(Phase::Reach);
                }
                (Goal::at(handle + HANDLE_FRONT, home), TRANSIT, -1.0)
            }
            Phase::Reach => {
                if near(grip_at, 0.005) {
                    self.enter(Phase::Grip);
                } else if self.timer.tick(40) {
                    self.enter(Phase::Front);
                }
                (Goal::at(carrot(robot.ee, grip_at, 0.012), home), FINE, -1.0)
            }
            Phase::Grip => {
                if self.timer.tick(8) {
                    let held = robot.closed_on_object() && near(grip_at, 0.015);
                    self.enter(if held { Phase::Pull } else { Phase::Front });
                }
                (Goal::at(grip_at, home), FINE, 1.0)
            }
            Phase::Pull => {
                if opening > OPEN_TO {
                    self.enter(Phase::LetGo);
                } else if !near(grip_at, 0.02) {
                    self.enter(Phase::Front);
                }
                (
                    Goal::at(grip_at + Vector::new(0.0, 0.04, 0.0), home),
                    FINE,
                    1.0,
                )
            }
            Phase::LetGo => {
                if robot.open() && self.timer.tick(3) {
                    self.enter(Phase::BackOff);
                }
                (Goal::at(robot.ee, home), FINE, -1.0)
            }
            Phase::BackOff => {
                // Out in front of the cube before the catch: its stand-off is on the
                // cube's far (+x) side, and the straight path there from the handle swept
                // the fingers past the tumbling cube and knocked it away.
                let away = Vector::new(
                    (handle.x + 0.08).max(cube.x + CATCH_FRONT),
                    handle.y,
                    handle.z,
                );
                if near(away, 0.01) {
                    self.enter(Phase::Catch);
                }
                (Goal::at(carrot(robot.ee, away, 0.02), home), TRANSIT, -1.0)
            }
            Phase::Catch => {
                let (command, caught) = self.carrier.catching(&robot, &obj, home);
                if caught {
                    self.enter(Phase::Above);
                }
                command
            }
            Phase::Above => {
                // Far to the side of the drop point, carry the cube over it higher up
                // first: a straight path swept the cube across the open drawer's end
                // and pushed the drawer shut under it.
                let above = drop + Vector::new(ABOVE, 0.0, 0.0);
                let off = cube - above;
                let side = Vector::new(0.0, off.y, off.z).length();
                // A cube caught on the handle's side (+y) of the drawer is lifted clear
                // of the handle's top before it moves across: carried straight back, it
                // hit the handle and pushed the drawer shut.
                let over = handle.x + HANDLE_TOP;
                let to = if cube.y > handle.y - HANDLE_SIDE {
                    self.timer.restart();
                    if cube.x < over - 0.005 {
                        Vector::new(over + 0.005, cube.y, cube.z)
                    } else {
                        Vector::new(over, above.y, above.z)
                    }
                } else if side > SIDE_CLEAR && off.x < CLEAR {
                    above + Vector::new(CLEAR, 0.0, 0.0)
                } else {
                    above
                };
                if off.length() < 0.008 || self.timer.tick(40) {
                    self.enter(Phase::Lower);
                }
                (Goal::at(carry(&robot, cube, to), home), TRANSIT, 1.0)
            }
            Phase::Lower => {
                // A cube lowered from a point it did not quite reach (the late exit of
                // Above) can catch on the drawer's rim and pin the arm: lift it back
                // above the drop point and lower it again.
                if (drop - cube).length() < 0.005 || (inside && self.timer.tick(40)) {
                    self.enter(Phase::Release);
                } else if !inside && self.lowering.tick(LOWER_LIMIT) {
                    self.enter(Phase::Above);
                }
                (
                    Goal::at(
                        carry(&robot, cube, descend(cube, drop, Vector::X, 0.01)),
                        home,
                    ),
                    FINE,
                    1.0,
                )
            }
            Phase::Release => {
                if robot.open() && self.timer.tick(3) {
                    self.enter(Phase::Out);
                }
                (Goal::at(robot.ee, home), FINE, -1.0)
            }
            Phase::Out => {
                // High enough that the pad tips clear the handle's top on the way over.
                let up = drop + Vector::new(0.13, 0.0, 0.0);
                if near(up, 0.012) {
                    self.enter(Phase::ShoveFront);
                }
                (Goal::at(carrot(robot.ee, up, 0.02), home), FINE, -1.0)
            }
            Phase::ShoveFront => {
                // Shut it at once by shoving the handle with the closed fingers: a cube
                // released with a noisy hand drifts and would leave an open drawer.
                let above = handle + SHOVE_AT + Vector::new(0.06, 0.01, 0.0);
                if near(above, 0.01) {
                    self.enter(Phase::Shove);
                }
                (Goal::at(carrot(robot.ee, above, 0.03), home), TRANSIT, 1.0)
            }
            Phase::Shove => {
                let at = handle + SHOVE_AT;
                if self.timer.tick(60) {
                    self.enter(Phase::ShoveFront);
                }
                // Down beside the handle first, then push it along −y.
                let push = if robot.ee.x - at.x > 0.01 {
                    at + Vector::new(0.0, 0.01, 0.0)
                } else {
                    at - Vector::new(0.0, SHOVE_STEP, 0.0)
                };
                (Goal::at(push, home), FINE, 1.0)
            }
        };
        self.carrier.base.act(&robot, command)
    }

    fn delicate(&self) -> bool {
        matches!(self.phase, Phase::Lower | Phase::Release | Phase::Out)
    }

    fn phase(&self) -> &'static str {
        match self.phase {
            Phase::Front => "handle-front",
            Phase::Reach => "handle-reach",
            Phase::Grip => "handle-grip",
            Phase::Pull => "pull",
            Phase::LetGo => "let-go",
            Phase::BackOff => "back-off",
            Phase::Catch => self.carrier.catch_phase(),
            Phase::Above => "above",
            Phase::Lower => "lower",
            Phase::Release => "release",
            Phase::Out => "out",
            Phase::ShoveFront => "shove-front",
            Phase::Shove => "shove",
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
