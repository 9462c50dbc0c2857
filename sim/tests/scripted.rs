//! For every task, a short scripted action sequence (not the expert) that reaches success,
//! so each success predicate is reachable through `step(&action)` alone.

mod common;

/// Prints only with `SIM_VERBOSE=1`.
macro_rules! log {
    ($($t:tt)*) => {
        if std::env::var_os("SIM_VERBOSE").is_some() {
            eprintln!($($t)*);
        }
    };
}

use common::*;
use rapier3d::prelude::*;
use sim::{Env, Params};

fn hatch_script(seed: u64) -> Result<usize, String> {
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

fn panel_script(seed: u64) -> Result<usize, String> {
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

/// Catch, carry and release for the free-object tasks: the object is at `obj`, drifting
/// at `vel`; returns the eef target and gripper command for the current phase.
struct Catch {
    phase: u32,
    wait: u32,
}

impl Catch {
    fn new() -> Self {
        Self { phase: 0, wait: 0 }
    }

    /// Phases 0–2: reach a stand-off in front of the object, close in, squeeze. Returns
    /// `None` once the squeeze is done.
    fn grab(&mut self, ee: Vector, obj: Vector, vel: Vector) -> Option<(Vector, f32)> {
        // In phase 1 the eef closes in slowly: at most 1 cm per control step.
        let lead = obj + vel * 0.1;
        match self.phase {
            0 => {
                let t = lead + Vector::new(0.08, 0.0, 0.0);
                if (t - ee).length() < 0.008 {
                    self.phase = 1;
                }
                Some((t, -1.0))
            }
            1 => {
                if (lead - ee).length() < 0.005 {
                    self.phase = 2;
                }
                let d = lead - ee;
                let step = if d.length() > 0.01 {
                    d * (0.01 / d.length())
                } else {
                    d
                };
                Some((ee + step, -1.0))
            }
            2 => {
                self.wait += 1;
                if self.wait > 8 {
                    self.phase = 3;
                    self.wait = 0;
                    return None;
                }
                Some((lead, 1.0))
            }
            _ => None,
        }
    }
}

fn stow_script(seed: u64) -> Result<usize, String> {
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

fn cap_script(seed: u64) -> Result<usize, String> {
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

/// How far above the drawer's interior centre the cube is released, m.
const GOAL_DEPTH: f32 = 0.005;
fn drawer_script(seed: u64) -> Result<usize, String> {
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

/// `d` shortened to at most `max` (m).
fn clamp_step(d: Vector, max: f32) -> Vector {
    if d.length() > max {
        d * (max / d.length())
    } else {
        d
    }
}

/// A scripted sequence: success step, or why it failed.
type Script = fn(u64) -> Result<usize, String>;

/// Runs a scripted sequence for each seed; every one must reach success.
fn check(name: &str, script: Script, seeds: &[u64]) {
    for &seed in seeds {
        match script(seed) {
            Ok(t) => log!("{name} seed {seed}: success at step {t}"),
            Err(e) => panic!("{name} seed {seed}: {e}"),
        }
    }
}

#[test]
fn hatch_scripted_sequence_opens_the_hatch() {
    check("hatch", hatch_script, &[3]);
}

#[test]
fn panel_scripted_sequence_presses_green_then_red_then_pulls_the_plug() {
    check("panel", panel_script, &[5, 100]);
}

#[test]
fn stow_scripted_sequence_leaves_the_cube_at_rest_in_the_container() {
    check("stow", stow_script, &[2]);
}

#[test]
fn cap_scripted_sequence_seats_the_lid() {
    check("cap", cap_script, &[4, 101]);
}

#[test]
fn drawer_scripted_sequence_opens_stows_and_closes() {
    check("drawer", drawer_script, &[6, 100, 101]);
}

/// How often each scripted sequence succeeds over 20 seeds (a measurement, not a floor):
/// `SIM_VERBOSE=1 cargo test -p sim --test scripted sweep -- --ignored --nocapture`.
#[test]
#[ignore]
fn sweep_scripted_sequences_over_seeds() {
    let scripts: [(&str, Script); 5] = [
        ("hatch", hatch_script),
        ("stow", stow_script),
        ("cap", cap_script),
        ("panel", panel_script),
        ("drawer", drawer_script),
    ];
    for (name, script) in scripts {
        let mut ok = 0;
        for seed in 100..120 {
            match script(seed) {
                Ok(_) => ok += 1,
                Err(e) => log!("{name} seed {seed}: {e}"),
            }
        }
        eprintln!("{name}: {ok}/20 seeds reach success");
    }
}
