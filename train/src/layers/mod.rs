//! Layers with hand-written forward and backward passes over column-major batches
//! (`features × batch` matrices, one column per sample). Parameters live in a
//! [`ParamSet`] so optimizers, EMA and checkpoints treat every tensor alike; a layer only
//! holds the indices of its tensors. Every backward pass is checked against finite
//! differences in this module's tests. Not for the network's wiring (see `sdp`).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

pub mod lif;
pub mod lut;
pub mod matmul;
pub mod norm;

/// Runs a loop compiled for the widest SIMD level the CPU has, through pulp's runtime
/// dispatch: `pulp::Arch::new().dispatch(Wide(#[inline(always)] || { … }))`. Both pieces
/// are needed. Handed to `dispatch` as a plain closure, the body was called through its
/// `FnOnce::call_once` shim, which LLVM kept out of line and compiled for baseline x86-64
/// (SSE2) under every level; LayerNorm, LIF and AdamW ran on SSE2 lanes that way
/// (profiled). Here the body is called through `FnMut::call_mut`, which for a closure that
/// mutates what it captures is the body itself, and `#[inline(always)]` pulls it into
/// pulp's `#[target_feature]` function.
pub(crate) struct Wide<F>(pub(crate) F);

impl<R, F: FnMut() -> R> pulp::WithSimd for Wide<F> {
    type Output = R;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(mut self, _simd: S) -> R {
        (self.0)()
    }
}

/// A dense f32 matrix, column-major; vectors are `n × 1`.
pub type Mat = DMatrix<f32>;

/// Named parameter tensors in a fixed order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSet {
    /// The tensors.
    pub tensors: Vec<Mat>,
    /// Their names ("time.fc1.weight", ...), PyTorch-style.
    pub names: Vec<String>,
}

impl ParamSet {
    /// An empty set.
    pub fn new() -> Self {
        Self {
            tensors: Vec::new(),
            names: Vec::new(),
        }
    }

    /// Adds a tensor and returns its index.
    pub fn add(&mut self, name: String, t: Mat) -> usize {
        self.tensors.push(t);
        self.names.push(name);
        self.tensors.len() - 1
    }

    /// Zero tensors of the same shapes (a gradient buffer).
    pub fn zeros_like(&self) -> Vec<Mat> {
        self.tensors
            .iter()
            .map(|t| Mat::zeros(t.nrows(), t.ncols()))
            .collect()
    }

    /// Number of scalar parameters.
    pub fn len(&self) -> usize {
        self.tensors.iter().map(|t| t.len()).sum()
    }

    /// Whether there are no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether `other` holds tensors of the same shapes, in the same order (names aside).
    pub fn same_shapes(&self, other: &ParamSet) -> bool {
        self.tensors.len() == other.tensors.len()
            && self
                .tensors
                .iter()
                .zip(&other.tensors)
                .all(|(a, b)| a.shape() == b.shape())
    }
}

impl Default for ParamSet {
    fn default() -> Self {
        Self::new()
    }
}

/// A linear layer `y = W x + b`, W of shape `out × in`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Linear {
    /// Index of W.
    pub w: usize,
    /// Index of b.
    pub b: usize,
}

impl Linear {
    /// Registers a layer with weights uniform in ±1/√in (PyTorch's default) from `rng`.
    pub fn new(
        ps: &mut ParamSet,
        name: &str,
        fan_in: usize,
        fan_out: usize,
        rng: &mut impl rand::Rng,
    ) -> Self {
        let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
        let w = Mat::from_fn(fan_out, fan_in, |_, _| rng.random_range(-bound..bound));
        let b = Mat::from_fn(fan_out, 1, |_, _| rng.random_range(-bound..bound));
        Self {
            w: ps.add(format!("{name}.weight"), w),
            b: ps.add(format!("{name}.bias"), b),
        }
    }

    /// `W x + b` for every column of `x`.
    pub fn forward(&self, ps: &ParamSet, x: &Mat) -> Mat {
        self.forward_with(ps, x, false)
    }

    /// [`Linear::forward`]; `spiking` says that `x` holds small non-negative integers
    /// (spike counts), so the product may take the spike-aware kernel (see [`matmul`]).
    pub fn forward_with(&self, ps: &ParamSet, x: &Mat, spiking: bool) -> Mat {
        let mut y = matmul::linear_forward_product(&ps.tensors[self.w], x, spiking);
        let b = &ps.tensors[self.b];
        for mut col in y.column_iter_mut() {
            col += b.column(0);
        }
        y
    }

    /// Accumulates dW, db into `grads` and returns dx.
    pub fn backward(&self, ps: &ParamSet, grads: &mut [Mat], x: &Mat, dy: &Mat) -> Mat {
        self.backward_with(ps, grads, x, dy, false)
    }

    /// [`Linear::backward`] with the `spiking` hint of [`Linear::forward_with`].
    pub fn backward_with(
        &self,
        ps: &ParamSet,
        grads: &mut [Mat],
        x: &Mat,
        dy: &Mat,
        spiking: bool,
    ) -> Mat {
        matmul::add_weight_grad(&mut grads[self.w], dy, x, spiking);
        let db = dy.column_sum();
        grads[self.b] += db;
        matmul::tn_auto(&ps.tensors[self.w], dy)
    }
}

/// Mish, x·tanh(ln(1 + eˣ)), elementwise.
pub fn mish(x: &Mat) -> Mat {
    x.map(mish_scalar)
}

/// Above this, Mish is x and its derivative 1 in f32 (tanh(softplus(20)) rounds to 1).
const MISH_LINEAR: f32 = 20.0;

/// Mish of one value with one exponential: with e = eˣ and n = e(e + 2),
/// tanh(ln(1 + e)) = ((1 + e)² − 1) / ((1 + e)² + 1) = n / (n + 2).
pub fn mish_scalar(x: f32) -> f32 {
    if x > MISH_LINEAR {
        return x;
    }
    let e = x.exp();
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

/// dy/dx of Mish: tanh(sp) + x·sech²(sp)·σ(x) with sp = softplus(x), from one
/// exponential: tanh(sp) = n/(n + 2), sech²(sp) = 4(n + 1)/(n + 2)², σ(x) = e/(1 + e).
pub fn mish_grad(x: f32) -> f32 {
    if x > MISH_LINEAR {
        return 1.0;
    }
    let e = x.exp();
    let n = e * (e + 2.0);
    let d = n + 2.0;
    n / d + x * (4.0 * (n + 1.0) / (d * d)) * (e / (1.0 + e))
}

/// Backward of Mish: dx = dy ∘ mish'(x).
pub fn mish_backward(x: &Mat, dy: &Mat) -> Mat {
    x.zip_map(dy, |x, g| g * mish_grad(x))
}

/// Mean squared error and its gradient with respect to `pred`.
pub fn mse(pred: &Mat, target: &Mat) -> (f32, Mat) {
    let n = pred.len().max(1) as f32;
    let diff = pred - target;
    let loss = diff.iter().map(|d| d * d).sum::<f32>() / n;
    (loss, diff * (2.0 / n))
}

/// Σ a_ij·b_ij in f64 (a scalar loss with a known gradient, a dot product of gradients).
pub fn dot_f64(a: &Mat, b: &Mat) -> f64 {
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| f64::from(*x) * f64::from(*y))
        .sum()
}

#[cfg(test)]
pub(crate) mod gradcheck {
    //! Finite-difference gradient checks in f64 arithmetic on f32 code: central
    //! differences with step 1e-2 relative on small inputs, compared with a tolerance on
    //! the relative error that f32 rounding allows.
    use super::Mat;

    /// Tolerance of every finite-difference check (relative error, f32 forward passes).
    pub(crate) const FD_TOL: f64 = 2e-2;

    /// Largest relative error between `analytic` and central differences of `f` around `x`.
    pub(crate) fn check(x: &Mat, analytic: &Mat, f: &mut dyn FnMut(&Mat) -> f64) -> f64 {
        let mut worst = 0.0f64;
        for i in 0..x.len() {
            let h = 1e-2f32 * x[i].abs().max(0.1);
            let mut xp = x.clone();
            xp[i] += h;
            let mut xm = x.clone();
            xm[i] -= h;
            let num = (f(&xp) - f(&xm)) / (f64::from(xp[i]) - f64::from(xm[i]));
            let a = f64::from(analytic[i]);
            let err = (num - a).abs() / (num.abs().max(a.abs()).max(1e-2));
            worst = worst.max(err);
        }
        worst
    }

    /// A deterministic "random" matrix.
    pub(crate) fn mat(r: usize, c: usize, seed: u64) -> Mat {
        let mut s = seed.wrapping_mul(sim::seed::GOLDEN) | 1;
        Mat::from_fn(r, c, |_, _| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
    }

    /// Spikes at about `rate`, plus a few 2s and 3s where `residual` (the residual stream).
    pub(crate) fn spikes(r: usize, c: usize, rate: f32, residual: bool, seed: u64) -> Mat {
        let u = mat(r, c, seed);
        Mat::from_fn(r, c, |i, j| {
            let x = (u[(i, j)] + 1.0) / 2.0;
            if residual && x < rate / 4.0 {
                2.0 + f32::from(u8::from(x < rate / 16.0))
            } else {
                f32::from(u8::from(x < rate))
            }
        })
    }

    pub(crate) fn bits(m: &Mat) -> Vec<u32> {
        m.iter().map(|v| v.to_bits()).collect()
    }

    /// Weighted sum of outputs: a scalar loss with a known gradient `w`.
    pub(crate) use super::dot_f64 as dot;
}

#[cfg(test)]
mod tests {
    use super::gradcheck::{FD_TOL, check, dot, mat};
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn linear_backward_matches_finite_differences() {
        let mut ps = ParamSet::new();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let l = Linear::new(&mut ps, "fc", 5, 4, &mut rng);
        let x = mat(5, 3, 2);
        let w_out = mat(4, 3, 3);
        let mut grads = ps.zeros_like();
        let dx = l.backward(&ps, &mut grads, &x, &w_out);
        let e = check(&x, &dx, &mut |x| dot(&l.forward(&ps, x), &w_out));
        assert!(e < FD_TOL, "dx {e}");
        for idx in [l.w, l.b] {
            let p0 = ps.tensors[idx].clone();
            let e = check(&p0, &grads[idx], &mut |p| {
                let mut q = ps.clone();
                q.tensors[idx] = p.clone();
                dot(&l.forward(&q, &x), &w_out)
            });
            assert!(e < FD_TOL, "{} {e}", ps.names[idx]);
        }
    }

    #[test]
    fn mish_backward_matches_finite_differences() {
        let x = mat(6, 4, 5) * 4.0;
        let w = mat(6, 4, 6);
        let dx = mish_backward(&x, &w);
        let e = check(&x, &dx, &mut |x| dot(&mish(x), &w));
        assert!(e < FD_TOL, "{e}");
    }

    #[test]
    fn one_exponential_mish_matches_the_definition() {
        // x·tanh(ln(1 + eˣ)) and its derivative in f64, against the f32 one-exp forms.
        let (mut worst_y, mut worst_g) = (0.0f64, 0.0f64);
        for i in 0..=6400 {
            let x = -40.0 + i as f32 / 80.0;
            let xd = f64::from(x);
            let sp = xd.exp().ln_1p();
            let t = sp.tanh();
            let y = xd * t;
            let sig = 1.0 / (1.0 + (-xd).exp());
            let g = t + xd * (1.0 - t * t) * sig;
            worst_y = worst_y.max((f64::from(mish_scalar(x)) - y).abs() / y.abs().max(1e-6));
            worst_g = worst_g.max((f64::from(mish_grad(x)) - g).abs() / g.abs().max(1e-3));
        }
        // The three-transcendental f32 forms this replaced, for scale.
        let (mut old_y, mut old_g) = (0.0f64, 0.0f64);
        for i in 0..=6400 {
            let x = -40.0 + i as f32 / 80.0;
            let xd = f64::from(x);
            let t = xd.exp().ln_1p().tanh();
            let (y, g) = (xd * t, t + xd * (1.0 - t * t) / (1.0 + (-xd).exp()));
            let sp = if x > 20.0 { x } else { x.exp().ln_1p() };
            let tf = sp.tanh();
            let gf = tf + x * (1.0 - tf * tf) / (1.0 + (-x).exp());
            old_y = old_y.max((f64::from(x * tf) - y).abs() / y.abs().max(1e-6));
            old_g = old_g.max((f64::from(gf) - g).abs() / g.abs().max(1e-3));
        }
        // No more than twice the error of the form it replaced (both are worst where mish'
        // crosses 0, x ≈ −1.19, an absolute error of ~2e-8).
        assert!(
            worst_y <= 2.0 * old_y && worst_g <= 2.0 * old_g,
            "mish {worst_y} (before {old_y}), mish' {worst_g} (before {old_g})"
        );
    }

    #[test]
    fn mse_gradient_matches_finite_differences() {
        let p = mat(3, 4, 7);
        let t = mat(3, 4, 8);
        let (_, g) = mse(&p, &t);
        let e = check(&p, &g, &mut |p| f64::from(mse(p, &t).0));
        assert!(e < FD_TOL, "{e}");
    }
}
