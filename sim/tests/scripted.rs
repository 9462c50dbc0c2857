//! For every task, a short scripted action sequence (not the expert) that reaches success,
//! so each success predicate is reachable through `step(&action)` alone.

mod common;

use common::*;
use rapier3d::prelude::*;
use sim::{Env, Params};

#[test]
fn hatch_scripted_sequence_opens_the_hatch() {
    let mut env = Env::new("hatch", Params::default()).unwrap();
    let mut obs = env.reset(3);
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
            eprintln!(
                "t {t} phase {phase} hinge {hinge:.3} lever {lever:.3} d {:.4} fingers {:?} r {:.3}",
                (handle - ee).length(),
                &obs[7..9],
                s.reward
            );
        }
        if s.success {
            eprintln!("hatch success at step {t}");
            return;
        }
    }
    panic!("hatch not opened; phase {phase}, hinge {}", obs[21]);
}

#[test]
fn panel_scripted_sequence_presses_green_then_red_then_pulls_the_plug() {
    let mut env = Env::new("panel", Params::default()).unwrap();
    let mut obs = env.reset(5);
    let mut phase = 0;
    let mut wait = 0;
    let front = Vector::new(0.05, 0.0, 0.0);
    // Pad tips reach 0.02 beyond the eef point; the cap face is 0.012 in front of its centre.
    let press = Vector::new(0.012 + 0.02 - 0.009, 0.0, 0.0);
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
                if near(plug) {
                    phase = 6;
                }
                (plug, -1.0)
            }
            6 => {
                wait += 1;
                if wait > 8 {
                    phase = 7;
                }
                (plug, 1.0)
            }
            _ => (plug + Vector::new(0.03, 0.0, 0.0), 1.0),
        };
        let s = step(&mut env, &action(toward(ee, target, 1.0), [0.0; 3], grip));
        obs = s.obs;
        if t % 10 == 0 {
            eprintln!(
                "t {t} phase {phase} depths {:?} flags {flags:?} r {:.3}",
                &obs[27..30],
                s.reward
            );
        }
        if s.success {
            assert!(flags[0] && flags[1]);
            eprintln!("panel success at step {t}");
            return;
        }
    }
    panic!(
        "panel not completed; phase {phase}, flags {:?}",
        &obs[30..33]
    );
}
