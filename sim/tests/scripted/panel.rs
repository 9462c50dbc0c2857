//! Task IV: press green, then red, then grasp and pull the plug.

use rapier3d::prelude::*;
use sim::{Env, Params};

use crate::common::*;

pub(crate) fn script(seed: u64) -> Result<usize, String> {
    let mut env = Env::new("panel", Params::default()).unwrap();
    let mut obs = env.reset(seed);
    let mut phase = 0;
    let mut wait = 0;
    let front = Vector::new(0.05, 0.0, 0.0);
    // Pad tips reach PAD_HALF[2] beyond the eef point; the cap face is 0.012 in front of its centre.
    let press = Vector::new(0.012 + sim::robot::PAD_HALF[2] - 0.009, 0.0, 0.0);
    // Grasp the plug head 8 mm out from its centre so the pad tips clear the panel face.
    let grip_at = Vector::new(0.008, 0.0, 0.0);
    for t in 0..env.spec().max_episode_steps {
        let ee = v3(&obs, 0);
        let (green, red, plug) = (v3(&obs, 9), v3(&obs, 12), v3(&obs, 15));
        let flags = [obs[30] > 0.5, obs[31] > 0.5, obs[32] > 0.5];
        let near = |target: Vector| (target - ee).length() < 0.006;
        let (target, grip) = match phase {
            0 => {
                if near(green + front) {
                    phase = 1;
                }
                (green + front, 1.0)
            }
            1 => {
                if flags[0] {
                    phase = 2;
                }
                (green + press, 1.0)
            }
            2 => {
                if near(red + front) {
                    phase = 3;
                }
                (red + front, 1.0)
            }
            3 => {
                if flags[1] {
                    phase = 4;
                }
                (red + press, 1.0)
            }
            4 => {
                if near(plug + front) {
                    phase = 5;
                }
                (plug + front, -1.0)
            }
            5 => {
                if near(plug + grip_at) {
                    phase = 6;
                }
                (plug + grip_at, -1.0)
            }
            6 => {
                wait += 1;
                if wait > 8 {
                    phase = 7;
                }
                (plug + grip_at, 1.0)
            }
            _ => (plug + Vector::new(0.03, 0.0, 0.0), 1.0),
        };
        let s = step(&mut env, &action(toward(ee, target, 1.0), [0.0; 3], grip));
        obs = s.obs;
        if t % 10 == 0 {
            log!(
                "t {t} phase {phase} depths {:?} flags {flags:?} r {:.3} fingers {:?} ee-plug {:?} assist {}",
                &obs[27..30],
                s.reward,
                &obs[7..9],
                v3(&obs, 24),
                s.info.grasp_assist
            );
        }
        if s.success {
            assert!(flags[0] && flags[1]);
            log!("panel success at step {t}");
            return Ok(t);
        }
    }
    Err(format!(
        "panel not completed; phase {phase}, flags {:?}",
        &obs[30..33]
    ))
}
