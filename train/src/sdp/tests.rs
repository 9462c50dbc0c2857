//! Tests of the SDP: whole-network backward passes against finite differences (SNN and
//! ANN, with and without SDLI) and the configuration's TOML round trip.

use super::*;
use crate::layers::gradcheck::{FD_TOL, check, dot, mat};

fn tiny(sdli: bool) -> SdpConfig {
    SdpConfig {
        obs_dim: 5,
        action_dim: 2,
        horizon: 2,
        k_steps: 4,
        k_finetune: 2,
        hidden: 6,
        blocks: 2,
        snn_t: 3,
        time_dim: 4,
        time_hidden: 5,
        time_out: 3,
        cond_hidden: 5,
        cond_out: 3,
        sdli: sdli.then(SdliConfig::default),
        ..SdpConfig::cpu_default(5, 2)
    }
}

/// The tiny network with the smooth stand-in spike (so the forward pass is
/// differentiable) and doubled LayerNorm gains, which drive the neurons through their
/// threshold region.
fn smooth_net(sdli: bool, seed: u64) -> (Sdp, ParamSet) {
    let mut ps = ParamSet::new();
    let mut net = Sdp::new(tiny(sdli), &mut ps, seed);
    net.spike = SpikeFn::Smooth;
    for n in &net.norms {
        ps.tensors[n.gain] *= 2.0;
    }
    (net, ps)
}

/// The whole network's backward pass against finite differences, with the smooth
/// stand-in spike so the forward pass is differentiable.
#[test]
fn whole_sdp_backward_matches_finite_differences() {
    for sdli in [false, true] {
        let (net, ps) = smooth_net(sdli, 3);
        assert_backward_matches_fd(&net, &ps, 0.2, &format!("sdli {sdli}"));
    }
}

/// The firing-rate penalty's gradient: `backward_rate` of ⟨ε̂, w⟩ + λ × the mean spike
/// rate (over the LIF layers, each over its neurons, T steps and the batch) against finite
/// differences of that objective, with the smooth spike, with and without SDLI.
#[test]
fn rate_penalty_backward_matches_finite_differences() {
    for sdli in [false, true] {
        let (net, ps) = smooth_net(sdli, 5);
        let (b, lambda, psi) = (3, 0.7f32, 0.2);
        let (x, s, w) = (mat(4, b, 1), mat(5, b, 2), mat(4, b, 3));
        let t = [0, 2, 3];
        let per_layer = (net.config.hidden * net.config.snn_t * b) as f32;
        let objective = |q: &ParamSet| {
            let (e, c) = net.forward(q, &x, &t, &s, psi);
            let rate = c.spikes.iter().sum::<f32>() / (per_layer * c.spikes.len() as f32);
            dot(&e, &w) + f64::from(lambda * rate)
        };
        let (_, cache) = net.forward(&ps, &x, &t, &s, psi);
        assert_eq!(cache.spikes.len(), 1 + 2 * net.config.blocks);
        let by_hand = cache.spikes.iter().sum::<f32>() / (per_layer * cache.spikes.len() as f32);
        assert_eq!(net.mean_spike_rate(&cache).to_bits(), by_hand.to_bits());
        let mut grads = ps.zeros_like();
        net.backward_rate(&ps, &mut grads, &cache, &w, lambda);
        let mut plain = ps.zeros_like();
        net.backward(&ps, &mut plain, &cache, &w);
        assert!(grads != plain, "the penalty changes the gradient");
        for idx in 0..ps.tensors.len() {
            let p0 = ps.tensors[idx].clone();
            let e = check(&p0, &grads[idx], &mut |p| {
                let mut q = ps.clone();
                q.tensors[idx] = p.clone();
                objective(&q)
            });
            assert!(
                e < FD_TOL,
                "sdli {sdli}: {} relative error {e}",
                ps.names[idx]
            );
        }
    }
}

/// Every parameter's backward gradient of `⟨forward(x, t, s), w⟩` on a fixed batch of 3
/// against central finite differences, within `FD_TOL`; `psi` is the SDLI strength.
#[track_caller]
fn assert_backward_matches_fd(net: &Sdp, ps: &ParamSet, psi: f32, label: &str) {
    let b = 3;
    let (x, s, w) = (mat(4, b, 1), mat(5, b, 2), mat(4, b, 3));
    let t = [0, 2, 3];
    let (_, cache) = net.forward(ps, &x, &t, &s, psi);
    let mut grads = ps.zeros_like();
    net.backward(ps, &mut grads, &cache, &w);
    for idx in 0..ps.tensors.len() {
        let p0 = ps.tensors[idx].clone();
        let e = check(&p0, &grads[idx], &mut |p| {
            let mut q = ps.clone();
            q.tensors[idx] = p.clone();
            dot(&net.forward(&q, &x, &t, &s, psi).0, &w)
        });
        assert!(e < FD_TOL, "{label}: {} relative error {e}", ps.names[idx]);
    }
}

#[test]
fn ann_backward_matches_finite_differences_and_has_the_infer_core_layout() {
    let cfg = tiny(false).ann_of();
    let mut ps = ParamSet::new();
    let net = Sdp::new(cfg.clone(), &mut ps, 4);
    // time 2 + cond 2 + body 2 + decoder, no LayerNorm.
    assert_eq!((net.linears.len(), net.norms.len()), (7, 0));
    let spec = cfg.to_spec(255, 1e-3).expect("spec");
    assert_eq!(spec.layer_count(), net.linears.len());
    for (l, lin) in net.linears.iter().enumerate() {
        let g = spec.layer(l);
        assert_eq!(
            ps.tensors[lin.w].shape(),
            (g.fan_out, g.fan_in),
            "layer {l} ({})",
            spec.layer_name(l)
        );
    }
    let (x, s) = (mat(4, 3, 1), mat(5, 3, 2));
    let (_, cache) = net.forward(&ps, &x, &[0, 2, 3], &s, 0.0);
    assert!(cache.spikes.is_empty());
    assert_backward_matches_fd(&net, &ps, 0.0, "ann");
    let with_sdli = SdpConfig {
        sdli: Some(SdliConfig::default()),
        ..cfg
    };
    assert!(with_sdli.to_spec(255, 1e-3).is_err(), "SDLI needs the SNN");
}

#[test]
fn config_round_trips_through_toml() {
    let c = SdpConfig {
        sdli: Some(SdliConfig::default()),
        ..SdpConfig::paper(31, 7)
    };
    let text = toml::to_string(&c).expect("toml");
    let back: SdpConfig = toml::from_str(&text).expect("parse");
    assert_eq!(back, c);
    assert!(
        toml::from_str::<SdpConfig>("hidden = 3").is_err(),
        "missing fields are an error"
    );
}
