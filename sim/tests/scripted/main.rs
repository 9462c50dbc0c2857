//! For every task, a short scripted action sequence (not the expert) that reaches success,
//! so each success predicate is reachable through `step(&action)` alone.

/// Prints only with `SIM_VERBOSE=1`.
macro_rules! log {
    ($($t:tt)*) => {
        if std::env::var_os("SIM_VERBOSE").is_some() {
            eprintln!($($t)*);
        }
    };
}

mod cap;
#[path = "../common/mod.rs"]
mod common;
mod drawer;
mod hatch;
mod panel;
mod stow;

use rapier3d::prelude::*;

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
    check("hatch", hatch::script, &[3]);
}

#[test]
fn panel_scripted_sequence_presses_green_then_red_then_pulls_the_plug() {
    check("panel", panel::script, &[5, 100]);
}

#[test]
fn stow_scripted_sequence_leaves_the_cube_at_rest_in_the_container() {
    check("stow", stow::script, &[2]);
}

#[test]
fn cap_scripted_sequence_seats_the_lid() {
    check("cap", cap::script, &[4, 101]);
}

#[test]
fn drawer_scripted_sequence_opens_stows_and_closes() {
    check("drawer", drawer::script, &[6, 100, 101]);
}

/// How often each scripted sequence succeeds over 20 seeds (a measurement, not a floor):
/// `SIM_VERBOSE=1 cargo test -p sim --test scripted sweep -- --ignored --nocapture`.
#[test]
#[ignore]
fn sweep_scripted_sequences_over_seeds() {
    let scripts: [(&str, Script); 5] = [
        ("hatch", hatch::script),
        ("stow", stow::script),
        ("cap", cap::script),
        ("panel", panel::script),
        ("drawer", drawer::script),
    ];
    for (name, script) in scripts {
        let mut ok = 0;
        let mut steps = 0;
        let t0 = std::time::Instant::now();
        for seed in 100..120 {
            match script(seed) {
                Ok(t) => {
                    ok += 1;
                    steps += t + 1;
                }
                Err(e) => log!("{name} seed {seed}: {e}"),
            }
        }
        // Failed attempts ran their full episode; their steps are not counted here, so
        // the rate is only indicative when every seed succeeds.
        let rate = steps as f64 / t0.elapsed().as_secs_f64();
        eprintln!(
            "{name}: {ok}/20 seeds reach success; mean {} steps; ≈ {rate:.0} steps/s",
            steps / ok.max(1)
        );
    }
}
