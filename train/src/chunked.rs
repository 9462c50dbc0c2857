//! Both cores in every training loop, deterministically: a minibatch of B columns is split
//! into a FIXED number of contiguous column ranges ([`ranges`]), each range's work runs on
//! the rayon pool ([`par_ranges`]), and per-range gradients are summed in range order
//! ([`sum_grads`]) — so the bits depend on the chunk count, never on the thread count.
//! [`chunked_grads`] is the common case (forward + loss + backward per range); loops with a
//! whole-minibatch step between forward and backward (the DPPO actor's advantage
//! normalisation and entropy term) call the three pieces themselves.
//!
//! Not for the products inside one range (that is `layers`) and not for the rollouts (the
//! environments step in parallel in `rl::rollout`).

use std::ops::Range;

use rayon::prelude::*;

use crate::layers::Mat;

/// Gradient chunks per minibatch of the RL and behaviour-cloning loops (DPPO actor and
/// critic, Gaussian PPO, GBC). Fixed, independent of the thread count; 2 fills the two
/// cores of the machines this runs on without splitting products below a useful width.
pub const GRAD_CHUNKS: usize = 2;

/// Widest gradient chunk of the RL loops, columns: a minibatch of B columns is split into
/// [`chunks_for`]`(B)` chunks. Wide minibatches (DPPO's 10,000) in narrow chunks keep each
/// chunk's activations in cache and its buffers reused by the allocator; the count depends
/// on B only, never on the thread count. 128 columns (384 time-stacked SNN columns, one
/// chunk's forward cache ≈ 7 MB at H 256) gave DPPO updates of 10.2–11.2 s against
/// 11.1–12.5 s with 512 in one round on the AVX-512 machine (docs/RESULTS.md); 64 gave
/// 11.9 s.
pub const MAX_CHUNK_COLS: usize = 128;

/// The fixed number of gradient chunks of a minibatch of `b` columns: at least
/// [`GRAD_CHUNKS`], more when the chunks would be wider than [`MAX_CHUNK_COLS`].
pub fn chunks_for(b: usize) -> usize {
    GRAD_CHUNKS.max(b.div_ceil(MAX_CHUNK_COLS))
}

/// `chunks` contiguous ranges covering `0..n` (the first ones one wider when `n` does not
/// divide; empty ranges dropped). Depends only on `n` and `chunks`.
pub fn ranges(n: usize, chunks: usize) -> Vec<Range<usize>> {
    let per = n.div_ceil(chunks.max(1));
    (0..chunks.max(1))
        .map(|c| (c * per).min(n)..((c + 1) * per).min(n))
        .filter(|r| !r.is_empty())
        .collect()
}

/// `f(k, range)` of every range `k`, computed in parallel, returned in range order.
pub fn par_ranges<T, F>(ranges: &[Range<usize>], f: F) -> Vec<T>
where
    T: Send,
    F: Fn(usize, Range<usize>) -> T + Sync,
{
    ranges
        .par_iter()
        .enumerate()
        .map(|(k, r)| f(k, r.clone()))
        .collect()
}

/// The sum of per-chunk gradients, accumulated in the given (chunk) order onto `zeros`.
pub fn sum_grads(zeros: Vec<Mat>, parts: impl IntoIterator<Item = Vec<Mat>>) -> Vec<Mat> {
    let mut grads = zeros;
    for g in parts {
        for (acc, gi) in grads.iter_mut().zip(g) {
            *acc += gi;
        }
    }
    grads
}

/// Gradient lanes: the ranges of a minibatch are dealt out in [`GRAD_LANES`] contiguous
/// runs; each lane computes its ranges one after the other, accumulating into one gradient
/// buffer of its own, and the lanes' buffers are summed in lane order. The bits depend on
/// the ranges and the lane count only, never on the thread count (with one thread the lanes
/// run one after the other). Against a buffer per range, summed afterwards, this zeroes
/// and sums two buffers instead of one per range (the DPPO update has 79 ranges per
/// minibatch: zeroing them was 2–3 % of a fine-tuning iteration in the profile) and keeps
/// two gradients alive instead of all of them.
pub const GRAD_LANES: usize = 2;

/// `f(k, range, grads)` of every range `k` of `rs`, with `grads` its lane's buffer (see
/// [`GRAD_LANES`]; `f` adds its gradient into it); returns the outputs in range order and
/// the lanes' sum (`zeros()` when `rs` is empty).
pub fn lane_grads<T, Z, F>(rs: &[Range<usize>], zeros: Z, f: F) -> (Vec<T>, Vec<Mat>)
where
    T: Send,
    Z: Fn() -> Vec<Mat> + Sync,
    F: Fn(usize, Range<usize>, &mut [Mat]) -> T + Sync,
{
    let lanes = ranges(rs.len(), GRAD_LANES);
    let parts: Vec<(Vec<T>, Vec<Mat>)> = par_ranges(&lanes, |_, lane| {
        let mut g = zeros();
        let outs = lane.map(|k| f(k, rs[k].clone(), &mut g)).collect();
        (outs, g)
    });
    let (outs, grads): (Vec<Vec<T>>, Vec<Vec<Mat>>) = parts.into_iter().unzip();
    let mut grads = grads.into_iter();
    let sum = match grads.next() {
        Some(first) => sum_grads(first, grads),
        None => zeros(),
    };
    (outs.into_iter().flatten().collect(), sum)
}

/// Splits `0..n` into `chunks` ranges, runs `f(range, grads)` on each in parallel,
/// accumulating into its lane's gradient buffer ([`lane_grads`]), and returns the per-range
/// outputs in order and the gradients summed in lane order.
pub fn chunked_grads<T, Z, F>(n: usize, chunks: usize, zeros: Z, f: F) -> (Vec<T>, Vec<Mat>)
where
    T: Send,
    Z: Fn() -> Vec<Mat> + Sync,
    F: Fn(Range<usize>, &mut [Mat]) -> T + Sync,
{
    lane_grads(&ranges(n, chunks), zeros, |_, r, g| f(r, g))
}

/// Runs `f` on a rayon pool of `threads` threads (for the thread-count tests).
#[cfg(test)]
pub(crate) fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("rayon pool")
        .install(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_cover_the_columns_once_in_order() {
        for n in 0..40 {
            for c in 1..6 {
                let rs = ranges(n, c);
                assert!(rs.len() <= c);
                let flat: Vec<usize> = rs.iter().cloned().flatten().collect();
                assert_eq!(flat, (0..n).collect::<Vec<_>>(), "n {n} chunks {c}");
            }
        }
    }

    #[test]
    fn the_sum_is_the_same_bits_for_one_and_two_threads() {
        // Values whose float sum depends on the order: only a fixed order gives fixed bits.
        let col = |j: usize| 1.0e7f32 * ((j * 7919 % 13) as f32 - 6.0) + j as f32 * 0.37;
        let run = || {
            chunked_grads(
                1001,
                4,
                || vec![Mat::zeros(1, 1)],
                |r, g| {
                    for j in r.clone() {
                        g[0][(0, 0)] += col(j);
                    }
                    r.len()
                },
            )
        };
        let (n1, g1) = with_threads(1, run);
        let (n2, g2) = with_threads(2, run);
        assert_eq!(n1, vec![251, 251, 251, 248]);
        assert_eq!(n1, n2);
        assert_eq!(g1[0][(0, 0)].to_bits(), g2[0][(0, 0)].to_bits());
    }
}
