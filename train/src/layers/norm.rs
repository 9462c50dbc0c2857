//! LayerNorm over the features of each column (population variance, learnable gain and
//! shift), with its backward pass. Not for batch normalisation.

use serde::{Deserialize, Serialize};

use super::{Mat, ParamSet};

/// LayerNorm with gain γ (init 1) and shift β (init 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LayerNorm {
    /// Index of γ.
    pub gain: usize,
    /// Index of β.
    pub shift: usize,
    /// ε added to the variance.
    pub eps: f32,
}

/// What the backward pass needs: the normalised input and 1/σ per column.
#[derive(Debug, Clone)]
pub struct NormCache {
    xhat: Mat,
    rstd: Vec<f32>,
}

impl LayerNorm {
    /// Registers a LayerNorm over `n` features.
    pub fn new(ps: &mut ParamSet, name: &str, n: usize, eps: f32) -> Self {
        Self {
            gain: ps.add(format!("{name}.weight"), Mat::from_element(n, 1, 1.0)),
            shift: ps.add(format!("{name}.bias"), Mat::zeros(n, 1)),
            eps,
        }
    }

    /// Normalises every column of `x`.
    pub fn forward(&self, ps: &ParamSet, x: &Mat) -> (Mat, NormCache) {
        let n = x.nrows().max(1) as f32;
        let (g, b) = (&ps.tensors[self.gain], &ps.tensors[self.shift]);
        let mut xhat = x.clone();
        let mut rstd = Vec::with_capacity(x.ncols());
        let mut y = x.clone();
        for (mut xc, mut yc) in xhat.column_iter_mut().zip(y.column_iter_mut()) {
            let mean = xc.sum() / n;
            let var = xc.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
            let r = 1.0 / (var + self.eps).sqrt();
            for (i, v) in xc.iter_mut().enumerate() {
                *v = (*v - mean) * r;
                yc[i] = *v * g[i] + b[i];
            }
            rstd.push(r);
        }
        (y, NormCache { xhat, rstd })
    }

    /// Accumulates dγ, dβ and returns dx.
    pub fn backward(&self, ps: &ParamSet, grads: &mut [Mat], cache: &NormCache, dy: &Mat) -> Mat {
        let g = &ps.tensors[self.gain];
        let n = dy.nrows().max(1) as f32;
        let mut dx = dy.clone();
        let (mut dg, mut db) = (Mat::zeros(g.nrows(), 1), Mat::zeros(g.nrows(), 1));
        for (c, mut dxc) in dx.column_iter_mut().enumerate() {
            let xh = cache.xhat.column(c);
            let dyc = dy.column(c);
            let mut sum_d = 0.0;
            let mut sum_dx = 0.0;
            for i in 0..dyc.len() {
                dg[i] += dyc[i] * xh[i];
                db[i] += dyc[i];
                let d = dyc[i] * g[i];
                sum_d += d;
                sum_dx += d * xh[i];
            }
            let r = cache.rstd[c];
            for i in 0..dyc.len() {
                let d = dyc[i] * g[i];
                dxc[i] = r / n * (n * d - sum_d - xh[i] * sum_dx);
            }
        }
        grads[self.gain] += dg;
        grads[self.shift] += db;
        dx
    }
}

#[cfg(test)]
mod tests {
    use super::super::gradcheck::{FD_TOL, check, dot, mat};
    use super::*;

    #[test]
    fn layer_norm_backward_matches_finite_differences() {
        let mut ps = ParamSet::new();
        let ln = LayerNorm::new(&mut ps, "ln", 6, 1e-5);
        ps.tensors[ln.gain] = mat(6, 1, 1) + Mat::from_element(6, 1, 1.0);
        ps.tensors[ln.shift] = mat(6, 1, 2);
        let x = mat(6, 3, 3) * 2.0;
        let w = mat(6, 3, 4);
        let (_, cache) = ln.forward(&ps, &x);
        let mut grads = ps.zeros_like();
        let dx = ln.backward(&ps, &mut grads, &cache, &w);
        let e = check(&x, &dx, &mut |x| dot(&ln.forward(&ps, x).0, &w));
        assert!(e < FD_TOL, "dx {e}");
        for idx in [ln.gain, ln.shift] {
            let p0 = ps.tensors[idx].clone();
            let e = check(&p0, &grads[idx], &mut |p| {
                let mut q = ps.clone();
                q.tensors[idx] = p.clone();
                dot(&ln.forward(&q, &x).0, &w)
            });
            assert!(e < FD_TOL, "{} {e}", ps.names[idx]);
        }
    }
}
