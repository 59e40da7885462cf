"""Gymnasium registration: ``import uvms_gym`` makes ``gym.make("UVMS-v0")`` and
``gym.make_vec("UVMS-v0", num_envs=N)`` (native batch by default) available."""

from __future__ import annotations

import gymnasium as gym

ENVS = {
    "UVMS-v0": {"model": "paper-planar"},
    "UVMS6DOF-v0": {"model": "paper-6dof"},
}


def register_envs() -> None:
    for env_id, kwargs in ENVS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="uvms_gym.env:UVMSEnv",
            vector_entry_point="uvms_gym.vector_env:UVMSVectorEnv",
            kwargs=dict(kwargs),
        )
