"""PyTorch reference of the lsdppo networks (the SDP and the ANN diffusion MLP).

`model` holds the networks, written from the network contract (docs/METHOD.md section 1)
and loading what `lsdppo export` writes (`.safetensors`); `parity` checks them against
the Rust side's eps_hat and infer-core's f32 chain; `bench` times the training step and the
batch-1 action chunk for `lsdppo bench train|infer --against-pytorch`. Not needed to build
or test the Rust workspace.
"""
