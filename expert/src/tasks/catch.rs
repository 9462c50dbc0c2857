//! Catching a drifting, tumbling free object: the phase machine the stow, cap and drawer
//! experts share.
//!
//! What it is for: come to a stand-off beside the object's grasp point (moving with it,
//! kept outside an approach plane so the fingers do not sweep through it), close in
//! slowly while matching its velocity, squeeze, and check the grasp — re-opening and
//! trying again when the fingers closed on nothing or the object slipped later. What it
//! is not for: what happens to the object once held (each task's own phases).

use rapier3d::prelude::{Rotation, Vector};

use super::{Goal, MATCH, Robot, TRANSIT, Timer, carrot, descend};
use crate::mpc::MpcWeights;

/// Stand-offs (offset from the grasp point, m) of the three approach sides a catch can take:
/// from the front, from above and from below. The experts that catch name their modes
/// `front/…`, `above/…`, `below/…` in this order.
pub(crate) const APPROACHES: [Vector; 3] = [
    Vector::new(0.08, 0.0, 0.0),
    Vector::new(0.07, 0.0, 0.04),
    Vector::new(0.07, 0.0, -0.04),
];
/// Closing-in speed cap: metres per control step the goal runs ahead of the gripper.
const CLOSE_STEP: f32 = 0.01;
/// Distance to the stand-off point that counts as arrived, m.
const AT_STANDOFF: f32 = 0.008;
/// Distance to the grasp point at which the squeeze starts, m.
const AT_GRASP: f32 = 0.005;
/// Control steps of squeezing before the grasp is checked.
const SQUEEZE_STEPS: u32 = 8;
/// Control steps of closing in before giving up and backing off.
const CLOSE_LIMIT: u32 = 60;
/// Largest gripper–grasp-point distance of a held object, m.
const HOLD_DIST: f32 = 0.03;
/// Shift of a cube's grasp point out of its centre along the approach, m.
const CUBE_OUT: f32 = 0.008;
/// Consecutive steps without a hold before a held object counts as lost.
const LOST_STEPS: u32 = 3;
/// Change of the object's velocity since the close-in began that means the hand is
/// pushing it, m/s (a free object in zero g keeps its drift velocity until touched).
const PUSHED: f32 = 0.03;
/// Grasp-point distance under which a pushed object is squeezed at once, m (beyond it the
/// hand backs off instead of chasing it).
const PUSHED_GRASP: f32 = 0.015;

/// Where the catch is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    /// Moving to the stand-off beside the object.
    Approach,
    /// Closing in on the grasp point at the object's velocity.
    CloseIn,
    /// Squeezing the fingers.
    Squeeze,
    /// Opening after a missed or lost grasp, backing off.
    Reopen,
    /// The object is held.
    Held,
}

impl Phase {
    /// Phase name for logs.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::Approach => "approach",
            Self::CloseIn => "close-in",
            Self::Squeeze => "squeeze",
            Self::Reopen => "reopen",
            Self::Held => "held",
        }
    }
}

/// The object as the catch sees it this step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Object {
    /// Where the gripper's pad centre should be when it closes, m.
    pub(crate) grasp: Vector,
    /// Linear velocity of the object, m/s.
    pub(crate) vel: Vector,
}

/// The catch phase machine.
#[derive(Debug, Clone)]
pub(crate) struct Catch {
    phase: Phase,
    timer: Timer,
    lost: u32,
    /// Offset from the grasp point to the stand-off point (direction of approach), m.
    standoff: Vector,
    /// The object's velocity when the close-in began (the drift the hand matches), m/s.
    drift: Vector,
    /// Whether the close-in guards against pushing the object ([`Catch::guard_pushes`]).
    guard: bool,
    /// Whether the close-in runs along the approach axis ([`Catch::close_on_axis`]).
    axial: bool,
}

impl Catch {
    /// A catch that approaches from `standoff` (offset from the grasp point, m).
    pub(crate) fn new(standoff: Vector) -> Self {
        Self {
            phase: Phase::Approach,
            timer: Timer::default(),
            lost: 0,
            standoff,
            drift: Vector::ZERO,
            guard: false,
            axial: false,
        }
    }

    /// This catch closing in along its approach axis: the goal is the point on the axis
    /// through the grasp point `CLOSE_STEP` nearer than the hand, so an offset across the
    /// axis is removed at once rather than in proportion to the advance. The pads open
    /// 4 cm either side of the eef and a tumbling cube reaches 3.5 cm from its centre:
    /// a hand that arrived off the axis by more than 5 mm touched the cube with a pad,
    /// and the chase after the push drove it out of reach (drawer over seeds 0–9: pooled
    /// 0.988 → 0.993). The cap's lid did worse with it (seeds 0–4: 4 → 8 failures), so
    /// each expert chooses.
    pub(crate) fn close_on_axis(mut self, on: bool) -> Self {
        self.axial = on;
        self
    }

    /// This catch with the push guard on: during the close-in the hand keeps the drift
    /// velocity it saw before contact, and once the object is pushed it squeezes (grasp
    /// point between the fingers) or backs off instead of chasing it. It helps the cap's
    /// lid, which a chasing hand spun away (cap over seeds 0–9: lowest seed 0.91 → 0.94),
    /// and hurts the drawer's cube, which the chase usually ends up grasping (drawer seeds
    /// 0–1: 0.95 / 0.92 → 0.90 / 0.86), so each expert chooses.
    pub(crate) fn guard_pushes(mut self, on: bool) -> Self {
        self.guard = on;
        self
    }

    /// Grasp point for a cube centred at `centre`: shifted out along the approach
    /// direction, so a tumbling cube's corners (up to 3.5 cm from its centre) keep clear
    /// of the palm (4 cm behind the pad centre) under a noisy hand.
    pub(crate) fn cube_grasp(&self, centre: Vector) -> Vector {
        centre + self.standoff.normalize_or_zero() * CUBE_OUT
    }

    /// Current phase.
    pub(crate) fn phase(&self) -> Phase {
        self.phase
    }

    fn enter(&mut self, phase: Phase) {
        self.phase = phase;
        self.timer.restart();
        self.lost = 0;
    }

    /// Whether the fingers hold the object at its grasp point.
    fn holds(robot: &Robot, obj: &Object) -> bool {
        robot.closed_on_object() && (obj.grasp - robot.ee).length() < HOLD_DIST
    }

    /// While held: checks the grasp and falls back to re-opening once it is lost for a
    /// few steps. Returns true while the object is still held.
    pub(crate) fn keep(&mut self, robot: &Robot, obj: &Object) -> bool {
        if self.phase != Phase::Held {
            return false;
        }
        if Self::holds(robot, obj) {
            self.lost = 0;
        } else {
            self.lost += 1;
            if self.lost >= LOST_STEPS {
                self.enter(Phase::Reopen);
                return false;
            }
        }
        true
    }

    /// Starts over from the approach (e.g. after the task released the object).
    pub(crate) fn restart(&mut self) {
        self.enter(Phase::Reopen);
    }

    /// The goal, weights and gripper command while catching; `None` once held.
    pub(crate) fn step(
        &mut self,
        robot: &Robot,
        obj: &Object,
        rot: Rotation,
    ) -> Option<(Goal, MpcWeights, f32)> {
        let standoff = obj.grasp + self.standoff;
        let dir = self.standoff.normalize_or_zero();
        match self.phase {
            Phase::Approach => {
                if (standoff - robot.ee).length() < AT_STANDOFF && robot.open() {
                    self.enter(Phase::CloseIn);
                    self.drift = obj.vel;
                }
                let near = (standoff - robot.ee).length() < 0.04;
                let goal = Goal::at(standoff, rot)
                    .moving(obj.vel)
                    .behind(-dir, obj.grasp + self.standoff * 0.5);
                Some((goal, if near { MATCH } else { TRANSIT }, -1.0))
            }
            Phase::CloseIn => {
                // With the guard, the hand does not match the object's current velocity
                // (touching it, that chases a push: the hand speeds the object up, then
                // follows it faster) but the drift it saw before contact, and a push
                // either closes the fingers (grasp point between them) or backs off.
                let dist = (obj.grasp - robot.ee).length();
                let pushed = self.guard && (obj.vel - self.drift).length() > PUSHED;
                if dist < AT_GRASP || (pushed && dist < PUSHED_GRASP) {
                    self.enter(Phase::Squeeze);
                } else if pushed || self.timer.tick(CLOSE_LIMIT) {
                    self.enter(Phase::Reopen);
                }
                let matched = if self.guard { self.drift } else { obj.vel };
                let to = if self.axial {
                    descend(robot.ee, obj.grasp, dir, CLOSE_STEP)
                } else {
                    carrot(robot.ee, obj.grasp, CLOSE_STEP)
                };
                let goal = Goal::at(to, rot).moving(matched);
                Some((goal, MATCH, -1.0))
            }
            Phase::Squeeze => {
                if self.timer.tick(SQUEEZE_STEPS) {
                    if Self::holds(robot, obj) {
                        self.enter(Phase::Held);
                        return None;
                    }
                    self.enter(Phase::Reopen);
                }
                Some((Goal::at(obj.grasp, rot).moving(obj.vel), MATCH, 1.0))
            }
            Phase::Reopen => {
                if robot.open() && self.timer.tick(3) {
                    self.enter(Phase::Approach);
                }
                let back = carrot(robot.ee, standoff, CLOSE_STEP);
                Some((Goal::at(back, rot).moving(obj.vel), MATCH, -1.0))
            }
            Phase::Held => None,
        }
    }
}
