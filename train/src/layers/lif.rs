//! Leaky integrate-and-fire neurons over T timesteps with soft reset, and their
//! backpropagation through time with the surrogate gradient dS/du ≈ (1 + g|u − u_thr|)⁻².
//!
//! Time-stacked matrices hold timestep τ in columns τ·B .. (τ+1)·B. Forward, per τ:
//! u_τ = β·v_{τ−1} + I_τ, S_τ = Θ(u_τ − u_thr), v_τ = u_τ − u_thr·S_τ (v_0 = 0). The
//! backward pass keeps the gradient through the reset (dv/du = 1 − u_thr·σ'(u)), so with
//! [`SpikeFn::Smooth`] — a differentiable stand-in whose derivative *is* the surrogate —
//! forward and backward are exact partners and the BPTT can be checked against finite
//! differences. Training uses [`SpikeFn::Heaviside`]. Not for the layers around the
//! neurons.

use serde::{Deserialize, Serialize};

use super::{Mat, Wide};

/// The spike nonlinearity of the forward pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SpikeFn {
    /// Θ(u − u_thr): real spikes (training and inference).
    Heaviside,
    /// F(u − u_thr) with F(x) = x/(1 + g|x|), whose derivative is the surrogate; for
    /// gradient checks only.
    Smooth,
}

/// LIF parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lif {
    /// Membrane decay β.
    pub beta: f32,
    /// Threshold u_thr.
    pub threshold: f32,
    /// Surrogate sharpness g.
    pub surrogate: f32,
    /// Forward nonlinearity.
    pub spike: SpikeFn,
}

/// Pre-reset membranes u_τ (time-stacked), for the backward pass.
#[derive(Debug, Clone)]
pub struct LifCache {
    u: Mat,
}

impl LifCache {
    /// The pre-reset membranes u_τ (time-stacked, `n × t·b`); a neuron spiked at τ
    /// exactly when u_τ − u_thr ≥ 0 (the Heaviside forward).
    pub fn membranes(&self) -> &Mat {
        &self.u
    }
}

impl Lif {
    #[inline(always)]
    pub(crate) fn spike(&self, u: f32) -> f32 {
        let x = u - self.threshold;
        match self.spike {
            SpikeFn::Heaviside => f32::from(u8::from(x >= 0.0)),
            SpikeFn::Smooth => x / (1.0 + self.surrogate * x.abs()),
        }
    }

    #[inline(always)]
    fn surrogate_grad(&self, u: f32) -> f32 {
        let d = 1.0 + self.surrogate * (u - self.threshold).abs();
        1.0 / (d * d)
    }

    /// Runs `t` timesteps on time-stacked input currents (`n × t·b`); returns the spikes.
    pub fn forward(&self, input: &Mat, t: usize) -> (Mat, LifCache) {
        let n = input.nrows();
        self.forward_affine(input, &vec![1.0; n], &vec![0.0; n], t, true)
    }

    /// Runs `t` timesteps on the currents xᵢ·gainᵢ + shiftᵢ of `x` (a LayerNorm's
    /// normalised output and its affine part, applied on the fly). With `stacked`, `x` is
    /// time-stacked (`n × t·b`); without, it is one block of `b` columns that every
    /// timestep reads (direct coding of the encoding layer).
    pub fn forward_affine(
        &self,
        x: &Mat,
        gain: &[f32],
        shift: &[f32],
        t: usize,
        stacked: bool,
    ) -> (Mat, LifCache) {
        let n = x.nrows();
        let b = if stacked {
            x.ncols() / t.max(1)
        } else {
            x.ncols()
        };
        let mut u = vec![0.0f32; n * t * b];
        let mut s = vec![0.0f32; n * t * b];
        let mut v = vec![0.0f32; n * b];
        let xs = x.as_slice();
        let (beta, thr) = (self.beta, self.threshold);
        // Compiled for the widest SIMD level the CPU has ([`Wide`]): the loops are
        // elementwise or per-column sums, so every level gives the same bits.
        pulp::Arch::new().dispatch(Wide(
            #[inline(always)]
            || {
                for tau in 0..t {
                    let at = if stacked { tau * b * n } else { 0 };
                    let span = tau * b * n..(tau + 1) * b * n;
                    let (xc, uc, sc) = (&xs[at..at + b * n], &mut u[span.clone()], &mut s[span]);
                    let cols = xc
                        .chunks_exact(n.max(1))
                        .zip(uc.chunks_exact_mut(n.max(1)))
                        .zip(sc.chunks_exact_mut(n.max(1)))
                        .zip(v.chunks_exact_mut(n.max(1)));
                    for (((xcol, ucol), scol), vcol) in cols {
                        let lanes = xcol
                            .iter()
                            .zip(gain)
                            .zip(shift)
                            .zip(ucol.iter_mut())
                            .zip(scol.iter_mut())
                            .zip(vcol.iter_mut());
                        match self.spike {
                            // The hot loop: a branch-free compare the compiler vectorises.
                            SpikeFn::Heaviside => {
                                for (((((xi, g), sh), ui), si), vi) in lanes {
                                    let uu = beta * *vi + (xi * g + sh);
                                    let sp = f32::from(u8::from(uu - thr >= 0.0));
                                    *ui = uu;
                                    *si = sp;
                                    *vi = uu - thr * sp;
                                }
                            }
                            SpikeFn::Smooth => {
                                for (((((xi, g), sh), ui), si), vi) in lanes {
                                    let uu = beta * *vi + (xi * g + sh);
                                    let sp = self.spike(uu);
                                    *ui = uu;
                                    *si = sp;
                                    *vi = uu - thr * sp;
                                }
                            }
                        }
                    }
                }
            },
        ));
        (
            Mat::from_vec(n, t * b, s),
            LifCache {
                u: Mat::from_vec(n, t * b, u),
            },
        )
    }

    /// BPTT: the gradient of the input currents from the gradient of the spikes.
    pub fn backward(&self, cache: &LifCache, ds: &Mat, t: usize) -> Mat {
        self.backward_in_place(cache, ds.clone(), t)
    }

    /// [`Lif::backward`] that overwrites `ds` with the input gradient (no new matrix).
    pub fn backward_in_place(&self, cache: &LifCache, mut ds: Mat, t: usize) -> Mat {
        let (n, tb) = ds.shape();
        let b = tb / t.max(1);
        // g_v: gradient of the post-reset membrane v_τ, flowing from step τ+1.
        let mut g_v = vec![0.0f32; n * b];
        let (dss, us) = (ds.as_mut_slice(), cache.u.as_slice());
        // Compiled for the widest SIMD level the CPU has ([`Wide`]): the loops are
        // elementwise or per-column sums, so every level gives the same bits.
        pulp::Arch::new().dispatch(Wide(
            #[inline(always)]
            || {
                for tau in (0..t).rev() {
                    let span = tau * b * n..(tau + 1) * b * n;
                    let (dc, uc) = (&mut dss[span.clone()], &us[span]);
                    for ((gv, d), u) in g_v.iter_mut().zip(dc).zip(uc) {
                        let sg = self.surrogate_grad(*u);
                        let g_u = *d * sg + *gv * (1.0 - self.threshold * sg);
                        *d = g_u;
                        *gv = self.beta * g_u;
                    }
                }
            },
        ));
        ds
    }
}

#[cfg(test)]
mod tests {
    use super::super::gradcheck::{FD_TOL, check, dot, mat};
    use super::*;

    fn lif(spike: SpikeFn) -> Lif {
        Lif {
            beta: 0.9,
            threshold: 1.0,
            surrogate: 4.0,
            spike,
        }
    }

    #[test]
    fn bptt_matches_finite_differences_of_the_smooth_neuron() {
        let l = lif(SpikeFn::Smooth);
        let t = 3;
        let x = mat(5, 2 * t, 11) * 2.0 + Mat::from_element(5, 2 * t, 0.6);
        let w = mat(5, 2 * t, 12);
        let (_, cache) = l.forward(&x, t);
        let dx = l.backward(&cache, &w, t);
        let e = check(&x, &dx, &mut |x| dot(&l.forward(x, t).0, &w));
        assert!(e < FD_TOL, "{e}");
    }

    #[test]
    fn heaviside_neuron_integrates_fires_and_soft_resets() {
        let l = lif(SpikeFn::Heaviside);
        // Constant input 0.6: u = 0.6, 1.14 (spike, v = 0.14), 0.726.
        let x = Mat::from_element(1, 3, 0.6);
        let (s, cache) = l.forward(&x, 3);
        assert_eq!(s.as_slice(), &[0.0, 1.0, 0.0]);
        let u: Vec<f32> = cache.u.iter().copied().collect();
        for (got, want) in u.iter().zip([0.6f32, 1.14, 0.726]) {
            assert!((got - want).abs() < 1e-6, "{u:?}");
        }
    }
}
