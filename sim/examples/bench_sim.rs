//! Quick throughput check: `cargo run -p sim --release --example bench_sim [steps]`.

fn main() -> Result<(), sim::SimError> {
    let steps = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000);
    let mut params = sim::Params::default();
    let var = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f32>().ok());
    if let Some(v) = var("SIM_EXTRA") {
        params.free_object_iterations = v as usize;
    }
    if let Some(v) = var("SIM_ITERS") {
        params.solver_iterations = v as usize;
    }
    if let Some(v) = var("SIM_SUBSTEPS") {
        params.substeps = v as usize;
        params.dt = 0.05 / v;
    }
    println!(
        "dt {} substeps {} iterations {}",
        params.dt, params.substeps, params.solver_iterations
    );
    for task in sim::TASK_NAMES {
        match sim::bench::measure(task, &params, steps, 2, 200) {
            Ok(t) => println!(
                "{task}: {:.0} steps/s single, {:.0} steps/s on {} threads",
                t.steps_per_s, t.vec_steps_per_s, t.vec_threads
            ),
            Err(e) => println!("{task}: {e}"),
        }
    }
    Ok(())
}
