//! How raw observations enter a policy: the running mean/std of PPO from scratch
//! ([`RunningNorm`]) or the fixed min-max map of behaviour-cloning data ([`ObsNorm`]). Not
//! for rewards (see `scaler`).

use serde::{Deserialize, Serialize};

use crate::export::to_unit;

/// Running mean and variance of observations (Welford, batched), clipped output ±5.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningNorm {
    mean: Vec<f64>,
    m2: Vec<f64>,
    count: f64,
}

impl RunningNorm {
    /// Statistics of length `n`, empty.
    pub fn new(n: usize) -> Self {
        Self {
            mean: vec![0.0; n],
            m2: vec![0.0; n],
            count: 0.0,
        }
    }

    /// Adds one observation.
    pub fn update(&mut self, x: &[f32]) {
        self.count += 1.0;
        for (i, &v) in x.iter().enumerate().take(self.mean.len()) {
            let d = f64::from(v) - self.mean[i];
            self.mean[i] += d / self.count;
            self.m2[i] += d * (f64::from(v) - self.mean[i]);
        }
    }

    /// (x − mean)/std, clipped to ±5 (identity before the first update).
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        if self.count < 2.0 {
            return x.to_vec();
        }
        x.iter()
            .enumerate()
            .map(|(i, &v)| {
                let std = (self.m2[i] / self.count).sqrt().max(1e-8);
                ((f64::from(v) - self.mean[i]) / std).clamp(-5.0, 5.0) as f32
            })
            .collect()
    }
}

/// How observations enter the policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ObsNorm {
    /// Running mean/std, updated from the rollouts (PPO from scratch).
    Running(RunningNorm),
    /// The fixed min-max map of the BC data (GPPO).
    MinMax(Vec<f32>, Vec<f32>),
}

impl ObsNorm {
    /// The normalised observation.
    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        match self {
            Self::Running(r) => r.apply(x),
            Self::MinMax(lo, hi) => min_max(x, lo, hi),
        }
    }
}

/// Each entry of `x` mapped from [lo, hi] to [−1, 1] (the pretraining normalisation).
pub fn min_max(x: &[f32], lo: &[f32], hi: &[f32]) -> Vec<f32> {
    x.iter()
        .zip(lo.iter().zip(hi))
        .map(|(&v, (&l, &h))| to_unit(v, l, h))
        .collect()
}
