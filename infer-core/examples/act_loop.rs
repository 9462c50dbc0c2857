//! Runs `act` in a loop on a seeded synthetic model, for profiling one configuration:
//! `cargo run --release -p infer-core --example act_loop -- paper|cpu snn|ann fixed|f32 [N] [8|16]`.
//! With `stats` as the third argument it instead reports, for the f32 path, how many
//! (neuron, layer, step) inputs of the block layers spike in at least one SNN timestep
//! against the sum over timesteps: the weight rows a layer-major order would load.
use infer_core::synthetic::SyntheticSource;
use infer_core::{
    ActOptions, I16F16, Model, ModelSpec, NoiseMode, OpCounts, Workspace, act, blob_len, write_blob,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, d: &str| a.get(i).cloned().unwrap_or_else(|| d.to_string());
    let (obs, act_dim) = (31u16, 7u16);
    let mut spec = match arg(0, "paper").as_str() {
        "paper" => ModelSpec::paper(obs, act_dim),
        _ => ModelSpec::cpu_default(obs, act_dim),
    };
    if arg(1, "snn") == "ann" {
        spec = spec.ann_equivalent();
    }
    let n: usize = arg(3, "20").parse()?;
    spec.weight_bits = arg(4, "16").parse()?;
    let mut blob = vec![0u8; blob_len(&spec)?];
    write_blob(&spec, &SyntheticSource::new(spec, 7), &mut blob)?;
    let model = Model::from_bytes(&blob)?;
    let size = model.workspace_size();
    let obs_v = [0.1f32; 31];
    let opts = ActOptions {
        seed: 1,
        noise: NoiseMode::MeanPath,
    };
    let start = std::time::Instant::now();
    if arg(2, "fixed") == "stats" {
        let (mut v, mut s) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
        let mut ws = Workspace::new(&mut v, &mut s);
        let mut chunk = vec![0.0f32; spec.chunk_len()];
        // The LIF layers whose spikes feed a block layer: the encoding layer (4) and every
        // block layer but the last (the last feeds only the residual and the decoder).
        let mut st = Overlap {
            last: 4 + 2 * usize::from(spec.blocks),
            ..Overlap::default()
        };
        for i in 0..n {
            let o = ActOptions {
                seed: i as u64,
                noise: NoiseMode::MeanPath,
            };
            infer_core::act_probed(
                &model,
                &obs_v,
                o,
                &mut ws,
                &mut OpCounts::default(),
                &mut chunk,
                &mut st,
            )?;
            st.flush();
        }
        println!(
            "rows: sum over tau {} , union over tau {} , ratio {:.3}",
            st.sum,
            st.union,
            st.sum as f64 / st.union as f64
        );
        return Ok(());
    }
    if arg(2, "fixed") == "fixed" {
        let (mut v, mut s) = (
            vec![infer_core::I8F24::ZERO; size.values],
            vec![0u8; size.spikes],
        );
        let mut ws = Workspace::new(&mut v, &mut s);
        let o: Vec<I16F16> = obs_v.iter().map(|&x| I16F16::from_num(x)).collect();
        let mut chunk = vec![I16F16::ZERO; spec.chunk_len()];
        for _ in 0..n {
            act(
                &model,
                &o,
                opts,
                &mut ws,
                &mut OpCounts::default(),
                &mut chunk,
            )?;
        }
    } else {
        let (mut v, mut s) = (vec![0.0f32; size.values], vec![0u8; size.spikes]);
        let mut ws = Workspace::new(&mut v, &mut s);
        let mut chunk = vec![0.0f32; spec.chunk_len()];
        for _ in 0..n {
            act(
                &model,
                &obs_v,
                opts,
                &mut ws,
                &mut OpCounts::default(),
                &mut chunk,
            )?;
        }
    }
    println!(
        "{} µs per act ({})",
        start.elapsed().as_micros() / n as u128,
        infer_core::simd::level()
    );
    Ok(())
}

/// Per (step, layer): which neurons spiked at any timestep, and the spikes in all.
#[derive(Default)]
struct Overlap {
    cur: Vec<(usize, usize, Vec<u8>)>,
    last: usize,
    sum: u64,
    union: u64,
}

impl Overlap {
    fn flush(&mut self) {
        for (_, _, m) in self.cur.drain(..) {
            self.union += m.iter().filter(|&&x| x > 0).count() as u64;
        }
    }
}

impl infer_core::Probe<f32> for Overlap {
    fn spikes(&mut self, t: usize, _tau: usize, layer: usize, spikes: &[u8]) {
        if layer >= self.last {
            return;
        }
        self.sum += spikes.iter().map(|&x| u64::from(x)).sum::<u64>();
        let e = match self.cur.iter().position(|(a, b, _)| *a == t && *b == layer) {
            Some(i) => &mut self.cur[i].2,
            None => {
                self.cur.push((t, layer, vec![0; spikes.len()]));
                &mut self.cur.last_mut().unwrap().2
            }
        };
        for (m, &s) in e.iter_mut().zip(spikes) {
            *m |= s;
        }
    }
}
