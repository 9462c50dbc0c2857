//! `lsdppo_sim._core`: the zero-g cabin for Python. Two classes over the Rust simulator —
//! `Env` (one [`sim::Env`]) and `VecEnv` (one [`sim::VecEnv`], stepped on Rust threads
//! with the GIL released) — plus the seed derivations and a plain reference rollout the
//! Python tests compare the Gymnasium wrappers with. Values cross as flat lists of `f32`;
//! the Gymnasium classes, spaces and NumPy arrays are in `python/lsdppo_sim/__init__.py`.
//!
//! What it is for: a thin, bit-exact door into `sim`. What it is not for: any physics or
//! task logic of its own (it has none), or policies (those stay in `train` / `infer-core`).

use std::sync::Mutex;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// A simulator error as a Python `ValueError` with the simulator's message.
fn value_err(e: sim::SimError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// A poisoned lock (a panic inside the simulator on another call) as a `RuntimeError`.
fn poisoned<T>(_: T) -> PyErr {
    PyRuntimeError::new_err("the simulator panicked during an earlier call; make a new env")
}

/// Extra facts of a step: (elapsed_steps, stage, ee_pose, object_pose, grasp_assist).
type InfoTuple = (usize, u32, Vec<f32>, Vec<f32>, bool);
/// One step: (obs, reward, success, terminated, truncated, info).
type StepTuple = (Vec<f32>, f32, bool, bool, bool, InfoTuple);

fn step_tuple(s: sim::Step) -> StepTuple {
    let i = s.info;
    (
        s.obs,
        s.reward,
        s.success,
        s.terminated,
        s.truncated,
        (
            i.elapsed_steps,
            i.stage,
            i.ee_pose.to_vec(),
            i.object_pose.to_vec(),
            i.grasp_assist,
        ),
    )
}

/// The task's facts: (name, obs_dim, action_dim, max_episode_steps, control_dt).
type SpecTuple = (String, usize, usize, usize, f32);

fn spec_tuple(s: &sim::TaskSpec) -> SpecTuple {
    (
        s.name.clone(),
        s.obs_dim,
        s.action_dim,
        s.max_episode_steps,
        s.control_dt,
    )
}

/// Builds one environment of `task` with the episode options.
fn make_env(
    task: &str,
    max_episode_steps: Option<usize>,
    end_on_success: bool,
) -> PyResult<sim::Env> {
    let mut env = sim::Env::new(task, sim::Params::default()).map_err(value_err)?;
    if let Some(n) = max_episode_steps {
        if n == 0 {
            return Err(PyValueError::new_err(
                "max_episode_steps must be at least 1",
            ));
        }
        env = env.with_max_episode_steps(n);
    }
    Ok(env.with_end_on_success(end_on_success))
}

/// One cabin. `reset(seed)` starts the episode drawn from `seed`; `reset(None)` the next
/// episode of the last seed (`derive_seed(seed, k)` for the k-th reset after it).
#[pyclass(module = "lsdppo_sim._core")]
#[derive(Debug)]
struct Env {
    inner: Mutex<EnvState>,
}

#[derive(Debug)]
struct EnvState {
    env: sim::Env,
    base: u64,
    resets: u64,
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (task, seed = 0, max_episode_steps = None, end_on_success = false))]
    fn new(
        task: &str,
        seed: u64,
        max_episode_steps: Option<usize>,
        end_on_success: bool,
    ) -> PyResult<Self> {
        Ok(Self {
            inner: Mutex::new(EnvState {
                env: make_env(task, max_episode_steps, end_on_success)?,
                base: seed,
                resets: 0,
            }),
        })
    }

    /// (name, obs_dim, action_dim, max_episode_steps, control_dt).
    fn spec(&self) -> PyResult<SpecTuple> {
        let st = self.inner.lock().map_err(poisoned)?;
        Ok(spec_tuple(st.env.spec()))
    }

    /// Starts an episode; returns (first observation, the episode's seed).
    #[pyo3(signature = (seed = None))]
    fn reset(&self, py: Python<'_>, seed: Option<u64>) -> PyResult<(Vec<f32>, u64)> {
        let mut st = self.inner.lock().map_err(poisoned)?;
        let s = match seed {
            Some(s) => {
                (st.base, st.resets) = (s, 0);
                s
            }
            None if st.env.cabin().is_none() => st.base,
            None => {
                st.resets += 1;
                sim::seed::derive(st.base, st.resets)
            }
        };
        let st = &mut *st;
        let obs = py.detach(|| st.env.reset(s));
        Ok((obs, s))
    }

    /// One control step with a 7-D action (clipped to [−1, 1]; wrong length, NaN or inf
    /// is a `ValueError`, as is stepping before `reset`).
    fn step(&self, py: Python<'_>, action: Vec<f32>) -> PyResult<StepTuple> {
        let mut st = self.inner.lock().map_err(poisoned)?;
        let st = &mut *st;
        py.detach(|| st.env.step(&action))
            .map(step_tuple)
            .map_err(value_err)
    }
}

/// N cabins of one task stepped together on `threads` Rust threads, the GIL released;
/// finished episodes restart in the same step (the observation returned is the new
/// episode's, the last one of the old episode is in `final_obs`).
#[pyclass(module = "lsdppo_sim._core")]
#[derive(Debug)]
struct VecEnv {
    inner: Mutex<sim::VecEnv>,
}

/// One step of every cabin: (obs flat n × obs_dim, rewards, successes, terminated,
/// truncated, stages, final_obs per cabin or None).
type VecStepTuple = (
    Vec<f32>,
    Vec<f32>,
    Vec<bool>,
    Vec<bool>,
    Vec<bool>,
    Vec<u32>,
    Vec<Option<Vec<f32>>>,
);

#[pymethods]
impl VecEnv {
    #[new]
    #[pyo3(signature = (task, num_envs, threads = 2, max_episode_steps = None, end_on_success = false))]
    fn new(
        task: &str,
        num_envs: usize,
        threads: usize,
        max_episode_steps: Option<usize>,
        end_on_success: bool,
    ) -> PyResult<Self> {
        if max_episode_steps == Some(0) {
            return Err(PyValueError::new_err(
                "max_episode_steps must be at least 1",
            ));
        }
        let v = sim::VecEnv::new(task, sim::Params::default(), num_envs, threads)
            .map_err(value_err)?
            .map_envs(|e| {
                let e = match max_episode_steps {
                    Some(n) => e.with_max_episode_steps(n),
                    None => e,
                };
                e.with_end_on_success(end_on_success)
            });
        Ok(Self {
            inner: Mutex::new(v),
        })
    }

    /// (name, obs_dim, action_dim, max_episode_steps, control_dt).
    fn spec(&self) -> PyResult<SpecTuple> {
        let v = self.inner.lock().map_err(poisoned)?;
        Ok(spec_tuple(v.spec()))
    }

    /// Resets every cabin from the batch seed `base` (cabin i: `episode_seed(base, i, 0)`);
    /// returns the observations, flat.
    fn reset(&self, py: Python<'_>, base: u64) -> PyResult<Vec<f32>> {
        let mut v = self.inner.lock().map_err(poisoned)?;
        let v = &mut *v;
        Ok(py.detach(|| v.reset(base)).concat())
    }

    /// Steps every cabin with its action (`actions` flat, n × 7).
    fn step(&self, py: Python<'_>, actions: Vec<f32>) -> PyResult<VecStepTuple> {
        let mut v = self.inner.lock().map_err(poisoned)?;
        let v = &mut *v;
        let ad = v.spec().action_dim;
        if actions.len() != v.len() * ad {
            return Err(PyValueError::new_err(format!(
                "actions hold {} values; {} cabins × {ad} need {}",
                actions.len(),
                v.len(),
                v.len() * ad
            )));
        }
        let batch: Vec<Vec<f32>> = actions.chunks(ad).map(<[f32]>::to_vec).collect();
        let out = py.detach(|| v.step(&batch)).map_err(value_err)?;
        let n = out.steps.len();
        let (mut obs, mut rew, mut suc, mut term, mut trunc, mut stage) = (
            Vec::new(),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for s in out.steps {
            obs.extend_from_slice(&s.obs);
            rew.push(s.reward);
            suc.push(s.success);
            term.push(s.terminated);
            trunc.push(s.truncated);
            stage.push(s.info.stage);
        }
        Ok((obs, rew, suc, term, trunc, stage, out.final_obs))
    }
}

/// The seed of the k-th reset after seeding with `base` (`Env.reset(None)`).
#[pyfunction]
fn derive_seed(base: u64, k: u64) -> u64 {
    sim::seed::derive(base, k)
}

/// The seed of episode `k` of cabin `i` in a `VecEnv` reset with `base`.
#[pyfunction]
fn episode_seed(base: u64, i: usize, k: u64) -> u64 {
    sim::vec_env::episode_seed(base, i, k)
}

/// One reference step: (obs, reward, success, terminated, truncated).
type RefStep = (Vec<f32>, f32, bool, bool, bool);

/// The reference the bindings are tested against: a plain `sim::Env` reset with `seed`
/// and stepped with `actions` in a Rust loop, no wrapper in between. Returns the first
/// observation and one (obs, reward, success, terminated, truncated) per action; stops
/// after the step that ends the episode.
#[pyfunction]
#[pyo3(signature = (task, seed, actions, max_episode_steps = None, end_on_success = false))]
fn reference_rollout(
    task: &str,
    seed: u64,
    actions: Vec<Vec<f32>>,
    max_episode_steps: Option<usize>,
    end_on_success: bool,
) -> PyResult<(Vec<f32>, Vec<RefStep>)> {
    let mut env = make_env(task, max_episode_steps, end_on_success)?;
    let first = env.reset(seed);
    let mut out = Vec::with_capacity(actions.len());
    for a in &actions {
        let s = env.step(a).map_err(value_err)?;
        let end = s.terminated || s.truncated;
        out.push((s.obs, s.reward, s.success, s.terminated, s.truncated));
        if end {
            break;
        }
    }
    Ok((first, out))
}

/// The task names, in the paper's order.
#[pyfunction]
fn task_names() -> Vec<&'static str> {
    sim::TASK_NAMES.to_vec()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Env>()?;
    m.add_class::<VecEnv>()?;
    m.add_function(wrap_pyfunction!(derive_seed, m)?)?;
    m.add_function(wrap_pyfunction!(episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(reference_rollout, m)?)?;
    m.add_function(wrap_pyfunction!(task_names, m)?)?;
    Ok(())
}
