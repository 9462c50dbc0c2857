//! Where a control step's time goes: `cargo run -p sim --release --example profile_step`.

use std::time::Instant;

fn main() {
    let params = sim::Params::default();
    let mut cabin = sim::world::Cabin::new(&params, &[0.0; 7]);
    let n = 20000;
    let t0 = Instant::now();
    let mut acc = 0.0;
    for _ in 0..n {
        acc += cabin
            .controller
            .joint_rates(&cabin.robot, &cabin.world, &params)[0];
    }
    println!(
        "controller law: {:.2} µs ({acc})",
        t0.elapsed().as_secs_f64() * 1e6 / n as f64
    );
    let t0 = Instant::now();
    for _ in 0..n / 10 {
        cabin.world.step();
    }
    println!(
        "rapier step, arm only: {:.2} µs",
        t0.elapsed().as_secs_f64() * 1e6 / (n / 10) as f64
    );
    // A squeezed cube with the contact-time iteration count.
    let ee = cabin.robot.ee_pose(&cabin.world);
    let (cube, _) = cabin.add_free_cuboid(ee, rapier3d::prelude::Vector::splat(0.02), 0.2);
    cabin.controller = sim::controller::Controller::holding(&ee);
    cabin.controller.gripper = 1.0;
    for _ in 0..100 {
        cabin.physics_step();
    }
    for extra in [0, 6, params.free_object_iterations] {
        cabin.world.bodies[cube].set_additional_solver_iterations(extra);
        let t0 = Instant::now();
        for _ in 0..n / 10 {
            cabin.physics_step();
        }
        println!(
            "physics step holding a cube, {} iterations: {:.2} µs",
            params.solver_iterations + extra,
            t0.elapsed().as_secs_f64() * 1e6 / (n / 10) as f64
        );
    }
    for task in sim::TASK_NAMES {
        let mut env = sim::Env::new(task, params.clone()).unwrap();
        env.reset(1);
        let t0 = Instant::now();
        let steps = 300;
        for k in 0..steps {
            let a = [
                ((k % 7) as f32 - 3.0) / 3.0,
                0.3,
                -0.2,
                0.0,
                0.1,
                0.0,
                if k % 40 < 20 { 1.0 } else { -1.0 },
            ];
            env.step(&a).unwrap();
        }
        println!(
            "{task}: {:.0} µs per control step",
            t0.elapsed().as_secs_f64() * 1e6 / steps as f64
        );
    }
}
