//! SDLI adaptation before PPO (ours, not the paper's): the pretraining ε-MSE on the
//! demonstrations with the SDLI gate at full strength, so that L-SDPPO starts from a
//! network that has seen gated input. Not the gate itself (see `sdp::sdli_gate`) or its
//! warm-up during PPO (see `step::psi`).

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::trainer::Finetuner;
use crate::diffusion::Schedule;
use crate::optim::AdamW;
use crate::{Error, Result};

impl Finetuner {
    /// SDLI adaptation before PPO (a choice of ours, not in the paper): `epochs` epochs of
    /// the pretraining ε-MSE on the BC demonstration windows with the gate at full strength
    /// ψ_max, every layer trained (a fresh AdamW at constant `lr`, batches of `batch`, seed
    /// from the configuration), then the frozen base takes the adapted weights too, so the
    /// whole chain starts from a network that has seen gated input. Measured reason: the
    /// pretrained SDP (constant input current, as the paper pretrains) lost all success at
    /// ψ = 0.2 (cap 0.62 → 0.00 on validation), and PPO can only move the decoder reliably.
    /// Calls `on_epoch(epoch, mean loss)`; returns the mean loss per epoch.
    pub fn adapt_sdli(
        &mut self,
        epochs: usize,
        lr: f32,
        batch: usize,
        on_epoch: &mut dyn FnMut(usize, f32),
    ) -> Result<Vec<f32>> {
        let Some(c) = self.net.config.sdli.filter(|_| self.use_sdli) else {
            return Err(Error::Config("SDLI adaptation needs an L-SDPPO state"));
        };
        let Some(w) = self.bc_data.as_ref().filter(|w| !w.is_empty()) else {
            return Err(Error::Config(
                "SDLI adaptation needs demonstration windows (set_bc_data)",
            ));
        };
        if batch == 0 || !(lr.is_finite() && lr > 0.0) {
            return Err(Error::Config("SDLI adaptation needs batch ≥ 1 and lr > 0"));
        }
        let sched = Schedule::new(self.net.config.k_steps, 1e-3);
        let mut opt = AdamW::new(&self.actor, 0.0);
        let mut losses = Vec::with_capacity(epochs);
        for e in 0..epochs {
            let mut rng =
                ChaCha8Rng::seed_from_u64(sim::seed::mix(self.config.seed ^ 0x5D11, e as u64 + 1));
            let mut order: Vec<usize> = (0..w.len()).collect();
            order.shuffle(&mut rng);
            let (mut sum, mut n) = (0.0f64, 0usize);
            for idx in order.chunks(batch) {
                let (loss, _, grads) = crate::pretrain::denoise_batch_grads(
                    &self.net,
                    &self.actor,
                    w,
                    idx,
                    &sched,
                    c.psi_max,
                    0.0,
                    2,
                    &mut rng,
                );
                if !loss.is_finite() {
                    return Err(Error::Config("SDLI adaptation loss became non-finite"));
                }
                opt.step(&mut self.actor, &grads, lr);
                sum += f64::from(loss);
                n += 1;
            }
            let mean = (sum / n.max(1) as f64) as f32;
            losses.push(mean);
            on_epoch(e + 1, mean);
        }
        self.base = self.actor.clone();
        Ok(losses)
    }
}
