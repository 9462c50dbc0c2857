//! Where a pretrained policy's placing episodes go wrong: runs episodes of an exported blob
//! on infer-core's f32 path (the seeds `lsdppo eval --seed 1` uses) and prints, per
//! episode, what happened from the first step the object was in place (task stage 3) to
//! the end: steps spent in place, how often the gripper was commanded open, the widest
//! finger opening, whether the grasp was still held at the end, and the final hand-to-object
//! distance. A diagnostic, not a test:
//! `cargo run --release -p train --example release_probe -- BLOB TASK [EPISODES]`
//! (cap or stow: the robot part of the observation is ee position 3, quaternion 4,
//! fingers 2, then the object's motion 13, then the hand-to-object vector 3: to the knob on
//! cap, to the cube's centre on stow).

use infer_core::{ActOptions, Model, NoiseMode, OpCounts, Workspace};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: release_probe BLOB TASK [EPISODES]".into());
    }
    let blob = std::fs::read(&args[1])?;
    let task = args[2].as_str();
    let episodes: usize = args.get(3).map_or(Ok(20), |s| s.parse())?;
    // Optional: an episode to trace step by step from the first step in place.
    let trace: Option<usize> = args.get(4).map(|s| s.parse()).transpose()?;
    let model = Model::from_bytes(&blob).map_err(|e| e.to_string())?;
    let size = model.workspace_size();
    let (mut vf, mut sp) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
    let mut chunk = vec![0.0f32; model.spec().chunk_len()];
    let ad = usize::from(model.spec().action_dim);
    println!(
        "episode success first_placed steps_placed open_cmd_frac max_finger held_at_end final_hand_obj_m stages"
    );
    let mut totals = (0usize, 0usize);
    for e in 0..episodes {
        let mut env = sim::Env::new(task, sim::Params::default())?;
        let ep_seed = sim::seed::derive(1, e as u64 + 1);
        let mut obs = env.reset(ep_seed);
        let (mut t, mut success, mut first_placed) = (0usize, false, None);
        let (mut placed, mut open_cmd, mut max_finger) = (0usize, 0usize, 0.0f32);
        let (mut held, mut hand_obj) = (false, 0.0f32);
        // The task stages the episode went through, run-length encoded ("stage×steps").
        let mut stages: Vec<(u32, usize)> = Vec::new();
        // drawer: fastest cube speed and smallest drawer opening while in stage 1.
        let (mut max_speed, mut min_open) = (0.0f32, f32::INFINITY);
        'episode: for c in 0u64.. {
            let seed = sim::seed::derive(ep_seed, c + 1);
            infer_core::act(
                &model,
                &obs,
                ActOptions {
                    seed,
                    noise: NoiseMode::Ddpm,
                },
                &mut Workspace::new(&mut vf, &mut sp),
                &mut OpCounts::default(),
                &mut chunk,
            )
            .map_err(|e| e.to_string())?;
            for a in chunk.chunks(ad) {
                let step = env.step(a)?;
                success |= step.success;
                if step.info.stage >= 3 && first_placed.is_none() {
                    first_placed = Some(t);
                }
                if first_placed.is_some() {
                    placed += usize::from(step.info.stage >= 3);
                    open_cmd += usize::from(a[ad - 1] < 0.0);
                    max_finger = max_finger.max(step.obs[7].min(step.obs[8]));
                }
                if task == "drawer" && step.info.stage == 1 {
                    let o = &step.obs;
                    if std::env::var("PUSHES").is_ok() && obs[9] - o[9] > 0.002 {
                        println!(
                            "  push t {t}: opening {:.3} -> {:.3}, eef - handle [{:+.3} {:+.3} {:+.3}], eef - cube [{:+.3} {:+.3} {:+.3}]",
                            obs[9], o[9], o[13], o[14], o[15], o[19], o[20], o[21]
                        );
                    }
                    max_speed =
                        max_speed.max((o[25] * o[25] + o[26] * o[26] + o[27] * o[27]).sqrt());
                    min_open = min_open.min(o[9]);
                }
                match stages.last_mut() {
                    Some((s, n)) if *s == step.info.stage => *n += 1,
                    _ => stages.push((step.info.stage, 1)),
                }
                let drawer = task == "drawer";
                if trace == Some(e)
                    && (if drawer {
                        t % 8 == 0
                    } else {
                        first_placed.is_some()
                    })
                {
                    let o = &step.obs;
                    let v3 = |i: usize| format!("[{:+.4} {:+.4} {:+.4}]", o[i], o[i + 1], o[i + 2]);
                    // drawer: eef − cube distance, cube − interior, cube velocity, opening;
                    // cap and stow: object velocity, object − target.
                    let what = if drawer {
                        let d = (o[19] * o[19] + o[20] * o[20] + o[21] * o[21]).sqrt();
                        format!(
                            "eef-cube {d:.3} cube-interior {} cube_vel {} opening {:.3}",
                            v3(22),
                            v3(25),
                            o[9]
                        )
                    } else {
                        format!("obj_vel {} obj-target {}", v3(16), v3(25))
                    };
                    println!(
                        "  t {t} stage {} act [{:+.2} {:+.2} {:+.2} | {:+.2}] fingers {:.4} {:.4} {what} assist {}",
                        step.info.stage,
                        a[0],
                        a[1],
                        a[2],
                        a[ad - 1],
                        o[7],
                        o[8],
                        step.info.grasp_assist
                    );
                }
                held = step.info.grasp_assist;
                hand_obj = (step.obs[22..25].iter().map(|v| v * v).sum::<f32>()).sqrt();
                obs = step.obs;
                t += 1;
                if step.truncated {
                    break 'episode;
                }
            }
        }
        let after = first_placed.map_or(0, |f| t - f);
        totals.0 += usize::from(success);
        totals.1 += 1;
        let rle: Vec<String> = stages.iter().map(|(s, n)| format!("{s}x{n}")).collect();
        println!(
            "{e} {success} {} {placed} {:.2} {max_finger:.4} {held} {hand_obj:.3} {}",
            first_placed.map_or("-".to_string(), |f| f.to_string()),
            open_cmd as f64 / after.max(1) as f64,
            rle.join(","),
        );
        if task == "drawer" {
            println!(
                "  drawer stage 1: fastest cube {max_speed:.3} m/s, smallest opening {min_open:.3} m"
            );
        }
    }
    println!("success {} of {}", totals.0, totals.1);
    Ok(())
}
