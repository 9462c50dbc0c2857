//! DPPO's running reward scaler, used by every on-policy trainer: rewards divided by the
//! running std of a discounted return. Not for observations (see `norm`).

use serde::{Deserialize, Serialize};

/// DPPO's running reward scaler: rewards are divided by the running std of a discounted
/// return (discount 0.99) and clipped to ±10.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardScaler {
    ret: Vec<f64>,
    count: f64,
    mean: f64,
    m2: f64,
    /// Discount of the running return.
    pub gamma: f64,
}

impl RewardScaler {
    /// A scaler for `n` parallel environments.
    pub fn new(n: usize) -> Self {
        Self {
            ret: vec![0.0; n],
            count: 0.0,
            mean: 0.0,
            m2: 0.0,
            gamma: 0.99,
        }
    }

    /// The number of environments.
    pub fn n_envs(&self) -> usize {
        self.ret.len()
    }

    /// The same statistics for `n` environments: the running returns of the first
    /// min(n, n_envs) environments kept, the others starting at 0 (for rollouts over
    /// another env count than the scaler was built for, e.g. the gradient probe).
    pub fn resized(&self, n: usize) -> Self {
        let mut ret = self.ret.clone();
        ret.resize(n, 0.0);
        Self {
            ret,
            ..self.clone()
        }
    }

    /// Scales one reward of env `i`: its running discounted return is updated, the
    /// statistics of all returns seen so far give the std; `done` resets the return after.
    pub fn scale_one(&mut self, i: usize, reward: f32, done: bool) -> f32 {
        let Some(ret) = self.ret.get_mut(i) else {
            return reward;
        };
        *ret = *ret * self.gamma + f64::from(reward);
        self.count += 1.0;
        let d = *ret - self.mean;
        self.mean += d / self.count;
        self.m2 += d * (*ret - self.mean);
        if done {
            *ret = 0.0;
        }
        let std = (self.m2 / self.count).sqrt().max(1e-8);
        (f64::from(reward) / std).clamp(-10.0, 10.0) as f32
    }

    /// Scales one reward per env in env order; `done[i]` resets env i's running return.
    pub fn scale(&mut self, rewards: &[f32], done: &[bool]) -> Vec<f32> {
        rewards
            .iter()
            .zip(done)
            .enumerate()
            .map(|(i, (&r, &d))| self.scale_one(i, r, d))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_scaler_divides_by_the_running_return_std() {
        let mut s = RewardScaler::new(1);
        let mut last = 0.0;
        for _ in 0..200 {
            last = s.scale(&[1.0], &[false])[0];
        }
        // The discounted return of constant 1s approaches 100 with a small spread late
        // on; the scaled reward is 1/std of the returns seen so far and stays finite.
        assert!(last.is_finite() && last > 0.0 && last <= 10.0, "{last}");
    }

    #[test]
    fn a_resized_scaler_keeps_the_statistics_and_scales_every_env() {
        let mut s = RewardScaler::new(2);
        for _ in 0..50 {
            s.scale(&[1.0, 0.5], &[false, false]);
        }
        let mut big = s.resized(4);
        assert_eq!(big.n_envs(), 4);
        let mut same = s.clone();
        // Env 1 continues its own running return; env 3 is new and still scaled (an
        // index past the original count would otherwise pass the reward through).
        assert_eq!(
            big.scale_one(1, 0.5, false).to_bits(),
            same.scale_one(1, 0.5, false).to_bits()
        );
        let r = big.scale_one(3, 2.0, false);
        assert!((r - 2.0).abs() > 1e-3 && r.is_finite(), "{r}");
        assert_eq!(s.resized(1).n_envs(), 1);
    }
}
