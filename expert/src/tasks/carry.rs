//! The catch-and-carry core of the stow, cap and drawer experts: catch a drifting free
//! object, then move it by moving the hand that holds it.
//!
//! What it is for: the state those three experts share — the [`Base`] (motion layer, mode,
//! home orientation) and the [`Catch`] phase machine — with the mode split into the catch's
//! approach side ([`APPROACHES`]) and a task variant (placement height, alignment height,
//! drop spot); the catch phase as one call that says when the object is held; the grasp
//! check of the phases that carry it; and the geometry of carrying (a held object goes
//! where the hand takes it). What it is not for: what each task does with the object once
//! it is held (its own phases), or catching itself ([`super::catch`]).

use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};

use super::catch::{APPROACHES, Catch, Object};
use super::{Base, Command, Goal, MATCH, Robot};
use crate::Result;

/// The mode names of a catch-and-carry expert from its variant names: every variant
/// after `front/`, then after `above/`, then after `below/` — the order of
/// [`APPROACHES`] and of [`Carrier::new`]'s mode split.
macro_rules! catch_modes {
    ($($variant:literal),+ $(,)?) => {
        [
            $(concat!("front/", $variant),)+
            $(concat!("above/", $variant),)+
            $(concat!("below/", $variant),)+
        ]
    };
}
pub(crate) use catch_modes;

/// A catch-and-carry expert's shared state.
#[derive(Debug)]
pub(crate) struct Carrier {
    /// Motion layer, mode and home orientation.
    pub(crate) base: Base,
    catch: Catch,
    /// Task variants per approach side.
    variants: usize,
    /// Whether catches guard against pushing the object.
    guard: bool,
    /// Whether catches close in along their approach axis.
    axial: bool,
}

impl Carrier {
    /// The shared state of an expert with `modes` named approach-major (every variant of
    /// the front approach, then above, then below) over `variants` task variants.
    pub(crate) fn new(modes: &'static [&'static str], variants: usize) -> Result<Self> {
        debug_assert_eq!(modes.len(), APPROACHES.len() * variants);
        Ok(Self {
            base: Base::new(modes)?,
            catch: Catch::new(APPROACHES[0]),
            variants,
            guard: false,
            axial: false,
        })
    }

    /// This carrier with the catch's push guard on or off ([`Catch::guard_pushes`]).
    pub(crate) fn guard_pushes(mut self, on: bool) -> Self {
        self.guard = on;
        self.catch = self.catch.guard_pushes(on);
        self
    }

    /// This carrier with the catch closing in along its approach axis or not
    /// ([`Catch::close_on_axis`]).
    pub(crate) fn close_on_axis(mut self, on: bool) -> Self {
        self.axial = on;
        self.catch = self.catch.close_on_axis(on);
        self
    }

    /// Starts an episode: draws the mode and starts a fresh catch from its approach side.
    pub(crate) fn reset(&mut self, obs: &[f32], rng: &mut ChaCha8Rng) {
        self.base.reset(obs, rng);
        self.catch = Catch::new(APPROACHES[self.base.mode / self.variants])
            .guard_pushes(self.guard)
            .close_on_axis(self.axial);
    }

    /// The task variant of the mode drawn at reset (0 ≤ variant < `variants`).
    pub(crate) fn variant(&self) -> usize {
        self.base.mode % self.variants
    }

    /// A cube centred at `centre` moving at `vel`, as the catch sees it (grasp point shifted
    /// out along the approach, [`Catch::cube_grasp`]).
    pub(crate) fn cube(&self, centre: Vector, vel: Vector) -> Object {
        Object {
            grasp: self.catch.cube_grasp(centre),
            vel,
        }
    }

    /// One step of the catch phase, approaching with the hand at home orientation. Returns
    /// the command and whether the object is now held; on the step it becomes held the
    /// hand holds still at orientation `hold` with the fingers closed, and the caller moves
    /// on to its first carrying phase.
    pub(crate) fn catching(
        &mut self,
        robot: &Robot,
        obj: &Object,
        hold: Rotation,
    ) -> (Command, bool) {
        match self.catch.step(robot, obj, self.base.home) {
            Some(command) => (command, false),
            None => ((Goal::at(robot.ee, hold), MATCH, 1.0), true),
        }
    }

    /// In a phase that carries the object: whether it is still held. False once the grasp
    /// has been lost for a few steps; the catch then starts over by re-opening, and the
    /// caller goes back to its catch phase.
    pub(crate) fn holding(&mut self, robot: &Robot, obj: &Object) -> bool {
        self.catch.keep(robot, obj)
    }

    /// Makes the next catch phase start over from the approach (after a release that did
    /// not leave the object where it belongs).
    pub(crate) fn catch_again(&mut self) {
        self.catch.restart();
    }

    /// Name of the catch's current phase (for the catch phase's log name).
    pub(crate) fn catch_phase(&self) -> &'static str {
        self.catch.phase().name()
    }
}

/// Where the hand goes to bring the held object's point `at` (m) to `to`: moving the
/// object by `to − at` means moving the hand by the same.
pub(crate) fn carry(robot: &Robot, at: Vector, to: Vector) -> Vector {
    robot.ee + (to - at)
}

#[cfg(test)]
mod tests {
    /// The mode names are part of what generation reports (per-mode counts): the macro
    /// must spell the tables the experts used to write out by hand.
    #[test]
    fn catch_modes_spell_approach_major_names() {
        let stow: [&str; 9] = catch_modes!("low", "mid", "high");
        assert_eq!(
            stow,
            [
                "front/low",
                "front/mid",
                "front/high",
                "above/low",
                "above/mid",
                "above/high",
                "below/low",
                "below/mid",
                "below/high",
            ]
        );
        let cap: [&str; 6] = catch_modes!("near", "far");
        assert_eq!(
            cap,
            [
                "front/near",
                "front/far",
                "above/near",
                "above/far",
                "below/near",
                "below/far",
            ]
        );
    }
}
