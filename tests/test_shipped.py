"""The shipped policies load, are small, record how they were made, and act
deterministically in the environment they were trained for."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym  # noqa: F401
from uvms_gym import policies


def test_the_shipped_set():
    assert {"ppo-torque", "ppo-residual", "ppo-nullspace"} <= set(policies.SHIPPED)


@pytest.mark.parametrize("name", policies.SHIPPED)
def test_shipped_policy_loads_and_acts_deterministically(name):
    folder = policies.SHIPPED_DIR / name
    assert sum(f.stat().st_size for f in folder.iterdir()) < 5e6, "well under 5 MB"
    policy = policies.load(name)
    meta = policy.metadata
    # How it was made: the command, seed, steps and wall-clock are recorded beside it.
    assert meta["commands"] and "uvms-gym train" in meta["commands"][0]["command"]
    assert isinstance(meta["seed"], int) and meta["timesteps"] > 0
    assert meta["wall_clock_seconds"] > 0
    assert (folder / "eval.csv").is_file() and (folder / "seeds.json").is_file()
    env = gym.make_vec("UVMS-v0", num_envs=4, **policy.env_kwargs)
    obs, _ = env.reset(seed=11)
    assert policy.obs_dim == env.single_observation_space.shape[0]
    assert policy.action_dim == env.single_action_space.shape[0]
    for _ in range(20):
        a1, _ = policy.predict(obs)
        a2, _ = policy.predict(obs.copy())
        np.testing.assert_array_equal(a1, a2)
        assert a1.dtype == np.float32 and np.all(np.abs(a1) <= 1.0)
        obs, _, _, _, _ = env.step(a1)
