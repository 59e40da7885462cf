"""Stable-Baselines3 adapter: the native batch as an SB3 ``VecEnv``.

SB3 does not accept a Gymnasium ``VectorEnv``; :class:`UVMSVecEnv` wraps the native batch
in SAME_STEP autoreset mode, so the observation returned for a finished environment is
the first one of its next episode and the last one is in
``infos[i]["terminal_observation"]``; ``infos[i]["TimeLimit.truncated"]`` tells a time-out
from a termination, and the ``info_keys`` of an ending environment are those of its last
step (``is_success`` among them, as SB3's ``EvalCallback`` expects). It works under
``VecMonitor`` and ``VecNormalize``::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from uvms_gym.sb3 import UVMSVecEnv

    env = VecMonitor(UVMSVecEnv(num_envs=64))
    PPO("MlpPolicy", env).learn(100_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from uvms_gym._core import Model
from uvms_gym.vector_env import UVMSVectorEnv


class UVMSVecEnv(VecEnv):
    """N native UVMS environments for SB3.

    Args:
        num_envs: batch size.
        model: preset name, TOML path or Model (default: the paper's planar system).
        num_threads: native worker threads (0 = all cores).
        info_keys: names from ``INFO_FIELDS`` (e.g. ``"tip_error"``, ``"energy"``) to copy
            into every per-environment info dict (none by default: building N dicts per
            step is the adapter's main cost).
        render_mode: ``None`` or ``"rgb_array"``.
        **task: task settings, as for ``gym.make("UVMS-v0", ...)``.
    """

    def __init__(
        self,
        num_envs: int = 8,
        model: str | Model = "paper-planar",
        num_threads: int = 0,
        info_keys: Sequence[str] = (),
        render_mode: str | None = None,
        **task: Any,
    ):
        self.venv = UVMSVectorEnv(
            num_envs,
            model,
            num_threads,
            autoreset_mode=AutoresetMode.SAME_STEP,
            render_mode=render_mode,
            copy=False,
            **task,
        )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        unknown = [k for k in info_keys if k not in self.venv.info_fields]
        if unknown:
            raise ValueError(
                f"info_keys: unknown {unknown}; expected any of {self.venv.info_fields}"
            )
        self.info_keys = list(info_keys)
        self.render_mode = render_mode
        super().__init__(
            num_envs, self.venv.single_observation_space, self.venv.single_action_space
        )
        self.metadata = self.venv.metadata
        self._actions: np.ndarray | None = None

    def reset(self):
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, _ = self.venv.reset(seed=seeds)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        return obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(tr and not te)}
            for te, tr in zip(terminated, truncated, strict=True)
        ]
        for key in self.info_keys:
            for i, value in enumerate(info[key]):
                infos[i][key] = value
        if dones.any():
            final = info["final_obs"]
            final_info = info["final_info"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = final[i]
                # The ending step's values, not those of the next episode's first one.
                for key in self.info_keys:
                    infos[i][key] = final_info[key][i]
        return obs.copy(), reward.astype(np.float32), dones.copy(), infos

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return list(self.venv.render())

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        idx = self._indices(indices)
        if len(idx) != self.num_envs:
            raise ValueError("set_attr: the native batch shares attributes; set all indices")
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
