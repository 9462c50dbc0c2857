//! The five task experts, their construction by task name, and the pieces they share.
//!
//! What it is for: [`make_expert`] (the one place that names every task), reading the
//! robot part of an observation, turning a phase's goal (a position that may drift, an
//! orientation, an optional approach half-space) into the 7-D action through one
//! [`EefMpc`] per expert, and the per-task phase machines in the submodules. The
//! free-object catch (intercept, velocity-match, squeeze, re-grasp) is written once in
//! [`catch`], and the catch-and-carry state the stow, cap and drawer experts share in
//! [`carry`]; [`Base`] is what every expert keeps besides its phases. Task modules use
//! these shared pieces and never each other. What it is not for: the [`Expert`] interface
//! ([`crate::policy`]), the QP itself ([`crate::mpc`]) or running episodes
//! ([`mod@crate::generate`]).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};

use crate::mpc::{EefMpc, MpcConfig, MpcTarget, MpcWeights, SolveStats};
use crate::policy::Expert;
use crate::{ExpertError, Result};

pub(crate) mod cap;
pub(crate) mod carry;
pub(crate) mod catch;
pub(crate) mod drawer;
pub(crate) mod hatch;
pub(crate) mod panel;
pub(crate) mod stow;

/// The expert of task `name` (one of [`sim::TASK_NAMES`]).
pub fn make_expert(name: &str) -> Result<Box<dyn Expert>> {
    sim::task_index(name)?;
    match name {
        "cap" => Ok(Box::new(cap::Cap::new()?)),
        "drawer" => Ok(Box::new(drawer::Drawer::new()?)),
        "hatch" => Ok(Box::new(hatch::Hatch::new()?)),
        "panel" => Ok(Box::new(panel::Panel::new()?)),
        "stow" => Ok(Box::new(stow::Stow::new()?)),
        _ => Err(ExpertError::Config("no expert for this task yet")),
    }
}

/// Finger opening (each finger, m) above which the gripper counts as open: the
/// simulator's [`sim::robot::FULLY_OPEN`] (0.038, 2 mm short of full travel). Stricter than
/// the 0.03 m the stow and cap success predicates call released
/// ([`sim::robot::RELEASE_OPENING`]): the expert waits for a fully open hand before it
/// closes in again.
pub(crate) const OPEN: f32 = sim::robot::FULLY_OPEN;

/// MPC horizon of the experts, control steps: three steps cover the resolved-rate
/// controller's settling (63 % per step) and keep the QP at 18 variables, which is what
/// brings the solve under the 200 µs budget.
pub(crate) const HORIZON: usize = 3;

/// Cost weights for free moves: fast, position first.
pub(crate) const TRANSIT: MpcWeights = MpcWeights {
    pos: 400.0,
    rot: 40.0,
    vel: 0.0,
    effort: 0.02,
    smooth: 0.05,
};

/// Cost weights near and in contact with a drifting object: the gripper's velocity is
/// pulled toward the object's so the fingers do not knock it away.
pub(crate) const MATCH: MpcWeights = MpcWeights {
    pos: 400.0,
    rot: 40.0,
    vel: 1.0,
    effort: 0.02,
    smooth: 0.2,
};

/// Cost weights for slow, precise moves (seating, pressing): smoother actions.
pub(crate) const FINE: MpcWeights = MpcWeights {
    pos: 400.0,
    rot: 60.0,
    vel: 0.0,
    effort: 0.05,
    smooth: 0.5,
};

/// A 3-vector from an observation at index `i`.
pub(crate) fn v3(obs: &[f32], i: usize) -> Vector {
    Vector::new(obs[i], obs[i + 1], obs[i + 2])
}

/// A quaternion (x, y, z, w) from an observation at index `i`.
pub(crate) fn quat(obs: &[f32], i: usize) -> Rotation {
    Rotation::from_xyzw(obs[i], obs[i + 1], obs[i + 2], obs[i + 3]).normalize()
}

/// The robot part of an observation: eef position, orientation and finger openings.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Robot {
    /// End-effector position, m.
    pub(crate) ee: Vector,
    /// End-effector orientation.
    pub(crate) rot: Rotation,
    /// Opening of each finger, m.
    pub(crate) fingers: [f32; 2],
}

impl Robot {
    /// Reads the first 9 entries of an observation.
    pub(crate) fn read(obs: &[f32]) -> Self {
        Self {
            ee: v3(obs, 0),
            rot: quat(obs, 3),
            fingers: [obs[7], obs[8]],
        }
    }

    /// Both fingers open.
    pub(crate) fn open(&self) -> bool {
        self.fingers.iter().all(|f| *f > OPEN)
    }

    /// The fingers stopped on something (neither fully closed nor open): a 4 cm cube
    /// held across a face diagonal leaves each finger ≈ 3.3 cm open.
    pub(crate) fn closed_on_object(&self) -> bool {
        self.fingers.iter().all(|f| (0.004..0.037).contains(f))
    }
}

/// `v` shortened to at most `max` (m or rad).
pub(crate) fn clamp_len(v: Vector, max: f32) -> Vector {
    let n = v.length();
    if n > max { v * (max / n) } else { v }
}

/// A point `max` (m) at most from `from` toward `to`: a carrot for slow, straight moves.
pub(crate) fn carrot(from: Vector, to: Vector, max: f32) -> Vector {
    from + clamp_len(to - from, max)
}

/// A point that comes from `from` toward `to` along `axis` (unit) by at most `step` (m),
/// with the offset across the axis removed at once: for slow insertions whose lateral
/// error must not be throttled by the speed cap.
pub(crate) fn descend(from: Vector, to: Vector, axis: Vector, step: f32) -> Vector {
    let height = (from - to).dot(axis);
    to + axis * (height - step).max(0.0)
}

/// World-frame rotation vector taking `current` to `target` (shortest way), rad.
pub(crate) fn rot_err(current: Rotation, target: Rotation) -> Vector {
    sim::controller::rotation_vector(target * current.inverse())
}

/// What the end effector should do this control step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Goal {
    /// Goal position now, m.
    pub(crate) pos: Vector,
    /// Goal velocity, m/s.
    pub(crate) vel: Vector,
    /// Goal orientation.
    pub(crate) rot: Rotation,
    /// Largest rotation taken toward `rot` in one step's plan, rad (a carrot).
    pub(crate) max_turn: f32,
    /// Approach half-space: normal toward the goal and a point on the plane.
    pub(crate) approach: Option<(Vector, Vector)>,
}

impl Goal {
    /// A fixed goal pose.
    pub(crate) fn at(pos: Vector, rot: Rotation) -> Self {
        Self {
            pos,
            vel: Vector::ZERO,
            rot,
            max_turn: 1.0,
            approach: None,
        }
    }

    /// The same goal drifting at `vel` (m/s).
    pub(crate) fn moving(self, vel: Vector) -> Self {
        Self { vel, ..self }
    }

    /// The same goal turning at most `max` rad per plan.
    pub(crate) fn turning(self, max: f32) -> Self {
        Self {
            max_turn: max,
            ..self
        }
    }

    /// The same goal behind an approach plane (normal toward the goal, point on it).
    pub(crate) fn behind(self, normal: Vector, point: Vector) -> Self {
        Self {
            approach: Some((normal, point)),
            ..self
        }
    }
}

fn arr(v: Vector) -> [f64; 3] {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

/// The motion layer of one expert: its MPC, built once and re-weighted per phase.
#[derive(Debug)]
pub(crate) struct Motion {
    mpc: EefMpc,
}

impl Motion {
    /// Builds the MPC with the default configuration.
    pub(crate) fn new() -> Result<Self> {
        Ok(Self {
            mpc: EefMpc::new(
                MpcConfig {
                    horizon: HORIZON,
                    ..MpcConfig::default()
                },
                TRANSIT,
            )?,
        })
    }

    /// Starts an episode: forgets the previous action and the solve statistics.
    pub(crate) fn reset(&mut self) {
        self.mpc.reset();
        self.mpc.stats = SolveStats::default();
    }

    /// Solve statistics so far.
    pub(crate) fn stats(&self) -> &SolveStats {
        &self.mpc.stats
    }

    /// One control step toward `goal` under `weights`, with gripper command `grip`.
    pub(crate) fn act(
        &mut self,
        robot: &Robot,
        goal: &Goal,
        weights: MpcWeights,
        grip: f32,
    ) -> Result<[f32; 7]> {
        self.mpc.set_weights(weights)?;
        let target = MpcTarget {
            pos: arr(goal.pos),
            vel: arr(goal.vel),
            rot_err: arr(clamp_len(rot_err(robot.rot, goal.rot), goal.max_turn)),
            approach: goal
                .approach
                .map(|(n, c)| (arr(n.normalize_or_zero()), arr(c))),
        };
        let u = self.mpc.solve(arr(robot.ee), &target)?;
        Ok([u[0], u[1], u[2], u[3], u[4], u[5], grip])
    }
}

/// What a phase asks for in one control step: the end-effector goal, the cost weights and
/// the gripper command (−1 open … +1 close).
pub(crate) type Command = (Goal, MpcWeights, f32);

/// What every expert keeps besides its phase machine: the motion layer, the mode drawn at
/// reset (an index into the expert's table of mode names) and the hand's orientation at
/// reset, which most phases hold.
#[derive(Debug)]
pub(crate) struct Base {
    motion: Motion,
    modes: &'static [&'static str],
    /// Index of the mode drawn at reset.
    pub(crate) mode: usize,
    /// The modes reset draws from, ascending (all of them unless restricted).
    allowed: Vec<usize>,
    /// Orientation of the hand at reset.
    pub(crate) home: Rotation,
}

impl Base {
    /// The shared state of an expert whose modes are named `modes` (mode drawn at reset).
    pub(crate) fn new(modes: &'static [&'static str]) -> Result<Self> {
        Ok(Self {
            motion: Motion::new()?,
            modes,
            mode: 0,
            allowed: (0..modes.len()).collect(),
            home: Rotation::IDENTITY,
        })
    }

    /// Starts an episode: draws the mode (the one draw from `rng`), takes the hand's
    /// orientation in `obs` as home and forgets the motion layer's history.
    pub(crate) fn reset(&mut self, obs: &[f32], rng: &mut ChaCha8Rng) {
        // With every mode allowed this is the unrestricted draw, value for value.
        self.mode = self.allowed[rng.random_range(0..self.allowed.len())];
        self.home = Robot::read(obs).rot;
        self.motion.reset();
    }

    /// One control step carrying out `command`.
    pub(crate) fn act(&mut self, robot: &Robot, command: Command) -> Result<[f32; 7]> {
        let (goal, weights, grip) = command;
        self.motion.act(robot, &goal, weights, grip)
    }

    /// Name of the mode drawn at reset.
    pub(crate) fn mode_name(&self) -> &'static str {
        self.modes[self.mode]
    }

    /// Every mode's name.
    pub(crate) fn mode_names(&self) -> &'static [&'static str] {
        self.modes
    }

    /// Draws only the modes named in `names` from the next reset on (each named once or
    /// more, in any order); an empty list or a name the expert does not have is refused.
    pub(crate) fn restrict_modes(&mut self, names: &[String]) -> Result<()> {
        let mut keep = Vec::with_capacity(names.len());
        for name in names {
            let Some(i) = self.modes.iter().position(|m| m == name) else {
                return Err(ExpertError::UnknownMode {
                    mode: name.clone(),
                    known: self.modes.join(", "),
                });
            };
            keep.push(i);
        }
        if keep.is_empty() {
            return Err(ExpertError::Config(
                "a mode restriction needs at least one mode",
            ));
        }
        keep.sort_unstable();
        keep.dedup();
        self.allowed = keep;
        Ok(())
    }

    /// Solve statistics so far.
    pub(crate) fn stats(&self) -> &SolveStats {
        self.motion.stats()
    }
}

/// A counter of control steps spent in a phase.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Timer(u32);

impl Timer {
    /// Restarts the count.
    pub(crate) fn restart(&mut self) {
        self.0 = 0;
    }

    /// Counts one step; true once more than `n` steps were counted.
    pub(crate) fn tick(&mut self, n: u32) -> bool {
        self.0 += 1;
        self.0 > n
    }
}
