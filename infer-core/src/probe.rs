//! Observation points inside one `act` call, for tools that compare the two numeric paths
//! layer by layer (`lsdppo crosscheck`): the chain calls a caller's [`Probe`] before each
//! denoising step (where it may replace x^t, so both paths see the same input), after every
//! LIF layer with its spikes, and after every denoiser call with ε̂. What it is not for:
//! flight use — [`crate::act`] runs the same chain with a probe that does nothing, and a
//! probe cannot change anything but x^t.

/// Callbacks of [`crate::act_probed`]; every method defaults to doing nothing.
pub trait Probe<V> {
    /// Before denoising step `t` (K − 1 down to 0) with the current normalised chunk x^t,
    /// which the probe may overwrite.
    fn before_step(&mut self, t: usize, x: &mut [V]) {
        let _ = (t, x);
    }
    /// After the LIF neurons of weighted layer `layer` ran at SNN timestep `tau` of step
    /// `t`, with their spikes (0 or 1 per neuron). Within a step the calls come layer by
    /// layer, each layer's timesteps in order (the chain runs an SNN layer-major).
    fn spikes(&mut self, t: usize, tau: usize, layer: usize, spikes: &[u8]) {
        let _ = (t, tau, layer, spikes);
    }
    /// After the denoiser of step `t`, with ε̂.
    fn eps(&mut self, t: usize, eps: &[V]) {
        let _ = (t, eps);
    }
}

/// The probe that observes nothing (what [`crate::act`] uses).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProbe;

impl<V> Probe<V> for NoProbe {}
