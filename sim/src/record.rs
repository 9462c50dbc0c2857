//! Episode recording and the dataset file format demonstrations are stored in.
//!
//! What it is for: [`Episode`] (seed, task, observations, actions, rewards, success flags
//! and end-effector/object poses per step, for training and for plots) and [`Dataset`]
//! (episodes + task spec + per-dimension min/max normalization + format version +
//! checksum), written atomically (temporary file, then rename) and read back by a loader
//! that rejects a wrong magic, version, task, dimensions or checksum with a clear message.
//! What it is not for: producing the actions (that is `expert`) or training on them.
//!
//! File format: one JSON object (`serde_json`). The checksum is FNV-1a 64 over the JSON
//! text of the dataset written with `checksum = 0`; f32 values round-trip exactly through
//! `serde_json`, so re-encoding on load reproduces the same text.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::env::{Env, Obs, Step};
use crate::error::{Result, SimError};
use crate::tasks::TaskSpec;

/// Magic string at the head of every dataset file.
pub const DATASET_MAGIC: &str = "lsdppo-sim-dataset";
/// Current dataset format version.
pub const DATASET_VERSION: u32 = 1;

/// One recorded episode. `observations` and the pose lists hold one entry more than
/// `actions`: entry t is the state before action t, the last entry the final state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Reset seed.
    pub seed: u64,
    /// Task name.
    pub task: String,
    /// Observations, `len = actions.len() + 1`.
    pub observations: Vec<Obs>,
    /// Actions as given to `step` (before clipping).
    pub actions: Vec<Vec<f32>>,
    /// Reward of each step.
    pub rewards: Vec<f32>,
    /// Success flag of each step.
    pub successes: Vec<bool>,
    /// End-effector pose (position 3, quaternion 4) per state.
    pub ee_poses: Vec<[f32; 7]>,
    /// Main object pose per state.
    pub object_poses: Vec<[f32; 7]>,
}

impl Episode {
    /// Starts recording from a freshly reset environment and its first observation.
    pub fn start(env: &Env, obs: &Obs) -> Self {
        let (ee, object) = env.poses().unwrap_or(([0.0; 7], [0.0; 7]));
        Self {
            seed: env.seed(),
            task: env.spec().name.clone(),
            observations: vec![obs.clone()],
            actions: Vec::new(),
            rewards: Vec::new(),
            successes: Vec::new(),
            ee_poses: vec![ee],
            object_poses: vec![object],
        }
    }

    /// Appends one step taken with `action`.
    pub fn push(&mut self, action: &[f32], step: &Step) {
        self.observations.push(step.obs.clone());
        self.actions.push(action.to_vec());
        self.rewards.push(step.reward);
        self.successes.push(step.success);
        self.ee_poses.push(step.info.ee_pose);
        self.object_poses.push(step.info.object_pose);
    }

    /// Number of steps.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True when no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Whether the success predicate held at any step.
    pub fn succeeded(&self) -> bool {
        self.successes.iter().any(|s| *s)
    }

    fn check(&self, spec: &TaskSpec) -> std::result::Result<(), String> {
        if self.task != spec.name {
            return Err(format!(
                "episode of task `{}` in a `{}` dataset",
                self.task, spec.name
            ));
        }
        let n = self.actions.len();
        let lens = [
            ("observations", self.observations.len(), n + 1),
            ("rewards", self.rewards.len(), n),
            ("successes", self.successes.len(), n),
            ("ee_poses", self.ee_poses.len(), n + 1),
            ("object_poses", self.object_poses.len(), n + 1),
        ];
        for (what, got, want) in lens {
            if got != want {
                return Err(format!(
                    "episode (seed {}) has {got} {what}, expected {want}",
                    self.seed
                ));
            }
        }
        if let Some(o) = self.observations.iter().find(|o| o.len() != spec.obs_dim) {
            return Err(format!(
                "observation of length {}, task obs_dim is {}",
                o.len(),
                spec.obs_dim
            ));
        }
        if let Some(a) = self.actions.iter().find(|a| a.len() != spec.action_dim) {
            return Err(format!(
                "action of length {}, task action_dim is {}",
                a.len(),
                spec.action_dim
            ));
        }
        let values = [
            (
                "observation",
                self.observations
                    .iter()
                    .flatten()
                    .copied()
                    .collect::<Vec<_>>(),
            ),
            ("action", self.actions.iter().flatten().copied().collect()),
            ("reward", self.rewards.clone()),
        ];
        for (what, v) in values {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(format!(
                    "episode (seed {}) has a non-finite {what} value (entry {i})",
                    self.seed
                ));
            }
        }
        Ok(())
    }
}

/// Per-dimension minimum and maximum over a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalization {
    /// Observation minimum per dimension.
    pub obs_min: Vec<f32>,
    /// Observation maximum per dimension.
    pub obs_max: Vec<f32>,
    /// Action minimum per dimension.
    pub action_min: Vec<f32>,
    /// Action maximum per dimension.
    pub action_max: Vec<f32>,
}

fn min_max<'a>(rows: impl Iterator<Item = &'a Vec<f32>>, dim: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lo = vec![f32::INFINITY; dim];
    let mut hi = vec![f32::NEG_INFINITY; dim];
    for r in rows {
        for (i, v) in r.iter().enumerate().take(dim) {
            lo[i] = lo[i].min(*v);
            hi[i] = hi[i].max(*v);
        }
    }
    // An empty dataset normalizes nothing: use the identity range.
    for i in 0..dim {
        if lo[i] > hi[i] {
            lo[i] = -1.0;
            hi[i] = 1.0;
        }
    }
    (lo, hi)
}

/// A set of episodes of one task with everything needed to use them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// Always [`DATASET_MAGIC`].
    pub magic: String,
    /// Format version, [`DATASET_VERSION`] when written by this crate.
    pub version: u32,
    /// The task the episodes belong to.
    pub spec: TaskSpec,
    /// Min/max normalization statistics over all observations and actions.
    pub normalization: Normalization,
    /// The episodes.
    pub episodes: Vec<Episode>,
    /// How the episodes were produced (absent in hand-built datasets).
    #[serde(default)]
    pub generator: Option<Generator>,
    /// FNV-1a 64 checksum (see the module docs).
    pub checksum: u64,
}

/// Provenance of generated demonstrations: what a reader needs to know to trust or redo
/// them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Generator {
    /// What produced the data (command and version).
    pub source: String,
    /// Base seed of the attempts.
    pub seed: u64,
    /// Std of the DART noise on executed motion actions (recorded actions are clean).
    pub noise: f32,
    /// Attempts run.
    pub attempts: usize,
    /// Successful attempts among them.
    pub successes: usize,
    /// Attempts allowed per episode (absent in files written before per-episode retries).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retries: Option<usize>,
    /// Which slice of a larger run the file holds (absent for a whole run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardInfo>,
}

/// The slice of a generation run one shard holds: episodes
/// [`ShardInfo::range`] of a run of `episodes` episodes split `count` ways.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardInfo {
    /// 0-based shard index, below `count`.
    pub index: usize,
    /// Number of shards the run is split into.
    pub count: usize,
    /// Episodes of the whole run.
    pub episodes: usize,
}

impl ShardInfo {
    /// Parses `I/N` (0-based I < N) for a run of `episodes` episodes; every shard must get
    /// at least one episode.
    pub fn parse(text: &str, episodes: usize) -> Result<Self> {
        let bad = |why: &str| SimError::InvalidParams(format!("shard `{text}`: {why}"));
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| bad("expected I/N, e.g. 0/4"))?;
        let index: usize = i.trim().parse().map_err(|_| bad("I is not a number"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("N is not a number"))?;
        if count == 0 || index >= count {
            return Err(bad("needs 0 ≤ I < N"));
        }
        if count > episodes {
            return Err(bad(&format!(
                "{count} shards of {episodes} episodes leave some shard empty"
            )));
        }
        Ok(Self {
            index,
            count,
            episodes,
        })
    }

    /// The episode indices of this shard: `[E·I/N, E·(I+1)/N)`.
    pub fn range(&self) -> std::ops::Range<usize> {
        let at = |i: usize| (self.episodes as u128 * i as u128 / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }
}

/// FNV-1a 64 of `bytes` (dataset checksums; other crates use it to notice a changed
/// file, never for security).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

impl Dataset {
    /// Builds a dataset, checking every episode against `spec` and computing the
    /// normalization statistics and checksum.
    pub fn new(spec: TaskSpec, episodes: Vec<Episode>) -> Result<Self> {
        for e in &episodes {
            e.check(&spec).map_err(SimError::InvalidEpisode)?;
        }
        let (obs_min, obs_max) = min_max(
            episodes.iter().flat_map(|e| e.observations.iter()),
            spec.obs_dim,
        );
        let (action_min, action_max) = min_max(
            episodes.iter().flat_map(|e| e.actions.iter()),
            spec.action_dim,
        );
        let mut d = Self {
            magic: DATASET_MAGIC.to_owned(),
            version: DATASET_VERSION,
            spec,
            normalization: Normalization {
                obs_min,
                obs_max,
                action_min,
                action_max,
            },
            episodes,
            generator: None,
            checksum: 0,
        };
        d.seal()?;
        Ok(d)
    }

    /// What a file with a valid checksum can still get wrong: an unknown task, zero
    /// dimensions, no episodes, normalisation vectors of the wrong length or with a
    /// minimum above its maximum. (JSON cannot spell a non-finite number and the parser
    /// refuses numbers beyond f32; the finiteness checks here and in the episode check
    /// hold whatever the parser does.)
    fn check_contents(&self) -> std::result::Result<(), String> {
        let spec = &self.spec;
        crate::task_index(&spec.name).map_err(|e| e.to_string())?;
        if spec.obs_dim == 0 || spec.action_dim == 0 {
            return Err(format!(
                "obs_dim {} / action_dim {}: dimensions must be positive",
                spec.obs_dim, spec.action_dim
            ));
        }
        if self.episodes.is_empty() {
            return Err("the dataset holds no episodes".to_owned());
        }
        let n = &self.normalization;
        let vectors = [
            ("obs", &n.obs_min, &n.obs_max, spec.obs_dim),
            ("action", &n.action_min, &n.action_max, spec.action_dim),
        ];
        for (what, lo, hi, dim) in vectors {
            if lo.len() != dim || hi.len() != dim {
                return Err(format!(
                    "{what} normalization has {} / {} entries, the dimension is {dim}",
                    lo.len(),
                    hi.len()
                ));
            }
            let bad = lo
                .iter()
                .zip(hi)
                .position(|(a, b)| !(a.is_finite() && b.is_finite() && a <= b));
            if let Some(i) = bad {
                return Err(format!(
                    "{what} normalization entry {i}: min {} / max {} (must be finite with min ≤ max)",
                    lo[i], hi[i]
                ));
            }
        }
        Ok(())
    }

    /// Recomputes the checksum after a field (e.g. [`Dataset::generator`]) was set.
    pub fn seal(&mut self) -> Result<()> {
        self.checksum = self.compute_checksum()?;
        Ok(())
    }

    fn encode(&self) -> Result<Vec<u8>> {
        serde_json::to_vec(self)
            .map_err(|e| SimError::InvalidParams(format!("dataset does not encode: {e}")))
    }

    fn compute_checksum(&self) -> Result<u64> {
        let mut copy = self.clone();
        copy.checksum = 0;
        Ok(fnv1a(&copy.encode()?))
    }

    /// Writes the dataset to `path` atomically ([`crate::fsio::write_atomic`]).
    pub fn write(&self, path: &Path) -> Result<()> {
        let io = |source| SimError::Io {
            path: path.to_owned(),
            source,
        };
        let bytes = self.encode()?;
        crate::fsio::write_atomic(path, &bytes).map_err(io)
    }

    /// Joins the `count` shards of one generation run (any order) into the dataset the
    /// unsharded run writes: the same task, generator source, seed, noise and retries in
    /// every part, each shard index once with the episode count its slice has, episodes
    /// in shard order, attempts and successes summed, statistics and checksum recomputed.
    pub fn merge_shards(mut parts: Vec<Dataset>) -> Result<Self> {
        let bad = |why: String| SimError::Shards(why);
        let Some(first) = parts.first() else {
            return Err(bad("no shards given".to_owned()));
        };
        let info = |d: &Dataset, k: usize| -> Result<(Generator, ShardInfo)> {
            let g = d.generator.clone().ok_or_else(|| {
                bad(format!(
                    "part {k} has no generator record (not written by `lsdppo demos`)"
                ))
            })?;
            let s = g.shard.ok_or_else(|| {
                bad(format!(
                    "part {k} is a whole run, not a shard (no --shard when generated)"
                ))
            })?;
            Ok((g, s))
        };
        let (g0, s0) = info(first, 0)?;
        let spec = first.spec.clone();
        if parts.len() != s0.count {
            return Err(bad(format!(
                "{} parts given for a run split into {} shards",
                parts.len(),
                s0.count
            )));
        }
        for (k, d) in parts.iter().enumerate() {
            let (g, s) = info(d, k)?;
            if d.spec != spec {
                return Err(bad(format!(
                    "part {k} is task `{}` ({} obs / {} action dims), part 0 is `{}` ({} / {})",
                    d.spec.name,
                    d.spec.obs_dim,
                    d.spec.action_dim,
                    spec.name,
                    spec.obs_dim,
                    spec.action_dim
                )));
            }
            let same = g.source == g0.source
                && g.seed == g0.seed
                && g.noise.to_bits() == g0.noise.to_bits()
                && g.retries == g0.retries;
            if !same {
                return Err(bad(format!(
                    "part {k} was generated differently (source `{}`, seed {}, noise {}, retries {:?}) \
                     from part 0 (`{}`, {}, {}, {:?})",
                    g.source, g.seed, g.noise, g.retries, g0.source, g0.seed, g0.noise, g0.retries
                )));
            }
            if s.count != s0.count || s.episodes != s0.episodes {
                return Err(bad(format!(
                    "part {k} is shard {}/{} of {} episodes, part 0 is a shard of {}/{} of {} episodes",
                    s.index, s.count, s.episodes, s0.index, s0.count, s0.episodes
                )));
            }
            if d.episodes.len() > s.range().len() {
                return Err(bad(format!(
                    "part {k} (shard {}/{}) holds {} episodes, its slice has {}",
                    s.index,
                    s.count,
                    d.episodes.len(),
                    s.range().len()
                )));
            }
        }
        parts.sort_by_key(|d| d.generator.as_ref().and_then(|g| g.shard).map(|s| s.index));
        for (i, d) in parts.iter().enumerate() {
            let s = d.generator.as_ref().and_then(|g| g.shard).map(|s| s.index);
            if s != Some(i) {
                return Err(bad(format!(
                    "shard {i}/{} is missing (or another is given twice)",
                    s0.count
                )));
            }
        }
        let attempts = parts
            .iter()
            .filter_map(|d| d.generator.as_ref())
            .map(|g| g.attempts)
            .sum();
        let successes = parts
            .iter()
            .filter_map(|d| d.generator.as_ref())
            .map(|g| g.successes)
            .sum();
        let episodes = parts.into_iter().flat_map(|d| d.episodes).collect();
        let mut merged = Dataset::new(spec, episodes)?;
        merged.generator = Some(Generator {
            attempts,
            successes,
            shard: None,
            ..g0
        });
        merged.seal()?;
        Ok(merged)
    }

    /// Reads a dataset and checks it: magic, version, checksum, the dimensions of every
    /// episode, and — when `expect` is given — that it is for that task with those dims.
    pub fn read(path: &Path, expect: Option<&TaskSpec>) -> Result<Self> {
        let bad = |reason: String| SimError::BadDataset {
            path: path.to_owned(),
            reason,
        };
        let bytes = std::fs::read(path).map_err(|source| SimError::Io {
            path: path.to_owned(),
            source,
        })?;
        let d: Self =
            serde_json::from_slice(&bytes).map_err(|e| bad(format!("not a dataset file: {e}")))?;
        if d.magic != DATASET_MAGIC {
            return Err(bad(format!("magic `{}` is not `{DATASET_MAGIC}`", d.magic)));
        }
        if d.version != DATASET_VERSION {
            return Err(bad(format!(
                "format version {} is not the supported version {DATASET_VERSION}",
                d.version
            )));
        }
        let sum = d.compute_checksum()?;
        if sum != d.checksum {
            return Err(bad(format!(
                "checksum mismatch: stored {:016x}, computed {sum:016x}",
                d.checksum
            )));
        }
        if let Some(want) = expect {
            if d.spec.name != want.name {
                return Err(bad(format!(
                    "dataset is for task `{}`, expected `{}`",
                    d.spec.name, want.name
                )));
            }
            if d.spec.obs_dim != want.obs_dim || d.spec.action_dim != want.action_dim {
                return Err(bad(format!(
                    "dataset dims obs {} / action {} do not match the task's {} / {}",
                    d.spec.obs_dim, d.spec.action_dim, want.obs_dim, want.action_dim
                )));
            }
        }
        d.check_contents().map_err(bad)?;
        for e in &d.episodes {
            e.check(&d.spec).map_err(bad)?;
        }
        Ok(d)
    }
}
