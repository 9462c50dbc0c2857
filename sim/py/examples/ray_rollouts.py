#!/usr/bin/env python3
"""Gather rollouts of a policy from N Ray workers, each stepping a vector env of cabins.

    python sim/py/examples/ray_rollouts.py --task cap --workers 4 --envs 8 --steps 300 \
        --seed 0 --out runs/ray-cap.npz [--address auto]

Worker i steps `make_vec(task, envs, seed=derive_seed(seed, i))` for `steps` steps with
the policy; the driver gathers every worker's arrays in worker order and writes one .npz
(obs, actions, rewards, terminated, truncated, success: shape [workers, steps, envs, …]).
What a worker returns depends only on (task, envs, steps, seed, i) and the policy, not on
where or when Ray ran it, so the file is the same on a laptop and on a cluster
(`--address auto` joins a running cluster: `ray start --head` on one machine, `ray start
--address=<head>:6379` on the others; without it Ray starts a local one).

The policy is a callable obs [envs, obs_dim] -> actions [envs, 7] built in the worker:
`zero` (hold still) and `random` (uniform in [-1, 1], seeded per worker) are built in; a
lab puts its own there (a PyTorch module on the worker's GPU, or a trained SDP through
the PyTorch reference in python/lsdppo_ref).
"""

import argparse
import sys

import numpy as np

import lsdppo_sim


def make_policy(name, seed, action_dim=7):
    if name == "zero":
        return lambda obs: np.zeros((obs.shape[0], action_dim), dtype=np.float32)
    if name == "random":
        rng = np.random.default_rng(seed)
        return lambda obs: rng.uniform(-1, 1, (obs.shape[0], action_dim)).astype(np.float32)
    raise ValueError(f"unknown policy `{name}` (zero, random)")


def rollout(task, envs, steps, seed, worker, policy, threads=1):
    """What worker `worker` gathers: the arrays of `steps` steps of `envs` cabins."""
    base = lsdppo_sim.derive_seed(seed, worker)
    venv = lsdppo_sim.make_vec(task, num_envs=envs, seed=base, threads=threads)
    act = make_policy(policy, base)
    obs, _ = venv.reset()
    out = {k: [] for k in ("obs", "actions", "rewards", "terminated", "truncated", "success")}
    for _ in range(steps):
        a = act(obs)
        out["obs"].append(obs)
        out["actions"].append(a)
        obs, r, term, trunc, info = venv.step(a)
        out["rewards"].append(r.astype(np.float32))
        out["terminated"].append(term)
        out["truncated"].append(trunc)
        out["success"].append(info["success"])
    return {k: np.stack(v) for k, v in out.items()}


def gather(task, workers, envs, steps, seed, policy, address=None):
    """Runs the workers on Ray and stacks their arrays in worker order."""
    import ray

    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    # Ship this file's functions by value: the workers need only lsdppo_sim and numpy,
    # not this script on their path.
    module = sys.modules[rollout.__module__]
    if module.__name__ != "__main__":
        ray.cloudpickle.register_pickle_by_value(module)
    remote = ray.remote(num_cpus=1)(rollout)
    parts = ray.get([remote.remote(task, envs, steps, seed, i, policy) for i in range(workers)])
    return {k: np.stack([p[k] for p in parts]) for k in parts[0]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, choices=lsdppo_sim.TASKS)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default="random", choices=("zero", "random"))
    p.add_argument("--address", default=None, help="a Ray cluster to join (`auto`)")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if min(a.workers, a.envs, a.steps) < 1 or a.seed < 0:
        p.error("--workers, --envs and --steps must be at least 1 and --seed non-negative")
    data = gather(a.task, a.workers, a.envs, a.steps, a.seed, a.policy, a.address)
    tmp = a.out + ".tmp.npz"
    np.savez(tmp, **data)
    import os

    os.replace(tmp, a.out)
    n = a.workers * a.envs * a.steps
    print(f"{a.out}: {n} env steps from {a.workers} workers, "
          f"mean reward {data['rewards'].mean():.4f}, success steps {int(data['success'].sum())}")


if __name__ == "__main__":
    sys.exit(main())
