"""Run inside a clean venv holding only the built wheel (and its dependencies), with no
Rust toolchain on PATH: the install works on its own (make test-wheel)."""

import shutil

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import uvms_gym
from uvms_gym import policies

assert shutil.which("cargo") is None and shutil.which("rustc") is None, "Rust on PATH"
assert "site-packages" in uvms_gym.__file__, f"not the installed wheel: {uvms_gym.__file__}"
check_env(gym.make("UVMS-v0").unwrapped)
assert {"ppo-torque", "ppo-residual", "ppo-nullspace"} <= set(policies.SHIPPED)
policy = policies.load("ppo-nullspace")
env = gym.make_vec("UVMS-v0", num_envs=4, **policy.env_kwargs)
obs, _ = env.reset(seed=0)
for _ in range(10):
    action, _ = policy.predict(obs)
    obs, reward, *_ = env.step(action)
assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
print(f"wheel ok: {uvms_gym.__file__}, presets {uvms_gym.PRESETS}, shipped {policies.SHIPPED}")
