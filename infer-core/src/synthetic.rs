//! Seeded synthetic tensors for a [`ModelSpec`]: weights uniform in ±gain/√fan-in,
//! small biases, LayerNorm gains near 1, normalisation ranges around [−1, 1]. For tests,
//! energy counting of a shape without a trained model (`lsdppo energy --random`) and
//! benchmarks. Stateless (each value is a hash of seed, tensor and index), so it needs no
//! memory and gives the same numbers everywhere. Not a training initialiser.

use crate::spec::ModelSpec;
use crate::writer::{SourceTensor, TensorSource};

/// Synthetic tensors of `spec` from `seed`.
#[derive(Debug, Clone, Copy)]
pub struct SyntheticSource {
    /// The shape the values are for.
    pub spec: ModelSpec,
    /// The seed.
    pub seed: u64,
    /// Multiplier of the weight range (1.0: ±1/√fan-in).
    pub weight_gain: f32,
}

impl SyntheticSource {
    /// Synthetic tensors with weight gain 1.
    pub const fn new(spec: ModelSpec, seed: u64) -> Self {
        Self {
            spec,
            seed,
            weight_gain: 1.0,
        }
    }

    /// A uniform number in [−1, 1) from (tensor code, index).
    fn unit(&self, code: u64, index: usize) -> f32 {
        let mut z = self.seed
            ^ code.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (index as u64).wrapping_mul(0xD1B5_4A32_D192_ED03);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 23) as f32 - 1.0
    }
}

impl TensorSource for SyntheticSource {
    fn get(&self, tensor: SourceTensor, index: usize) -> f32 {
        match tensor {
            SourceTensor::ObsMin => -1.0 - 0.5 * (self.unit(1, index) + 1.0),
            SourceTensor::ObsMax => 1.0 + 0.5 * (self.unit(2, index) + 1.0),
            SourceTensor::ActMin => -1.0 + 0.2 * self.unit(3, index),
            SourceTensor::ActMax => 1.0 + 0.2 * self.unit(4, index),
            SourceTensor::Weight(l) => {
                let fan_in = self.spec.layer(l % crate::spec::MAX_LAYERS).fan_in.max(1) as f32;
                self.weight_gain * self.unit(100 + l as u64, index) / libm::sqrtf(fan_in)
            }
            SourceTensor::Bias(l) => 0.1 * self.unit(200 + l as u64, index),
            SourceTensor::LnGain(l) => 1.0 + 0.2 * self.unit(300 + l as u64, index),
            SourceTensor::LnShift(l) => 0.3 * self.unit(400 + l as u64, index),
        }
    }
}
