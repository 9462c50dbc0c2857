//! Controller tracking floor: a 5 cm end-effector step is tracked to within 5 mm in at
//! most 0.5 s, in every axis direction, with the orientation held.

use rapier3d::prelude::*;
use sim::Params;
use sim::world::Cabin;

#[test]
fn five_cm_step_is_tracked_within_5_mm_in_half_a_second() {
    let params = Params::default();
    let steps = (0.5 / params.dt).round() as usize;
    for dir in [
        Vector::X,
        -Vector::X,
        Vector::Y,
        -Vector::Y,
        Vector::Z,
        -Vector::Z,
    ] {
        let mut cabin = Cabin::new(&params, &[0.0; 7]);
        let start = cabin.robot.ee_pose(&cabin.world);
        cabin.controller.target_pos = start.translation + dir * 0.05;
        cabin.controller.target_rot = start.rotation;
        let mut first_within = None;
        for k in 0..steps {
            cabin.physics_step();
            let e = (cabin.robot.ee_pose(&cabin.world).translation - cabin.controller.target_pos)
                .length();
            if e <= 0.005 && first_within.is_none() {
                first_within = Some(k + 1);
            }
        }
        let end = cabin.robot.ee_pose(&cabin.world);
        let err = (end.translation - cabin.controller.target_pos).length();
        let rot_err = (end.rotation * start.rotation.inverse()).to_axis_angle().1;
        let t = first_within.map(|k| k as f32 * params.dt);
        eprintln!(
            "dir {dir:?}: final error {:.2} mm, within 5 mm after {t:?} s, tilt {rot_err:.4} rad",
            err * 1e3
        );
        assert!(err <= 0.005, "{dir:?}: error {err} m after 0.5 s");
        assert!(rot_err < 0.02, "{dir:?}: orientation drifted {rot_err} rad");
    }
}

#[test]
fn five_cm_step_through_actions_is_tracked_within_5_mm_in_10_control_steps() {
    // The same floor through the action interface: each action asks for the remaining
    // offset (relative to the current pose), as a policy holding a goal would.
    let mut env = sim::Env::new("hatch", Params::default()).unwrap();
    let obs = env.reset(0);
    let start = Vector::new(obs[0], obs[1], obs[2]);
    let goal = start + Vector::new(0.0, 0.05, 0.0);
    let mut ee = start;
    for _ in 0..10 {
        let d = (goal - ee) / 0.05;
        let s = env.step(&[d.x, d.y, d.z, 0.0, 0.0, 0.0, -1.0]).unwrap();
        ee = Vector::new(s.obs[0], s.obs[1], s.obs[2]);
    }
    let err = (ee - goal).length();
    eprintln!("error after 0.5 s of actions: {:.2} mm", err * 1e3);
    assert!(err <= 0.005, "error {err} m after 10 control steps");
}
