//! Interop with DPPO's data layout: writes a demonstration [`Dataset`] as `train.npz`
//! (`states`, `actions`, `rewards`, `terminals`, `traj_lengths`, with states and actions
//! normalised to [−1, 1]) and `normalization.npz` (`obs_min`, `obs_max`, `action_min`,
//! `action_max`), through the maintained `ndarray-npy` crate. Normalisation is DPPO's:
//! 2·(x − min)/(max − min + 1e-6) − 1 with the dataset's own statistics. `states` are the
//! observations before each action (the final observation of an episode is dropped) and
//! `terminals` marks the last step of every trajectory. Not for reading npz files back.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2};
use ndarray_npy::NpzWriter;
use sim::Dataset;

use crate::{ExpertError, Result};

fn normalize(x: f32, lo: f32, hi: f32) -> f32 {
    2.0 * (x - lo) / (hi - lo + 1e-6) - 1.0
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> ExpertError {
    ExpertError::Io(format!("{}: {e}", path.display()))
}

/// Writes `name.npz` into `dir` atomically: the archive is built in memory (datasets are
/// megabytes), then written by [`sim::fsio::write_atomic`].
fn write_npz(dir: &Path, name: &str, arrays: &[(&str, NpzArray)]) -> Result<PathBuf> {
    let path = dir.join(name);
    let mut npz = NpzWriter::new(Cursor::new(Vec::new()));
    for (key, arr) in arrays {
        let r = match arr {
            NpzArray::F2(a) => npz.add_array(*key, a),
            NpzArray::F1(a) => npz.add_array(*key, a),
            NpzArray::B1(a) => npz.add_array(*key, a),
            NpzArray::I1(a) => npz.add_array(*key, a),
        };
        r.map_err(|e| io_err(&path, e))?;
    }
    let bytes = npz.finish().map_err(|e| io_err(&path, e))?.into_inner();
    sim::fsio::write_atomic(&path, &bytes).map_err(|e| io_err(&path, e))?;
    Ok(path)
}

enum NpzArray {
    F2(Array2<f32>),
    F1(Array1<f32>),
    B1(Array1<bool>),
    I1(Array1<i64>),
}

/// Writes `train.npz` and `normalization.npz` for `data` into `dir` (created if missing)
/// and returns their paths.
pub fn export_dppo(data: &Dataset, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let n = &data.normalization;
    let (od, ad) = (data.spec.obs_dim, data.spec.action_dim);
    let total: usize = data.episodes.iter().map(|e| e.actions.len()).sum();
    let mut states = Array2::<f32>::zeros((total, od));
    let mut actions = Array2::<f32>::zeros((total, ad));
    let mut rewards = Array1::<f32>::zeros(total);
    let mut terminals = Array1::<bool>::from_elem(total, false);
    let mut lengths = Array1::<i64>::zeros(data.episodes.len());
    let mut row = 0;
    for (k, ep) in data.episodes.iter().enumerate() {
        let len = ep.actions.len();
        lengths[k] = len as i64;
        for t in 0..len {
            for (i, v) in ep.observations[t].iter().enumerate().take(od) {
                states[[row, i]] = normalize(*v, n.obs_min[i], n.obs_max[i]);
            }
            for (i, v) in ep.actions[t].iter().enumerate().take(ad) {
                actions[[row, i]] = normalize(*v, n.action_min[i], n.action_max[i]);
            }
            rewards[row] = ep.rewards[t];
            terminals[row] = t + 1 == len;
            row += 1;
        }
    }
    let train = write_npz(
        dir,
        "train.npz",
        &[
            ("states", NpzArray::F2(states)),
            ("actions", NpzArray::F2(actions)),
            ("rewards", NpzArray::F1(rewards)),
            ("terminals", NpzArray::B1(terminals)),
            ("traj_lengths", NpzArray::I1(lengths)),
        ],
    )?;
    let norm = write_npz(
        dir,
        "normalization.npz",
        &[
            ("obs_min", NpzArray::F1(Array1::from(n.obs_min.clone()))),
            ("obs_max", NpzArray::F1(Array1::from(n.obs_max.clone()))),
            (
                "action_min",
                NpzArray::F1(Array1::from(n.action_min.clone())),
            ),
            (
                "action_max",
                NpzArray::F1(Array1::from(n.action_max.clone())),
            ),
        ],
    )?;
    Ok((train, norm))
}
