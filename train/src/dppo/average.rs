//! A running (exponential) average of the fine-tuned actor weights, kept beside a
//! fine-tuning run as a shadow: PPO never reads it, so a run with the average follows
//! exactly the trajectory of the same run without it, and the two can be compared on one
//! training run. After each iteration i the average becomes
//! `avg_i = d·avg_(i−1) + (1 − d)·actor_i`, starting from the actor the run starts with.
//!
//! Why: at the full training scope consecutive fine-tuned policies differ by an approximate
//! KL of 2–10 · 10⁻³ and their validation swings by ±0.1 (docs/RESULTS.md "Scope"); an
//! average over the last ≈ 1/(1 − d) iterations is one way to keep the drift and drop the
//! swing. What it is not for: the optimiser's own state, or the pretraining EMA (which is
//! per gradient step, in `crate::optim::ema_update`).
//!
//! The average lives in its own file (magic `LSDPAVG1`, CRC as every state file) so that
//! the fine-tuning state's format stays as it is. It is written after the state; a run cut
//! off between the two writes leaves the average one iteration behind the state, which
//! [`ActorAverage::resume`] repairs from the state's actor — every other mismatch is
//! refused.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::layers::ParamSet;
use crate::optim::ema_update;
use crate::{Error, Result};

/// Magic of average files.
const MAGIC: &[u8; 8] = b"LSDPAVG1";

/// The running average of the actor weights after `iteration` fine-tuning iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActorAverage {
    /// Weight d of the previous average in each update, in (0, 1).
    pub decay: f32,
    /// Iterations folded in.
    pub iteration: u32,
    /// The averaged weights (the same tensors as the actor).
    pub params: ParamSet,
}

impl ActorAverage {
    /// The average of one policy: `actor` after `iteration` iterations.
    pub fn new(decay: f32, actor: &ParamSet, iteration: u32) -> Result<Self> {
        if !(decay > 0.0 && decay < 1.0) {
            return Err(Error::Config("the actor average's decay must be in (0, 1)"));
        }
        Ok(Self {
            decay,
            iteration,
            params: actor.clone(),
        })
    }

    /// Folds in `actor` after iteration `iteration`, which must be the next one.
    pub fn update(&mut self, actor: &ParamSet, iteration: u32) -> Result<()> {
        if iteration != self.iteration + 1 {
            return Err(Error::Config(
                "the actor average takes the iterations in order, one at a time",
            ));
        }
        if !self.params.same_shapes(actor) {
            return Err(Error::Config(
                "the actor average and the actor have different tensors",
            ));
        }
        ema_update(&mut self.params, actor, self.decay);
        self.iteration = iteration;
        Ok(())
    }

    /// Writes the average (atomically, with a CRC).
    pub fn save(&self, path: &Path) -> Result<()> {
        crate::files::save(path, MAGIC, self)
    }

    /// Reads an average written by [`ActorAverage::save`].
    pub fn load(path: &Path) -> Result<Self> {
        crate::files::load(path, MAGIC, "actor average")
    }

    /// The average at `path` brought to a resumed state: after `iteration` iterations with
    /// `actor`, the run's decay `decay`. An average one iteration behind (cut off between
    /// the state's write and its own) is caught up with `actor`; another decay, other
    /// tensors or any other iteration are refused with the file named.
    pub fn resume(path: &Path, decay: f32, actor: &ParamSet, iteration: u32) -> Result<Self> {
        let mut avg = Self::load(path)?;
        let bad = |reason: String| Error::BadFile {
            path: path.to_path_buf(),
            reason,
        };
        if avg.decay.to_bits() != decay.to_bits() {
            return Err(bad(format!(
                "the average was kept with decay {}, not {decay}",
                avg.decay
            )));
        }
        if !avg.params.same_shapes(actor) {
            return Err(bad("its tensors are not the actor's".into()));
        }
        if avg.iteration + 1 == iteration {
            avg.update(actor, iteration)?;
        }
        if avg.iteration != iteration {
            return Err(bad(format!(
                "the average is at iteration {}, the fine-tuning state at {iteration}",
                avg.iteration
            )));
        }
        Ok(avg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::Mat;

    fn set(v: &[f32]) -> ParamSet {
        let mut p = ParamSet::new();
        p.tensors.push(Mat::from_row_slice(1, v.len(), v));
        p.names.push("w".into());
        p
    }

    #[test]
    fn update_moves_toward_the_actor_by_one_minus_decay() {
        let mut a = ActorAverage::new(0.75, &set(&[0.0, 4.0]), 0).unwrap();
        a.update(&set(&[4.0, 0.0]), 1).unwrap();
        assert_eq!(a.params.tensors[0].as_slice(), &[1.0, 3.0]);
        a.update(&set(&[4.0, 0.0]), 2).unwrap();
        assert_eq!(a.params.tensors[0].as_slice(), &[1.75, 2.25]);
        assert_eq!(a.iteration, 2);
    }

    #[test]
    fn refuses_bad_decay_order_and_shapes() {
        for d in [0.0, 1.0, -0.5, f32::NAN] {
            assert!(ActorAverage::new(d, &set(&[1.0]), 0).is_err(), "decay {d}");
        }
        let mut a = ActorAverage::new(0.5, &set(&[1.0]), 3).unwrap();
        assert!(a.update(&set(&[1.0]), 3).is_err());
        assert!(a.update(&set(&[1.0]), 5).is_err());
        assert!(a.update(&set(&[1.0, 2.0]), 4).is_err());
        assert_eq!(a.iteration, 3);
        assert_eq!(a.params.tensors[0].as_slice(), &[1.0]);
    }

    #[test]
    fn resume_catches_up_one_iteration_and_refuses_the_rest() {
        let dir = std::env::temp_dir().join(format!("lsdppo-avg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("actor.avg");
        let a = ActorAverage::new(0.5, &set(&[0.0]), 4).unwrap();
        a.save(&path).unwrap();
        // Same iteration: as saved.
        assert_eq!(
            ActorAverage::resume(&path, 0.5, &set(&[8.0]), 4).unwrap(),
            a
        );
        // One behind: caught up with the state's actor.
        let r = ActorAverage::resume(&path, 0.5, &set(&[8.0]), 5).unwrap();
        assert_eq!((r.iteration, r.params.tensors[0][0]), (5, 4.0));
        // Two behind, ahead, another decay, other tensors: refused, naming the file.
        for (d, actor, it) in [
            (0.5, set(&[8.0]), 6),
            (0.5, set(&[8.0]), 3),
            (0.9, set(&[8.0]), 4),
            (0.5, set(&[8.0, 1.0]), 4),
        ] {
            let e = ActorAverage::resume(&path, d, &actor, it).unwrap_err();
            assert!(e.to_string().contains("actor.avg"), "{e}");
        }
        // A damaged file is refused too.
        std::fs::write(&path, b"LSDPAVG1 not an average").unwrap();
        assert!(ActorAverage::resume(&path, 0.5, &set(&[8.0]), 4).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
