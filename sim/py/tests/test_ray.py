"""Smoke test of the Ray recipe (examples/ray_rollouts.py) on a local Ray cluster:
SKIPPED where `ray` is not installed (.ci/run does not install it)."""

import importlib.util
import os
import sys
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "examples"))

import ray_rollouts  # noqa: E402


@unittest.skipIf(importlib.util.find_spec("ray") is None, "SKIPPED: ray is not installed")
class RayRollouts(unittest.TestCase):
    def test_workers_gather_what_the_same_rollouts_give_in_process(self):
        import ray

        try:
            got = ray_rollouts.gather("hatch", workers=2, envs=3, steps=12, seed=4, policy="random")
        finally:
            ray.shutdown()
        self.assertEqual(got["obs"].shape[:3], (2, 12, 3))
        for i in range(2):
            want = ray_rollouts.rollout("hatch", 3, 12, 4, i, "random")
            for k, v in want.items():
                np.testing.assert_array_equal(got[k][i], v, err_msg=f"worker {i} {k}")
        self.assertFalse(np.array_equal(got["obs"][0], got["obs"][1]), "workers differ")


class Recipe(unittest.TestCase):
    def test_rollout_is_seeded_and_policies_are_checked(self):
        a = ray_rollouts.rollout("cap", 2, 5, 1, 0, "random")
        b = ray_rollouts.rollout("cap", 2, 5, 1, 0, "random")
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        with self.assertRaisesRegex(ValueError, "unknown policy"):
            ray_rollouts.rollout("cap", 2, 5, 1, 0, "greedy")


if __name__ == "__main__":
    unittest.main()
