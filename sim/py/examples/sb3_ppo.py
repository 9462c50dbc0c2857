#!/usr/bin/env python3
"""A few PPO iterations of Stable-Baselines3 on the cabin, from our demonstrations.

    lsdppo demos --task hatch --episodes 50 --seed 0 --out data/hatch.demos
    lsdppo export-npz --demos data/hatch.demos --out data/hatch-npz
    python sim/py/examples/sb3_ppo.py --task hatch --npz data/hatch-npz --bc-epochs 20 \
        --timesteps 4096 --seed 0

The policy sees what DPPO's data loader sees: observations scaled to [-1, 1] with the
dataset's `normalization.npz` (2·(x − min)/(max − min + 1e-6) − 1), and it acts in the
dataset's normalised action space (mapped back before the cabin clips to [-1, 1]). Its
Gaussian mean is first fitted to `train.npz` (behaviour cloning of the first action of
each state, `--bc-epochs`), then PPO fine-tunes it on a vector of cabins. A lab runs the
same script on its GPU machines (`--device cuda`) and brings the weights back to the
flight core through safetensors and `lsdppo import` (docs/EMBEDDING.md).
"""

import argparse
import os

import gymnasium as gym
import numpy as np

import lsdppo_sim


class Normalised(gym.Wrapper):
    """Observations and actions in the dataset's [-1, 1] scaling."""

    def __init__(self, env, norm):
        super().__init__(env)
        self.lo, self.hi = norm["obs_min"].astype(np.float32), norm["obs_max"].astype(np.float32)
        self.alo, self.ahi = (norm["action_min"].astype(np.float32),
                              norm["action_max"].astype(np.float32))
        if self.lo.shape != env.observation_space.shape:
            raise ValueError(f"normalization.npz has {self.lo.shape[0]} observation entries; "
                             f"task {env.unwrapped.task} has {env.observation_space.shape[0]}")
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, self.lo.shape, np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, self.alo.shape, np.float32)

    def _obs(self, o):
        return (2 * (o - self.lo) / (self.hi - self.lo + 1e-6) - 1).astype(np.float32)

    def reset(self, **kw):
        o, info = self.env.reset(**kw)
        return self._obs(o), info

    def step(self, a):
        a = (np.asarray(a, np.float32) + 1) / 2 * (self.ahi - self.alo + 1e-6) + self.alo
        o, r, term, trunc, info = self.env.step(np.clip(a, -1, 1))
        return self._obs(o), r, term, trunc, info


def behaviour_clone(model, states, actions, epochs, seed, batch=256):
    """Fits the policy's Gaussian mean to (state, action) pairs by MSE; returns the losses."""
    import torch

    pol = model.policy
    opt = torch.optim.Adam(pol.parameters(), lr=1e-3)
    s = torch.as_tensor(states, dtype=torch.float32, device=pol.device)
    a = torch.as_tensor(actions, dtype=torch.float32, device=pol.device)
    g = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        order = torch.randperm(len(s), generator=g)
        total = 0.0
        for i in range(0, len(s), batch):
            idx = order[i:i + batch].to(pol.device)
            mean = pol.get_distribution(s[idx]).distribution.mean
            loss = ((mean - a[idx]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / len(s))
    return losses


def run(task, npz_dir, bc_epochs, timesteps, seed, envs=4, device="cpu", n_steps=128,
        eval_episodes=10):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.manual_seed(seed)
    norm = np.load(os.path.join(npz_dir, "normalization.npz"))
    train = np.load(os.path.join(npz_dir, "train.npz"))
    # DPPO's layout: one row per step, states and actions already normalised.
    states, actions = train["states"], train["actions"]
    venv = DummyVecEnv([
        (lambda i=i: Monitor(Normalised(
            lsdppo_sim.make(task, seed=lsdppo_sim.derive_seed(seed, i)), norm)))
        for i in range(envs)
    ])
    venv.seed(seed)
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=64, n_epochs=2, seed=seed,
                device=device, verbose=0)
    bc = behaviour_clone(model, states, actions, bc_epochs, seed) if bc_epochs else []
    before = successes(model, task, norm, seed, eval_episodes)
    model.learn(total_timesteps=timesteps)
    after = successes(model, task, norm, seed, eval_episodes)
    return model, bc, (before, after)


def successes(model, task, norm, seed, episodes):
    """Episodes (seeds the training never reset with) in which the task succeeded at some
    step, acting with the policy's mean."""
    if episodes == 0:
        return None
    env = Normalised(lsdppo_sim.make(task), norm)
    won = 0
    for k in range(episodes):
        o, _ = env.reset(seed=lsdppo_sim.derive_seed(seed ^ 0xE7A1, k))
        done, hit = False, False
        while not done:
            a, _ = model.predict(o, deterministic=True)
            o, _, term, trunc, info = env.step(a)
            hit |= info["success"]
            done = term or trunc
        won += hit
    return won


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", required=True, choices=lsdppo_sim.TASKS)
    p.add_argument("--npz", required=True, help="folder written by `lsdppo export-npz`")
    p.add_argument("--bc-epochs", type=int, default=20)
    p.add_argument("--timesteps", type=int, default=4096)
    p.add_argument("--envs", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--eval-episodes", type=int, default=10)
    a = p.parse_args(argv)
    model, bc, (before, after) = run(a.task, a.npz, a.bc_epochs, a.timesteps, a.seed, a.envs,
                                     a.device, eval_episodes=a.eval_episodes)
    if bc:
        print(f"behaviour cloning: MSE {bc[0]:.4f} -> {bc[-1]:.4f} over {len(bc)} epochs")
    ep = [e["r"] for e in model.ep_info_buffer] if model.ep_info_buffer else []
    print(f"PPO: {model.num_timesteps} env steps; mean episode return "
          f"{np.mean(ep) if ep else float('nan'):.2f} over the last {len(ep)} episodes")
    if before is not None:
        print(f"success (mean action, {a.eval_episodes} unseen episodes): "
              f"{before} after behaviour cloning, {after} after PPO")


if __name__ == "__main__":
    main()
