//! Task III: catch the lid by its knob, align it with the mouth (a quarter turn about x is free), descend, release.

use rapier3d::prelude::*;
use sim::{Env, Params};

use crate::Catch;
use crate::common::*;

pub(crate) fn script(seed: u64) -> Result<usize, String> {
    let mut env = Env::new("cap", Params::default()).unwrap();
    let mut obs = env.reset(seed);
    let home_rot = quat(&obs);
    let mut c = Catch::new();
    for t in 0..env.spec().max_episode_steps {
        let ee = v3(&obs, 0);
        let rot = quat(&obs);
        let lid = v3(&obs, 9);
        let lid_rot = Rotation::from_xyzw(obs[12], obs[13], obs[14], obs[15]);
        let vel = v3(&obs, 16);
        let knob = ee - v3(&obs, 22);
        let seat = lid - v3(&obs, 25);
        let lid_axis = lid_rot * Vector::X;
        // Grasp the knob 1 cm out from its centre so the pad tips clear the plate.
        let grasp = knob + lid_axis * 0.01;
        // The lid's lip is square: align it with the mouth up to a quarter turn about x.
        let lid_goal = (0..4)
            .map(|k| Rotation::from_rotation_x(k as f32 * std::f32::consts::FRAC_PI_2))
            .min_by(|a, b| {
                a.angle_between(lid_rot)
                    .total_cmp(&b.angle_between(lid_rot))
            })
            .unwrap();
        let align = lid_goal * lid_rot.inverse() * rot;
        let above = seat + Vector::new(0.05, 0.0, 0.0);
        let (target, grip, want) = match c.grab(ee, grasp, vel) {
            Some((p, g)) => (p, g, home_rot),
            None => match c.phase {
                3 => {
                    if (above - lid).length() < 0.002 && lid_goal.angle_between(lid_rot) < 0.01 {
                        c.phase = 4;
                    }
                    (ee + (above - lid), 1.0, align)
                }
                4 => {
                    let d = seat - lid;
                    if d.x > -0.0015 {
                        c.phase = 5;
                    }
                    let step = if d.length() > 0.005 {
                        d * (0.005 / d.length())
                    } else {
                        d
                    };
                    (ee + step, 1.0, align)
                }
                5 => {
                    if vel.length() < 0.003 {
                        c.phase = 6;
                    }
                    // Hold the plate 0.5 mm above the rim: pressing it in would make it spring off.
                    (
                        ee + (seat + Vector::new(0.0005, 0.0, 0.0) - lid),
                        1.0,
                        align,
                    )
                }
                6 => {
                    c.wait += 1;
                    if c.wait > 6 {
                        c.phase = 7;
                    }
                    (ee, -1.0, rot)
                }
                _ => (ee + Vector::new(0.005, 0.0, 0.0), -1.0, rot),
            },
        };
        let s = step(
            &mut env,
            &action(toward(ee, target, 1.0), turn_toward(rot, want, 1.0), grip),
        );
        obs = s.obs;
        if t % 10 == 0 || (seed == 101 && (50..68).contains(&t)) {
            log!(
                "t {t} phase {} lid-seat {:?} tilt {:.4} pinched {} seated {} v {:.4} r {:.3}",
                c.phase,
                v3(&obs, 25),
                lid_axis.angle_between(Vector::X),
                obs[32],
                obs[33],
                vel.length(),
                s.reward
            );
        }
        if s.success {
            log!("cap success at step {t}");
            return Ok(t);
        }
    }
    Err(format!(
        "cap failed; phase {}, lid − seat {:?}",
        c.phase,
        v3(&obs, 25)
    ))
}
