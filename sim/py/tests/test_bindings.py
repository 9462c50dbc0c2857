"""Tests of the Gymnasium bindings (run by .ci/run: `python -m unittest discover sim/py/tests`).

The reference for "the same bits" is `reference_rollout`: a plain `sim::Env` stepped in a
Rust loop, with no Python wrapper in between.
"""

import unittest

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import lsdppo_sim


def bits(a):
    return np.asarray(a, dtype=np.float32).view(np.uint32)


def actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 7)).astype(np.float32)


class SingleEnv(unittest.TestCase):
    def test_every_task_passes_gymnasium_check_env(self):
        for task in lsdppo_sim.TASKS:
            with self.subTest(task=task):
                env = lsdppo_sim.make(task, seed=1)
                check_env(env, skip_render_check=True)
                self.assertEqual(env.action_space.shape, (7,))
                self.assertEqual(env.observation_space.dtype, np.float32)

    def test_steps_are_bit_identical_to_the_rust_env(self):
        acts = actions(40)
        for task in ("cap", "drawer"):
            with self.subTest(task=task):
                first, ref = lsdppo_sim.reference_rollout(task, 7, acts.tolist())
                env = lsdppo_sim.make(task)
                obs, info = env.reset(seed=7)
                self.assertEqual(info["episode_seed"], 7)
                np.testing.assert_array_equal(bits(obs), bits(first))
                moved = False
                for a, (r_obs, r_rew, r_suc, r_term, r_trunc) in zip(acts, ref):
                    obs, rew, term, trunc, info = env.step(a)
                    np.testing.assert_array_equal(bits(obs), bits(r_obs))
                    self.assertEqual(np.float32(rew).view(np.uint32), np.float32(r_rew).view(np.uint32))
                    self.assertEqual((info["success"], term, trunc), (r_suc, r_term, r_trunc))
                    self.assertTrue(0.0 <= rew <= 1.0)
                    moved |= not np.array_equal(obs, first)
                self.assertTrue(moved, "the actions moved the arm")

    def test_unseeded_resets_follow_derive_seed(self):
        env = lsdppo_sim.make("stow", seed=11)
        o0, i0 = env.reset()  # the first unseeded reset uses make's seed
        self.assertEqual(i0["episode_seed"], 11)
        o1, i1 = env.reset()
        self.assertEqual(i1["episode_seed"], lsdppo_sim.derive_seed(11, 1))
        first, _ = lsdppo_sim.reference_rollout("stow", lsdppo_sim.derive_seed(11, 1), [])
        np.testing.assert_array_equal(bits(o1), bits(first))
        self.assertFalse(np.array_equal(o0, o1), "another episode")
        o2, _ = env.reset(seed=11)
        np.testing.assert_array_equal(bits(o2), bits(o0))

    def test_episode_ends(self):
        env = lsdppo_sim.make("hatch", max_episode_steps=5)
        env.reset(seed=0)
        ends = [env.step(np.zeros(7, dtype=np.float32))[3] for _ in range(5)]
        self.assertEqual(ends, [False] * 4 + [True])

    def test_bad_input_raises_clear_errors(self):
        with self.assertRaisesRegex(ValueError, "teleport"):
            lsdppo_sim.make("teleport")
        with self.assertRaisesRegex(ValueError, "max_episode_steps"):
            lsdppo_sim.make("cap", max_episode_steps=0)
        env = lsdppo_sim.make("cap")
        with self.assertRaises(ValueError):
            env.step(np.zeros(7, dtype=np.float32))  # before reset
        env.reset(seed=0)
        bad = np.zeros(7, dtype=np.float32)
        bad[3] = np.nan
        with self.assertRaisesRegex(ValueError, "3"):
            env.step(bad)
        with self.assertRaisesRegex(ValueError, "7 entries"):
            env.step(np.zeros(6, dtype=np.float32))
        with self.assertRaises(ValueError):
            env.reset(seed=-1)

    def test_registered_ids(self):
        env = gym.make("lsdppo/panel-v0")
        obs, _ = env.reset(seed=2)
        first, _ = lsdppo_sim.reference_rollout("panel", 2, [])
        np.testing.assert_array_equal(bits(obs), bits(first))


class VectorEnv(unittest.TestCase):
    def test_cabins_match_single_envs_with_their_seeds_through_an_autoreset(self):
        n, steps, limit, base = 3, 14, 10, 5
        acts = actions(n * steps, seed=3).reshape(steps, n, 7)
        venv = lsdppo_sim.make_vec("cap", num_envs=n, seed=base, threads=2, max_episode_steps=limit)
        obs, info = venv.reset()
        self.assertEqual(info["base_seed"], base)
        self.assertEqual(obs.shape, (n, venv.single_observation_space.shape[0]))
        refs = [lsdppo_sim.reference_rollout("cap", lsdppo_sim.episode_seed(base, i, 0),
                                             acts[:, i].tolist(), max_episode_steps=limit)
                for i in range(n)]
        nexts = [lsdppo_sim.reference_rollout("cap", lsdppo_sim.episode_seed(base, i, 1),
                                              acts[limit:, i].tolist(), max_episode_steps=limit)
                 for i in range(n)]
        for i in range(n):
            np.testing.assert_array_equal(bits(obs[i]), bits(refs[i][0]))
        for t in range(steps):
            obs, rew, term, trunc, infos = venv.step(acts[t])
            for i in range(n):
                if t < limit:
                    r_obs, r_rew, *_ = refs[i][1][t]
                    self.assertEqual(bool(trunc[i]), t == limit - 1)
                    if t == limit - 1:  # ended: the final obs is the old episode's
                        self.assertTrue(infos["_final_obs"][i])
                        np.testing.assert_array_equal(bits(infos["final_obs"][i]), bits(r_obs))
                        np.testing.assert_array_equal(bits(obs[i]), bits(nexts[i][0]))
                    else:
                        self.assertFalse(infos["_final_obs"][i])
                        np.testing.assert_array_equal(bits(obs[i]), bits(r_obs))
                else:
                    r_obs, r_rew, *_ = nexts[i][1][t - limit]
                    np.testing.assert_array_equal(bits(obs[i]), bits(r_obs))
                self.assertEqual(np.float32(rew[i]).view(np.uint32), np.float32(r_rew).view(np.uint32))

    def test_thread_count_does_not_change_bits(self):
        acts = actions(8 * 20, seed=4).reshape(20, 8, 7)
        runs = []
        for threads in (1, 2):
            venv = lsdppo_sim.make_vec("drawer", num_envs=8, seed=9, threads=threads)
            o, _ = venv.reset()
            out = [bits(o)]
            for a in acts:
                out.append(bits(venv.step(a)[0]))
            runs.append(np.stack(out))
        np.testing.assert_array_equal(runs[0], runs[1])

    def test_bad_batches_raise(self):
        venv = lsdppo_sim.make_vec("hatch", num_envs=2)
        venv.reset(seed=0)
        with self.assertRaisesRegex(ValueError, r"\(2, 7\)"):
            venv.step(np.zeros((3, 7), dtype=np.float32))
        with self.assertRaisesRegex(ValueError, "num_envs"):
            lsdppo_sim.make_vec("hatch", num_envs=0)
        with self.assertRaisesRegex(ValueError, "one batch seed"):
            venv.reset(seed=[1, 2])


if __name__ == "__main__":
    unittest.main()
