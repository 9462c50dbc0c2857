//! The value network of the on-policy trainers (DPPO's residual Mish MLP) with its
//! backward pass and the value-loss gradient of one minibatch. Not for the policy.

use serde::{Deserialize, Serialize};

use crate::chunked::{chunked_grads, chunks_for};
use crate::layers::{Linear, Mat, ParamSet, mish, mish_backward};

/// The critic: obs → 256 → 256 → 256 → 1 with Mish, residual connections between the
/// hidden layers (h ← h + Mish(W h + b)), as DPPO's `critic_mlp_dims [256, 256, 256]`
/// with `residual_style`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Critic {
    /// Input, hidden and output layers.
    pub layers: Vec<Linear>,
}

/// Cache of a critic forward pass.
#[derive(Debug, Clone)]
pub struct CriticCache {
    inputs: Vec<Mat>,
    pre: Vec<Mat>,
}

impl Critic {
    /// A critic for `obs_dim` inputs with hidden widths `hidden`.
    pub fn new(
        ps: &mut ParamSet,
        obs_dim: usize,
        hidden: &[usize],
        rng: &mut impl rand::Rng,
    ) -> Self {
        let mut layers = Vec::new();
        let mut fan_in = obs_dim;
        for (i, &h) in hidden.iter().enumerate() {
            layers.push(Linear::new(ps, &format!("critic.fc{i}"), fan_in, h, rng));
            fan_in = h;
        }
        layers.push(Linear::new(ps, "critic.out", fan_in, 1, rng));
        Self { layers }
    }

    /// V(s) for every column of `s` (1 × B).
    pub fn forward(&self, ps: &ParamSet, s: &Mat) -> (Mat, CriticCache) {
        let mut h = s.clone();
        let (mut inputs, mut pre) = (Vec::new(), Vec::new());
        let last = self.layers.len() - 1;
        for (i, l) in self.layers[..last].iter().enumerate() {
            let p = l.forward(ps, &h);
            let a = mish(&p);
            inputs.push(h.clone());
            pre.push(p);
            // Residual between layers of equal width (not from the input).
            h = if i > 0 && a.shape() == h.shape() {
                &h + &a
            } else {
                a
            };
        }
        inputs.push(h.clone());
        (
            self.layers[last].forward(ps, &h),
            CriticCache { inputs, pre },
        )
    }

    /// Accumulates gradients given dL/dV (1 × B).
    pub fn backward(&self, ps: &ParamSet, grads: &mut [Mat], cache: &CriticCache, dv: &Mat) {
        let last = self.layers.len() - 1;
        let mut dh = self.layers[last].backward(ps, grads, &cache.inputs[last], dv);
        for i in (0..last).rev() {
            let residual = i > 0 && cache.pre[i].shape() == cache.inputs[i].shape();
            let dp = mish_backward(&cache.pre[i], &dh);
            let dx = self.layers[i].backward(ps, grads, &cache.inputs[i], &dp);
            dh = if residual { dh + dx } else { dx };
        }
    }

    /// V(s) of each state in `states` (every one `states[0].len()` long), one batch.
    pub fn values(&self, ps: &ParamSet, states: &[Vec<f32>]) -> Vec<f32> {
        let Some(first) = states.first() else {
            return Vec::new();
        };
        let m = Mat::from_fn(first.len(), states.len(), |i, j| states[j][i]);
        self.forward(ps, &m).0.iter().copied().collect()
    }

    /// Gradients of the value loss (vf_coef/2)·mean_c (V(s_c) − target_c)² of one
    /// minibatch `s` (obs × B).
    ///
    /// The columns are split into [`chunks_for`] fixed ranges computed in parallel and
    /// summed in range order (`crate::chunked`): the same bits for any thread count.
    pub fn value_grads(&self, ps: &ParamSet, s: &Mat, targets: &[f32], vf_coef: f32) -> Vec<Mat> {
        let b = s.ncols();
        let (_, grads) = chunked_grads(
            b,
            chunks_for(b),
            || ps.zeros_like(),
            |r, grads| {
                let (v, cache) = self.forward(ps, &s.columns(r.start, r.len()).into_owned());
                let dv = Mat::from_fn(1, r.len(), |_, c| {
                    vf_coef * (v[(0, c)] - targets[r.start + c]) / b as f32
                });
                self.backward(ps, grads, &cache, &dv);
            },
        );
        grads
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::gradcheck::{FD_TOL, check, dot, mat};
    use rand::SeedableRng;

    #[test]
    fn critic_backward_matches_finite_differences() {
        let mut ps = ParamSet::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let c = Critic::new(&mut ps, 5, &[6, 6, 6], &mut rng);
        let s = mat(5, 3, 1);
        let w = mat(1, 3, 2);
        let (_, cache) = c.forward(&ps, &s);
        let mut grads = ps.zeros_like();
        c.backward(&ps, &mut grads, &cache, &w);
        for idx in 0..ps.tensors.len() {
            let p0 = ps.tensors[idx].clone();
            let e = check(&p0, &grads[idx], &mut |p| {
                let mut q = ps.clone();
                q.tensors[idx] = p.clone();
                dot(&c.forward(&q, &s).0, &w)
            });
            assert!(e < FD_TOL, "{} {e}", ps.names[idx]);
        }
    }
}
