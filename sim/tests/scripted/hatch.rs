//! Task I: grasp the lever, turn it past the latch, pull the hatch open along its arc.

use rapier3d::prelude::*;
use sim::{Env, Params};

use crate::common::*;

pub(crate) fn script(seed: u64) -> Result<usize, String> {
    let mut env = Env::new("hatch", Params::default()).unwrap();
    let mut obs = env.reset(seed);
    let mut phase = 0;
    let mut turned_rot = quat(&obs);
    let mut hinge_at_turn = 0.0;
    let mut closing = 0;
    for t in 0..env.spec().max_episode_steps {
        let ee = v3(&obs, 0);
        let handle = v3(&obs, 12);
        let hinge = obs[21];
        let lever = obs[22];
        let rot = quat(&obs);
        let a = match phase {
            0 => {
                let target = handle + Vector::new(0.07, 0.0, 0.0);
                if (target - ee).length() < 0.01 {
                    phase = 1;
                }
                action(toward(ee, target, 1.0), [0.0; 3], -1.0)
            }
            1 => {
                if (handle - ee).length() < 0.004 {
                    phase = 2;
                }
                action(toward(ee, handle, 1.0), [0.0; 3], -1.0)
            }
            2 => {
                closing += 1;
                if closing > 8 {
                    phase = 3;
                }
                action(toward(ee, handle, 1.0), [0.0; 3], 1.0)
            }
            3 => {
                if lever > 0.75 {
                    phase = 4;
                    turned_rot = rot;
                    hinge_at_turn = hinge;
                }
                action(toward(ee, handle, 1.0), [0.3, 0.0, 0.0], 1.0)
            }
            _ => {
                let want = Rotation::from_rotation_z(hinge - hinge_at_turn) * turned_rot;
                let pull = Rotation::from_rotation_z(hinge) * Vector::new(0.03, 0.0, 0.0);
                action(
                    toward(ee, handle + pull, 1.0),
                    turn_toward(rot, want, 1.0),
                    1.0,
                )
            }
        };
        let s = step(&mut env, &a);
        obs = s.obs;
        if t % 10 == 0 {
            log!(
                "t {t} phase {phase} hinge {hinge:.3} lever {lever:.3} d {:.4} fingers {:?} r {:.3}",
                (handle - ee).length(),
                &obs[7..9],
                s.reward
            );
        }
        if s.success {
            log!("hatch success at step {t}");
            return Ok(t);
        }
    }
    Err(format!(
        "hatch not opened; phase {phase}, hinge {}",
        obs[21]
    ))
}
