//! `train`: the std trainer of the spiking diffusion policy.
//!
//! What it is for: layers with forward and backward passes (BPTT through LIF neurons),
//! optimizers, DDPM behaviour-cloning pretraining, DPPO fine-tuning with state-dependent
//! latency injection (SDLI), the paper's baselines, evaluation, and export of quantized
//! weights into `infer-core` model blobs.
//!
//! What it is not for: the device-side forward pass (that is `infer-core`, which this
//! crate writes blobs for) or the physics (that is `sim`). It may depend on `infer-core`,
//! `sim`, nalgebra and rayon, and never on `expert` or `tools`.
//!
//! Where things are: `layers`, `optim` (building blocks); `sdp`, `diffusion`, `pretrain`
//! (the network and its behaviour-cloning pretraining); `rl` (environment adapter,
//! rollouts, GAE, critic, reward scaler, observation normalisers shared by the RL
//! trainers); `dppo` (SDPPO / L-SDPPO fine-tuning);
//! `gbc`, `gauss_ppo` (the Gaussian baselines); `run` (a run folder: state, metrics,
//! best validation, time budget); `eval`, `export`, `import` (safetensors back to a network), `files`.
//!
//! Matrices are nalgebra `DMatrix<f32>` (products through matrixmultiply, ≈ 40 GFLOP/s on
//! one core here, docs/ARCHITECTURE.md); batches are columns, so a layer is one product.

pub mod error;
pub mod layers;
pub mod sdp;

pub use error::{Error, Result};
pub mod chunked;
pub mod crosscheck;
pub mod diffusion;
pub mod dppo;
pub mod energy;
pub mod eval;
pub mod export;
pub mod files;
pub mod gauss_ppo;
pub mod gbc;
pub mod import;
pub mod optim;
pub mod pretrain;
pub mod rl;
pub mod run;
pub mod variant;
