//! Task V: open the drawer by its handle, stow the cube, push the drawer shut.

use rapier3d::prelude::*;
use sim::{Env, Params};

use crate::common::*;
use crate::{Catch, clamp_step};

/// How far above the drawer's interior centre the cube is released, m.
const GOAL_DEPTH: f32 = 0.005;
pub(crate) fn script(seed: u64) -> Result<usize, String> {
    let mut env = Env::new("drawer", Params::default()).unwrap();
    let mut obs = env.reset(seed);
    let home_rot = quat(&obs);
    let mut phase = 0;
    let mut wait = 0;
    let mut c = Catch::new();
    // Grasp the bar near its top so the open pads stay clear of the cover.
    let grip_at = Vector::new(0.018, 0.0, 0.0);
    for t in 0..env.spec().max_episode_steps {
        let ee = v3(&obs, 0);
        let opening = obs[9];
        let handle = v3(&obs, 10);
        let cube = v3(&obs, 16);
        let drawer = cube - v3(&obs, 22);
        let vel = v3(&obs, 25);
        let goal = drawer + Vector::new(GOAL_DEPTH, 0.0, 0.0);
        let near = |p: Vector| (p - ee).length() < 0.006;
        let (target, grip) = match phase {
            // Open the drawer by its handle.
            0 => {
                if near(handle + Vector::new(0.06, 0.0, 0.0)) {
                    phase = 1;
                }
                (handle + Vector::new(0.06, 0.0, 0.0), -1.0)
            }
            1 => {
                if near(handle + grip_at) {
                    phase = 2;
                    wait = 0;
                }
                (handle + grip_at, -1.0)
            }
            2 => {
                wait += 1;
                if wait > 8 {
                    phase = 3;
                }
                (handle + grip_at, 1.0)
            }
            3 => {
                if opening > 0.2 {
                    phase = 4;
                    wait = 0;
                }
                (handle + grip_at + Vector::new(0.0, 0.04, 0.0), 1.0)
            }
            4 => {
                wait += 1;
                if wait > 6 {
                    phase = 5;
                }
                (ee, -1.0)
            }
            5 => {
                if near(handle + Vector::new(0.08, 0.0, 0.0)) {
                    phase = 6;
                }
                (handle + Vector::new(0.08, 0.0, 0.0), -1.0)
            }
            // Catch the cube and put it in.
            6 => match c.grab(ee, cube, vel) {
                Some(x) => x,
                None => {
                    phase = 7;
                    (ee, 1.0)
                }
            },
            7 => {
                let above = ee + (goal + Vector::new(0.06, 0.0, 0.0) - cube);
                if (above - ee).length() < 0.006 {
                    phase = 8;
                }
                (above, 1.0)
            }
            8 => {
                if (goal - cube).length() < 0.004 {
                    phase = 9;
                }
                (ee + (goal - cube), 1.0)
            }
            9 => {
                if vel.length() < 0.003 {
                    phase = 10;
                    wait = 0;
                }
                (ee + (goal - cube), 1.0)
            }
            10 => {
                wait += 1;
                if wait > 6 {
                    phase = 15;
                }
                (ee, -1.0)
            }
            // Back straight out of the drawer before moving sideways.
            15 => {
                let up = goal + Vector::new(0.1, 0.0, 0.0);
                if near(up) {
                    phase = 11;
                }
                (ee + clamp_step(up - ee, 0.01), -1.0)
            }
            11 => {
                if near(handle + Vector::new(0.06, 0.0, 0.0)) {
                    phase = 12;
                }
                (handle + Vector::new(0.06, 0.0, 0.0), -1.0)
            }
            // Push it shut by the handle.
            12 => {
                if near(handle + grip_at) {
                    phase = 13;
                    wait = 0;
                }
                (handle + grip_at, -1.0)
            }
            13 => {
                wait += 1;
                if wait > 8 {
                    phase = 14;
                }
                (handle + grip_at, 1.0)
            }
            // Close gently (at most 1 cm per step) so the cube is not thrown against the cover.
            _ => (
                handle + grip_at - Vector::new(0.0, opening.min(0.01), 0.0),
                1.0,
            ),
        };
        let s = step(
            &mut env,
            &action(
                toward(ee, target, 1.0),
                turn_toward(quat(&obs), home_rot, 1.0),
                grip,
            ),
        );
        obs = s.obs;
        if t % 10 == 0 {
            log!(
                "t {t} phase {phase} opening {opening:.3} cube-drawer {:?} inside {} stage {} r {:.3}",
                v3(&obs, 22),
                obs[29],
                s.info.stage,
                s.reward
            );
        }
        if s.success {
            log!("drawer success at step {t}");
            return Ok(t);
        }
    }
    Err(format!(
        "drawer failed; phase {phase}, opening {}, inside {}",
        obs[9], obs[29]
    ))
}
