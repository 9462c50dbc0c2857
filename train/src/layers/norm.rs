//! LayerNorm over the features of each column (population variance, learnable gain and
//! shift), with its backward pass. Not for batch normalisation.

use serde::{Deserialize, Serialize};

use super::{Mat, ParamSet, Wide};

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

    /// Normalises every column of `x`. Each column's mean and variance are sequential
    /// sums in feature order (the order of infer-core's f32 path); 16 columns are
    /// summed side by side, which keeps every column's order and bits but lets the
    /// independent sums overlap.
    pub fn forward(&self, ps: &ParamSet, x: &Mat) -> (Mat, NormCache) {
        let cache = self.normalize(x.clone());
        let (g, b) = self.affine(ps);
        let n = x.nrows();
        let mut y = Vec::with_capacity(x.len());
        for col in cache.xhat.as_slice().chunks_exact(n.max(1)) {
            y.extend(col.iter().zip(g).zip(b).map(|((h, gi), bi)| h * gi + bi));
        }
        (Mat::from_vec(n, x.ncols(), y), cache)
    }

    /// The gain and shift as slices: the output of a column is x̂ᵢ·γᵢ + βᵢ.
    pub fn affine<'a>(&self, ps: &'a ParamSet) -> (&'a [f32], &'a [f32]) {
        (
            ps.tensors[self.gain].as_slice(),
            ps.tensors[self.shift].as_slice(),
        )
    }

    /// Normalises `x` in place (x̂ = (x − mean)/σ per column, before gain and shift) and
    /// keeps it as the cache: for a consumer that applies [`LayerNorm::affine`] itself
    /// (the LIF layers), so the normalised output is never stored twice.
    pub fn normalize(&self, mut x: Mat) -> NormCache {
        let (n, cols) = x.shape();
        let nf = n.max(1) as f32;
        let mut rstd = vec![0.0f32; cols];
        let xs = x.as_mut_slice();
        let mut mean = [0.0f32; LANES];
        // Compiled for the widest SIMD level the CPU has ([`Wide`]): the loops are
        // elementwise or per-column sums, so every level gives the same bits.
        pulp::Arch::new().dispatch(Wide(
            #[inline(always)]
            || {
                for c0 in (0..cols).step_by(LANES) {
                    let w = LANES.min(cols - c0);
                    column_sums(xs, n, c0, w, &mut mean, |v, _| v);
                    for m in &mut mean[..w] {
                        *m /= nf;
                    }
                    let mut var = [0.0f32; LANES];
                    column_sums(xs, n, c0, w, &mut var, |v, q| (v - mean[q]) * (v - mean[q]));
                    for q in 0..w {
                        let r = 1.0 / (var[q] / nf + self.eps).sqrt();
                        rstd[c0 + q] = r;
                        let c = c0 + q;
                        for v in &mut xs[c * n..(c + 1) * n] {
                            *v = (*v - mean[q]) * r;
                        }
                    }
                }
            },
        ));
        NormCache { xhat: x, rstd }
    }

    /// The normalised input x̂ of a cache.
    pub fn normalized(cache: &NormCache) -> &Mat {
        &cache.xhat
    }

    /// Accumulates dγ, dβ and returns dx.
    pub fn backward(&self, ps: &ParamSet, grads: &mut [Mat], cache: &NormCache, dy: &Mat) -> Mat {
        self.backward_in_place(ps, grads, cache, dy.clone())
    }

    /// [`LayerNorm::backward`] that overwrites `dy` with dx (no new matrix).
    pub fn backward_in_place(
        &self,
        ps: &ParamSet,
        grads: &mut [Mat],
        cache: &NormCache,
        mut dy: Mat,
    ) -> Mat {
        let g = ps.tensors[self.gain].as_slice();
        let (n, cols) = dy.shape();
        let nf = n.max(1) as f32;
        let (mut dg, mut db) = (vec![0.0f32; n], vec![0.0f32; n]);
        let xhs = cache.xhat.as_slice();
        // Compiled for the widest SIMD level the CPU has ([`Wide`]): the loops are
        // elementwise or per-column sums, so every level gives the same bits.
        pulp::Arch::new().dispatch(Wide(
            #[inline(always)]
            || {
                for (c, dyc) in dy
                    .as_mut_slice()
                    .chunks_exact_mut(n.max(1))
                    .enumerate()
                    .take(cols)
                {
                    let xh = &xhs[c * n..(c + 1) * n];
                    for i in 0..n {
                        dg[i] += dyc[i] * xh[i];
                        db[i] += dyc[i];
                    }
                    // Two sums in LANES partial sums each (vectorisable); their order is fixed.
                    let (mut sd, mut sdx) = ([0.0f32; LANES], [0.0f32; LANES]);
                    for ((dch, xch), gch) in
                        dyc.chunks(LANES).zip(xh.chunks(LANES)).zip(g.chunks(LANES))
                    {
                        for q in 0..dch.len() {
                            let d = dch[q] * gch[q];
                            sd[q] += d;
                            sdx[q] += d * xch[q];
                        }
                    }
                    let (sum_d, sum_dx) = (sd.iter().sum::<f32>(), sdx.iter().sum::<f32>());
                    let r = cache.rstd[c] / nf;
                    for i in 0..n {
                        let d = dyc[i] * g[i];
                        dyc[i] = r * (nf * d - sum_d - xh[i] * sum_dx);
                    }
                }
            },
        ));
        grads[self.gain] += Mat::from_vec(n, 1, dg);
        grads[self.shift] += Mat::from_vec(n, 1, db);
        dy
    }
}

/// Columns summed side by side in [`LayerNorm::forward`] (and partial sums per column in
/// its backward pass).
const LANES: usize = 16;

/// `out[q] = Σ_i f(x[i, c0 + q], q)` for the `w` columns from `c0`, each sum sequential in
/// row order starting from 0 (the columns' sums interleaved, not reassociated).
#[inline(always)]
fn column_sums(
    xs: &[f32],
    n: usize,
    c0: usize,
    w: usize,
    out: &mut [f32; LANES],
    f: impl Fn(f32, usize) -> f32,
) {
    let block = &xs[c0 * n..(c0 + w) * n];
    *out = [0.0; LANES];
    for i in 0..n {
        for q in 0..w {
            out[q] += f(block[q * n + i], q);
        }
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
