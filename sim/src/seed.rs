//! Deriving seeds from seeds: the golden-ratio stream constant and the SplitMix64 mixer.
//!
//! What it is for: one definition of how the workspace turns a base seed and a counter
//! (an environment, an episode, an attempt, an iteration) into a new seed, so the
//! constant is written once and every call site says which formula it uses. [`mix`]
//! spreads the counter over the bits with the 64-bit golden ratio and XORs it into the
//! base; [`scramble`] is SplitMix64's output function (Steele, Lea & Flood, 2014), which
//! turns such nearby inputs into unrelated outputs; [`derive()`] is the two together. What
//! it is not for: random numbers themselves (ChaCha8 does that) or anything that must be
//! cryptographically unpredictable. Changing a formula here changes every reset seed and
//! with it the golden hashes and demonstrations: these functions are frozen.

/// 2⁶⁴ / φ, rounded to odd: SplitMix64's stream increment ("golden gamma").
pub const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// `base` with counter `k` mixed in: `base ^ k · GOLDEN` (wrapping).
pub const fn mix(base: u64, k: u64) -> u64 {
    base ^ k.wrapping_mul(GOLDEN)
}

/// SplitMix64's output function: a bijection on `u64` whose outputs for nearby inputs
/// look unrelated.
pub const fn scramble(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seed derived from `base` and counter `k`: [`scramble`]`(`[`mix`]`(base, k))`.
pub const fn derive(base: u64, k: u64) -> u64 {
    scramble(mix(base, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The formula the call sites spelled out before this module existed.
    fn by_hand(a: u64, b: u64) -> u64 {
        let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    #[test]
    fn derive_matches_the_hand_written_splitmix_mix() {
        for (a, b) in [(0, 0), (0, 1), (7, 3), (u64::MAX, 12_345), (0x5D11, 99)] {
            assert_eq!(derive(a, b), by_hand(a, b));
            assert_eq!(mix(a, b), a ^ b.wrapping_mul(GOLDEN));
        }
    }

    #[test]
    fn scramble_of_zero_counter_is_splitmix64s_first_output() {
        // SplitMix64 seeded with 0 first adds GOLDEN and returns scramble of it:
        // 0xE220A8397B1DCDAF is the published first output for seed 0.
        assert_eq!(scramble(GOLDEN), 0xE220_A839_7B1D_CDAF);
    }
}
