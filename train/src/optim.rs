//! Optimisation pieces of pretraining: AdamW with decoupled weight decay, the cosine
//! learning-rate schedule with linear warm-up (DPPO's `CosineAnnealingWarmupRestarts`
//! with one cycle), and the exponential moving average of the weights. Not for the loss.

use serde::{Deserialize, Serialize};

use crate::layers::{Mat, ParamSet, Wide};

/// AdamW state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdamW {
    /// β1.
    pub beta1: f32,
    /// β2.
    pub beta2: f32,
    /// ε.
    pub eps: f32,
    /// Decoupled weight decay.
    pub weight_decay: f32,
    /// Steps taken.
    pub step: u64,
    m: Vec<Mat>,
    v: Vec<Mat>,
}

impl AdamW {
    /// A fresh optimizer for `ps` (β = 0.9, 0.999, ε = 1e-8).
    pub fn new(ps: &ParamSet, weight_decay: f32) -> Self {
        Self {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            step: 0,
            m: ps.zeros_like(),
            v: ps.zeros_like(),
        }
    }

    /// One update of `ps` with gradients `grads` at learning rate `lr`.
    pub fn step(&mut self, ps: &mut ParamSet, grads: &[Mat], lr: f32) {
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step.min(1 << 30) as i32);
        let bc2 = 1.0 - self.beta2.powi(self.step.min(1 << 30) as i32);
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let decay = 1.0 - lr * self.weight_decay;
        let (s1, s2) = (lr / bc1, 1.0 / bc2);
        // Compiled for the widest SIMD level the CPU has ([`Wide`]): the loops are
        // elementwise or per-column sums, so every level gives the same bits.
        pulp::Arch::new().dispatch(Wide(
            #[inline(always)]
            || {
                for (((p, g), m), v) in ps
                    .tensors
                    .iter_mut()
                    .zip(grads)
                    .zip(&mut self.m)
                    .zip(&mut self.v)
                {
                    let it = p
                        .as_mut_slice()
                        .iter_mut()
                        .zip(g.as_slice())
                        .zip(m.as_mut_slice())
                        .zip(v.as_mut_slice());
                    for (((p, &g), m), v) in it {
                        *m = b1 * *m + (1.0 - b1) * g;
                        *v = b2 * *v + (1.0 - b2) * g * g;
                        // Decoupled decay, then the bias-corrected Adam step.
                        *p = *p * decay - s1 * *m / ((*v * s2).sqrt() + eps);
                    }
                }
            },
        ));
    }
}

/// Learning rate at `epoch` of `total`: linear warm-up from 0 to `max` over `warmup`
/// epochs, then a half cosine from `max` down to `min` at the last epoch.
pub fn cosine_lr(epoch: usize, total: usize, warmup: usize, max: f32, min: f32) -> f32 {
    if epoch < warmup {
        return max * (epoch + 1) as f32 / warmup as f32;
    }
    let span = total.saturating_sub(warmup).max(1) as f32;
    let progress = ((epoch - warmup) as f32 / span).min(1.0);
    min + (max - min) * 0.5 * (1.0 + (std::f32::consts::PI * progress).cos())
}

/// Moves `ema` toward `params`: ema ← d·ema + (1 − d)·params.
pub fn ema_update(ema: &mut ParamSet, params: &ParamSet, decay: f32) {
    for (e, p) in ema.tensors.iter_mut().zip(&params.tensors) {
        for i in 0..e.len() {
            e[i] = decay * e[i] + (1.0 - decay) * p[i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_then_decays_to_the_minimum() {
        assert!((cosine_lr(0, 100, 10, 1e-4, 1e-5) - 1e-5).abs() < 1e-9);
        assert!((cosine_lr(9, 100, 10, 1e-4, 1e-5) - 1e-4).abs() < 1e-9);
        assert!((cosine_lr(10, 100, 10, 1e-4, 1e-5) - 1e-4).abs() < 1e-9);
        assert!((cosine_lr(100, 100, 10, 1e-4, 1e-5) - 1e-5).abs() < 1e-9);
        let mid = cosine_lr(55, 100, 10, 1e-4, 1e-5);
        assert!((mid - 5.5e-5).abs() < 1e-7, "{mid}");
    }

    #[test]
    fn adamw_minimises_a_quadratic() {
        let mut ps = ParamSet::new();
        ps.add("x".into(), Mat::from_element(3, 1, 5.0));
        let mut opt = AdamW::new(&ps, 0.0);
        for _ in 0..2000 {
            let g: Vec<Mat> = vec![ps.tensors[0].map(|x| 2.0 * (x - 1.0))];
            opt.step(&mut ps, &g, 0.05);
        }
        assert!(
            ps.tensors[0].iter().all(|x| (x - 1.0).abs() < 1e-3),
            "{:?}",
            ps.tensors[0]
        );
    }
}
