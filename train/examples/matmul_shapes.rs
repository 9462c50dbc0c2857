//! Measures the trainer's product shapes (one gradient chunk of 128 samples, T = 3) with
//! nalgebra/matrixmultiply, faer (sequential and 2 threads) the spike-aware gather
//! kernel and the table-lookup kernel of `train::layers::{matmul, lut}`, printing GFLOP/s per shape (dense-equivalent flops,
//! 2·m·k·n). A benchmark command, not a test: `cargo run --release -p train --example
//! matmul_shapes [-- SECONDS_PER_CELL [SPIKE_RATE]]`. Not for end-to-end speed (see `lsdppo bench
//! train`).

use std::time::Instant;

use faer::Par;
use train::layers::Mat;
use train::layers::matmul::{self, Backend};

fn spikes(r: usize, c: usize, rate: f64, seed: u64) -> Mat {
    let mut s = seed | 1;
    Mat::from_fn(r, c, |_, _| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        f32::from(u8::from(((s >> 11) as f64 / (1u64 << 53) as f64) < rate))
    })
}

fn dense(r: usize, c: usize, seed: u64) -> Mat {
    let mut s = seed | 1;
    Mat::from_fn(r, c, |_, _| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    })
}

/// Runs `f` for at least `secs` and returns GFLOP/s for `flops` per call.
fn rate(secs: f64, flops: f64, f: &mut dyn FnMut()) -> f64 {
    f();
    let t0 = Instant::now();
    let mut n = 0usize;
    while n < 2 || t0.elapsed().as_secs_f64() < secs {
        f();
        n += 1;
    }
    flops * n as f64 / t0.elapsed().as_secs_f64() / 1e9
}

fn main() {
    let secs: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.3);
    let rate_spk: f64 = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.25);
    println!(
        "simd: avx512f {} avx2 {} fma {}",
        std::arch::is_x86_feature_detected!("avx512f"),
        std::arch::is_x86_feature_detected!("avx2"),
        std::arch::is_x86_feature_detected!("fma")
    );
    println!("GFLOP/s (2·m·k·n per call); spike operands at rate {rate_spk}");
    println!(
        "{:<28} {:>5} {:>5} {:>5} | {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "product", "m", "k", "n", "nalgebra", "faer-1", "faer-2", "spike-1", "lut-1", "chosen"
    );
    let pool2 = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("pool");
    for h in [256usize, 2048] {
        let tb = 3 * 128;
        // (name, m, k, n, kind): kind 0 = W·X (X spikes), 1 = Wᵀ·dY, 2 = dY·Xᵀ (X spikes),
        // 3 = W·X dense.
        let shapes: Vec<(String, usize, usize, usize, u8)> = vec![
            (format!("H{h} block fwd W·S"), h, h, tb, 0),
            (format!("H{h} block dX Wᵀ·dY"), h, h, tb, 1),
            (format!("H{h} block dW dY·Sᵀ"), h, tb, h, 2),
            (format!("H{h} input_proj fwd"), h, 124, 128, 3),
            (format!("H{h} decoder fwd"), 28, h, 128, 3),
        ];
        for (name, m, k, n, kind) in shapes {
            let flops = 2.0 * (m * k * n) as f64;
            let (a, b) = match kind {
                0 => (dense(m, k, 1), spikes(k, n, rate_spk, 2)),
                1 => (dense(k, m, 1), dense(k, n, 2)),
                2 => (dense(m, k, 1), spikes(n, k, rate_spk, 2)),
                _ => (dense(m, k, 1), dense(k, n, 2)),
            };
            let mut na = || {
                let _ = match kind {
                    1 => a.transpose() * &b,
                    2 => &a * b.transpose(),
                    _ => &a * &b,
                };
            };
            let r_na = rate(secs, flops, &mut na);
            let run = |be: Backend, par: Par| {
                let mut f = || {
                    let _ = match kind {
                        1 => matmul::tn(&a, &b, be, par),
                        2 => matmul::nt(&a, &b, be, par),
                        _ => matmul::nn(&a, &b, be, par),
                    };
                };
                rate(secs, flops, &mut f)
            };
            let r_f1 = run(Backend::Dense, Par::Seq);
            let r_f2 = pool2.install(|| run(Backend::Dense, Par::rayon(2)));
            let (r_s1, r_l1) = if kind == 0 || kind == 2 {
                {
                    let d = train::layers::lut::Digits::of(&b).expect("a spike operand");
                    (
                        run(Backend::Spikes, Par::Seq),
                        run(Backend::Lut(d), Par::Seq),
                    )
                }
            } else {
                (f64::NAN, f64::NAN)
            };
            let chosen = pool2.install(|| {
                let mut f = || {
                    let _ = match kind {
                        0 => matmul::linear_forward_product(&a, &b, true),
                        1 => matmul::tn_auto(&a, &b),
                        2 => matmul::weight_grad_product(&a, &b, true),
                        _ => matmul::linear_forward_product(&a, &b, false),
                    };
                };
                rate(secs, flops, &mut f)
            });
            println!(
                "{name:<28} {m:>5} {k:>5} {n:>5} | {r_na:>8.1} {r_f1:>8.1} {r_f2:>8.1} {r_s1:>8.1} {r_l1:>8.1} {chosen:>8.1}"
            );
        }
    }
}
