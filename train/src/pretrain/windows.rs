//! The training windows of a demonstration dataset: every (`obs[s]`,
//! `actions[s..s+H]`) inside an episode, normalised to [−1, 1] with the dataset's
//! statistics. Not for sampling them (see the training loop).

use sim::Dataset;

use crate::export::to_unit;
use crate::layers::Mat;
use crate::{Error, Result};

/// Normalised training windows of a dataset.
#[derive(Debug, Clone)]
pub struct Windows {
    /// Observations (obs × N).
    pub obs: Mat,
    /// Action chunks (chunk × N).
    pub actions: Mat,
}

impl Windows {
    /// Every (`obs[s]`, `actions[s..s+horizon]`) inside an episode of `data`.
    pub fn of(data: &Dataset, horizon: usize) -> Result<Self> {
        let n = &data.normalization;
        let (od, ad) = (data.spec.obs_dim, data.spec.action_dim);
        let mut cols: Vec<(usize, usize)> = Vec::new();
        for (e, ep) in data.episodes.iter().enumerate() {
            for s in 0..(ep.actions.len() + 1).saturating_sub(horizon) {
                cols.push((e, s));
            }
        }
        if cols.is_empty() {
            return Err(Error::Config(
                "dataset has no episode as long as the action horizon",
            ));
        }
        let obs = Mat::from_fn(od, cols.len(), |i, c| {
            let (e, s) = cols[c];
            to_unit(
                data.episodes[e].observations[s][i],
                n.obs_min[i],
                n.obs_max[i],
            )
        });
        let actions = Mat::from_fn(horizon * ad, cols.len(), |i, c| {
            let (e, s) = cols[c];
            let (k, d) = (i / ad, i % ad);
            to_unit(
                data.episodes[e].actions[s + k][d],
                n.action_min[d],
                n.action_max[d],
            )
        });
        Ok(Self { obs, actions })
    }

    /// Number of windows.
    pub fn len(&self) -> usize {
        self.obs.ncols()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
