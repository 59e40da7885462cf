"""The single ``UVMS-v0`` environment (``gym.make("UVMS-v0")``): a native batch of one,
so a single env and environment ``i`` of the vector env are the same simulation."""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np

from uvms_gym import _core
from uvms_gym._core import Model
from uvms_gym.render import EnvRendering, available_render_modes, check_render_mode
from uvms_gym.vector_env import (
    DEFAULT_FPS,
    FLAG_FIELDS,
    MAX_SEED,
    EnvState,
    PicklesWithState,
    StepBuffers,
    as_actions,
    resolve_model,
)


class UVMSEnv(PicklesWithState, gym.Env):
    """One UVMS environment; arguments as :class:`uvms_gym.vector_env.UVMSVectorEnv`."""

    metadata = {"render_modes": available_render_modes(), "render_fps": DEFAULT_FPS}

    def __init__(
        self,
        model: str | Model = "paper-planar",
        render_mode: str | None = None,
        num_threads: int = 1,
        **task: Any,
    ):
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.model = resolve_model(model)
        self._init_args = dict(
            model=self.model, render_mode=render_mode, num_threads=num_threads, **task
        )
        self._batch = _core.Batch(self.model, 1, num_threads, "next_step", **task)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata)
        self.metadata["render_fps"] = 1.0 / self._batch.control_dt
        od, na = self._batch.obs_dim, self._batch.action_dim
        self.observation_space = gym.spaces.Box(*self._batch.obs_bounds, (od,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (na,), np.float32)
        self.info_fields = list(self._batch.info_fields)
        self.obs_layout = list(self._batch.obs_layout)
        self._buf = StepBuffers(self._batch)
        self._rendering = EnvRendering(self.model)

    @property
    def batch(self) -> _core.Batch:
        return self._batch

    def get_state(self) -> EnvState:
        """The env's full state (physics, controller, RNG streams, episode, last outputs);
        ``set_state`` continues from it bit-identically. It pickles, and so does the env."""
        rng = copy.deepcopy(self._np_random)
        return EnvState(self._buf.get_state(), {"np_random": rng})

    def set_state(self, state: EnvState) -> None:
        """Restore a state from ``get_state`` of an env made with the same arguments."""
        if not isinstance(state, EnvState):
            raise TypeError(f"state: expected an EnvState from get_state(), got {state!r}")
        self._buf.set_state(state.buffers)
        self._np_random = copy.deepcopy(state.extra["np_random"])

    def _info_dict(self) -> dict[str, Any]:
        row = self._buf.info[0]
        return {
            name: (bool(row[k]) if name in FLAG_FIELDS else float(row[k]))
            for k, name in enumerate(self.info_fields)
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None and (
            not isinstance(seed, (int, np.integer))
            or isinstance(seed, bool)
            or not 0 <= seed <= MAX_SEED
        ):
            raise ValueError(f"seed: expected an integer in [0, 2**64) or None, got {seed!r}")
        if seed is not None:
            seed = int(seed)  # Gymnasium takes Python ints only
        fresh = self._np_random is None
        super().reset(seed=seed)
        if options:
            raise ValueError(f"options: unknown keys {sorted(options)}")
        if seed is None and fresh:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        self._buf.reset([None if seed is None else int(seed)])
        if self.render_mode == "human":
            self.render()
        return self._buf.obs[0].copy(), self._info_dict()

    def step(self, action: Any):
        acts = as_actions(action, self.action_space.shape).reshape(1, -1)
        self._buf.step(acts)
        if self.render_mode == "human":
            self.render()
        return (
            self._buf.obs[0].copy(),
            float(self._buf.reward[0]),
            bool(self._buf.terminated[0]),
            bool(self._buf.truncated[0]),
            self._info_dict(),
        )

    def render(self):
        frames = self._rendering.render(
            self.render_mode, self._batch, [0], self.metadata["render_fps"]
        )
        return None if frames is None else frames[0]

    def close(self):
        # An env whose __init__ raised (bad arguments) has no rendering to close.
        rendering = getattr(self, "_rendering", None)
        if rendering is not None:
            rendering.close()
