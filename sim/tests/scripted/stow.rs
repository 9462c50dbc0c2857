//! Task II: catch the drifting cube, carry it into the container, settle, release, retreat.

use rapier3d::prelude::*;
use sim::{Env, Params};

use crate::Catch;
use crate::common::*;

pub(crate) fn script(seed: u64) -> Result<usize, String> {
    let mut env = Env::new("stow", Params::default()).unwrap();
    let mut obs = env.reset(seed);
    let home_rot = quat(&obs);
    let mut c = Catch::new();
    for t in 0..env.spec().max_episode_steps {
        let ee = v3(&obs, 0);
        let cube = v3(&obs, 9);
        let vel = v3(&obs, 16);
        let opening = cube - v3(&obs, 25);
        let goal = opening - Vector::new(0.03, 0.0, 0.0);
        let (target, grip) = match c.grab(ee, cube, vel) {
            Some(x) => x,
            None => match c.phase {
                3 => {
                    let front = ee + (opening + Vector::new(0.06, 0.0, 0.0) - cube);
                    if (front - ee).length() < 0.006 {
                        c.phase = 4;
                    }
                    (front, 1.0)
                }
                4 => {
                    let t = ee + (goal - cube);
                    if (goal - cube).length() < 0.004 {
                        c.phase = 5;
                    }
                    (t, 1.0)
                }
                5 => {
                    // Settle with the cube still held until it is nearly at rest.
                    if vel.length() < 0.003 {
                        c.phase = 6;
                    }
                    (ee + (goal - cube), 1.0)
                }
                6 => {
                    c.wait += 1;
                    if c.wait > 6 {
                        c.phase = 7;
                    }
                    (ee, -1.0)
                }
                _ => (ee + Vector::new(0.005, 0.0, 0.0), -1.0),
            },
        };
        let rot = turn_toward(quat(&obs), home_rot, 1.0);
        let s = step(&mut env, &action(toward(ee, target, 1.0), rot, grip));
        obs = s.obs;
        if t % 10 == 0 || (5..8).contains(&c.phase) {
            log!(
                "t {t} phase {} d {:.4} pinched {} inside {} v {:?} assist {} r {:.3}",
                c.phase,
                (cube - ee).length(),
                obs[28],
                obs[29],
                v3(&obs, 16),
                s.info.grasp_assist,
                s.reward
            );
        }
        if s.success {
            log!("stow success at step {t}");
            return Ok(t);
        }
    }
    Err(format!(
        "stow failed; phase {}, cube {:?}",
        c.phase,
        v3(&obs, 9)
    ))
}
