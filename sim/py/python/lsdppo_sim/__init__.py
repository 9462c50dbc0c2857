"""The L-SDPPO zero-g cabin as Gymnasium environments.

    import lsdppo_sim
    env = lsdppo_sim.make("cap", seed=0)            # a gymnasium.Env
    obs, info = env.reset(seed=3)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    venv = lsdppo_sim.make_vec("cap", num_envs=16, seed=0, threads=2)   # a VectorEnv

The physics, tasks, rewards and seeds are the Rust simulator's (`sim`), reached through
the compiled module `lsdppo_sim._core`: for the same seed and actions the observations and
rewards are bit for bit those of `sim::Env` (tested). Actions are 7-D in [-1, 1] (6-D
end-effector twist and the gripper; out-of-range values are clipped, NaN/inf and wrong
lengths raise ValueError). The reward is the staged reward of the task: shaped below 1,
exactly 1 while the success predicate holds; `info["success"]` is that predicate and
`info["stage"]` the task's stage. `terminated` is set only with `end_on_success=True`
(the paper's fixed-length episodes leave it off); `truncated` at `max_episode_steps`.

Seeds: `reset(seed=s)` starts the episode drawn from `s` (the same as `sim::Env::reset(s)`);
`reset()` then draws the k-th next episode from `derive_seed(s, k)`; a first `reset()`
without a seed uses the `seed` given to `make`. The vector env seeds cabin i's k-th
episode with `episode_seed(base, i, k)`, as `sim::VecEnv` does.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _core
from ._core import derive_seed, episode_seed, reference_rollout, task_names

__all__ = [
    "CabinEnv",
    "CabinVecEnv",
    "TASKS",
    "derive_seed",
    "episode_seed",
    "make",
    "make_vec",
    "reference_rollout",
]

#: The five tasks, in the paper's order (I-V).
TASKS = tuple(task_names())


def _spaces(obs_dim: int, action_dim: int):
    obs = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
    act = spaces.Box(-1.0, 1.0, shape=(action_dim,), dtype=np.float32)
    return obs, act


def _action_list(action, n: int) -> list:
    a = np.asarray(action, dtype=np.float32)
    if a.size != n:
        raise ValueError(f"an action has {n} entries, got an array of shape {a.shape}")
    return a.ravel().tolist()


class CabinEnv(gym.Env):
    """One cabin running `task` (see the module docs for seeds, reward and episode ends)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: str,
        seed: int = 0,
        max_episode_steps: Optional[int] = None,
        end_on_success: bool = False,
    ):
        self._env = _core.Env(task, seed, max_episode_steps, end_on_success)
        name, obs_dim, action_dim, steps, dt = self._env.spec()
        self.task, self.max_episode_steps, self.control_dt = name, steps, dt
        self.observation_space, self.action_space = _spaces(obs_dim, action_dim)
        self.episode_seed: Optional[int] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None and seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        super().reset(seed=seed)
        obs, self.episode_seed = self._env.reset(seed)
        return np.asarray(obs, dtype=np.float32), {"episode_seed": self.episode_seed}

    def step(self, action):
        a = _action_list(action, self.action_space.shape[0])
        obs, reward, success, terminated, truncated, info = self._env.step(a)
        elapsed, stage, ee, obj, grasp = info
        return (
            np.asarray(obs, dtype=np.float32),
            float(reward),
            bool(terminated),
            bool(truncated),
            {
                "success": bool(success),
                "stage": int(stage),
                "elapsed_steps": int(elapsed),
                "ee_pose": np.asarray(ee, dtype=np.float32),
                "object_pose": np.asarray(obj, dtype=np.float32),
                "grasp_assist": bool(grasp),
            },
        )


class CabinVecEnv(VectorEnv):
    """`num_envs` cabins of one task, stepped together on `threads` Rust threads without
    the GIL. Episodes that end restart in the same step (Gymnasium's SAME_STEP autoreset):
    the returned observation is the new episode's first, and `infos["final_obs"]` holds
    the ended episode's last observation where `infos["_final_obs"]` is True."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        task: str,
        num_envs: int,
        seed: int = 0,
        threads: int = 2,
        max_episode_steps: Optional[int] = None,
        end_on_success: bool = False,
    ):
        if num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self._env = _core.VecEnv(task, num_envs, threads, max_episode_steps, end_on_success)
        name, obs_dim, action_dim, steps, dt = self._env.spec()
        self.task, self.max_episode_steps, self.control_dt = name, steps, dt
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = _spaces(obs_dim, action_dim)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._seed0, self._resets = seed, 0
        self.base_seed: Optional[int] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        if seed is not None:
            if isinstance(seed, (list, tuple)):
                raise ValueError("CabinVecEnv takes one batch seed (cabin i gets episode_seed(seed, i, k))")
            if seed < 0:
                raise ValueError(f"seed must be a non-negative integer, got {seed}")
            self._seed0, self._resets = seed, 0
        base = self._seed0 if self._resets == 0 else derive_seed(self._seed0, self._resets)
        self._resets += 1
        self.base_seed = base
        obs = self._env.reset(base)
        n, d = self.num_envs, self.single_observation_space.shape[0]
        return np.asarray(obs, dtype=np.float32).reshape(n, d), {"base_seed": base}

    def step(self, actions):
        n, ad = self.num_envs, self.single_action_space.shape[0]
        a = np.asarray(actions, dtype=np.float32)
        if a.size != n * ad:
            raise ValueError(f"actions must have shape ({n}, {ad}), got {a.shape}")
        obs, rew, suc, term, trunc, stage, final = self._env.step(a.ravel().tolist())
        d = self.single_observation_space.shape[0]
        ended = np.array([f is not None for f in final], dtype=bool)
        final_obs = np.empty(n, dtype=object)
        for i, f in enumerate(final):
            final_obs[i] = None if f is None else np.asarray(f, dtype=np.float32)
        infos: dict[str, Any] = {
            "success": np.asarray(suc, dtype=bool),
            "stage": np.asarray(stage, dtype=np.int64),
            "final_obs": final_obs,
            "_final_obs": ended,
        }
        return (
            np.asarray(obs, dtype=np.float32).reshape(n, d),
            np.asarray(rew, dtype=np.float64),
            np.asarray(term, dtype=bool),
            np.asarray(trunc, dtype=bool),
            infos,
        )


def make(task: str, seed: int = 0, max_episode_steps: Optional[int] = None,
         end_on_success: bool = False) -> CabinEnv:
    """One cabin of `task` (one of `TASKS`); an unknown task raises ValueError."""
    return CabinEnv(task, seed, max_episode_steps, end_on_success)


def make_vec(task: str, num_envs: int, seed: int = 0, threads: int = 2,
             max_episode_steps: Optional[int] = None,
             end_on_success: bool = False) -> CabinVecEnv:
    """`num_envs` cabins of `task` stepped on `threads` Rust threads."""
    return CabinVecEnv(task, num_envs, seed, threads, max_episode_steps, end_on_success)


for _t in TASKS:
    gym.register(id=f"lsdppo/{_t}-v0", entry_point=CabinEnv, kwargs={"task": _t},
                 disable_env_checker=True)
