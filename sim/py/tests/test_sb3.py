"""Smoke test of the Stable-Baselines3 recipe (examples/sb3_ppo.py): behaviour cloning on
an npz in DPPO's layout, then PPO steps on the cabin. SKIPPED where stable_baselines3 or
torch is not installed (.ci/run does not install them)."""

import importlib.util
import os
import sys
import tempfile
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "examples"))

import lsdppo_sim  # noqa: E402

MISSING = [m for m in ("torch", "stable_baselines3") if importlib.util.find_spec(m) is None]


@unittest.skipIf(MISSING, f"SKIPPED: {', '.join(MISSING)} not installed")
class Sb3Recipe(unittest.TestCase):
    def test_behaviour_cloning_then_ppo_runs_on_the_cabin(self):
        import sb3_ppo

        # An npz in export-npz's layout: observations of real cabin states, actions a
        # fixed function of them, both scaled to [-1, 1].
        first, steps = lsdppo_sim.reference_rollout(
            "hatch", 3, np.random.default_rng(0).uniform(-1, 1, (80, 7)).tolist())
        obs = np.array([first] + [s[0] for s in steps], dtype=np.float32)
        lo, hi = obs.min(0) - 0.1, obs.max(0) + 0.1
        states = 2 * (obs - lo) / (hi - lo + 1e-6) - 1
        actions = np.tanh(states[:, :7] * 1.5).astype(np.float32)
        with tempfile.TemporaryDirectory() as d:
            np.savez(os.path.join(d, "normalization.npz"), obs_min=lo, obs_max=hi,
                     action_min=-np.ones(7, np.float32), action_max=np.ones(7, np.float32))
            np.savez(os.path.join(d, "train.npz"), states=states, actions=actions)
            model, bc, _ = sb3_ppo.run("hatch", d, bc_epochs=30, timesteps=128, seed=0,
                                       envs=2, n_steps=64, eval_episodes=0)
        self.assertLess(bc[-1], 0.5 * bc[0], f"behaviour cloning learns: {bc}")
        self.assertGreaterEqual(model.num_timesteps, 128)


if __name__ == "__main__":
    unittest.main()
