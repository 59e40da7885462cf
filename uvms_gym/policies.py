"""The paper's controller as a policy, computed natively for every environment.

``SMCPolicy(env).predict(obs)`` has Stable-Baselines3's signature, so it drops into any
evaluation loop written for an SB3 model:

* with ``action_mode="residual"`` or ``"nullspace"`` the paper's controller (SMC +
  redundancy resolution with the proposed index, at ``controller_dt`` = 2 ms inside each
  control step) already drives the vehicle: the policy returns zero actions, i.e. the
  paper's controller alone;
* with ``action_mode="torque"`` (make the env with ``controller=True``) it returns the
  controller's thrusts and torques as actions, computed natively at the control period and
  held for it. At 20 ms the controller must run with gains scaled down for stability
  (``SmcTuning::for_control_period``), so it tracks far worse than in the residual mode.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uvms_gym import _core


def find_batch(env: Any) -> _core.Batch:
    """The native batch behind an env, a vector env, the SB3 adapter or their wrappers."""
    seen = 0
    while seen < 32:
        batch = getattr(env, "batch", None)
        if isinstance(batch, _core.Batch):
            return batch
        inner = getattr(env, "unwrapped", None)
        if inner is not None and inner is not env:
            env = inner
        elif hasattr(env, "venv"):
            env = env.venv
        else:
            break
        seen += 1
    raise TypeError("env: expected a uvms-gym environment (or a wrapper of one)")


class SMCPolicy:
    """The paper's sliding-mode controller with redundancy resolution as a policy."""

    def __init__(self, env: Any):
        self.batch = find_batch(env)
        self.mode = self.batch.action_mode
        self._out = np.zeros((self.batch.num_envs, self.batch.action_dim), np.float32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions for the batch's current states (``observation`` only sets the shape:
        the controller reads the native state, including its reference)."""
        if self.mode == "torque":
            self.batch.controller_actions(self._out)
        else:
            self._out.fill(0.0)
        obs = np.asarray(observation)
        actions = self._out[0].copy() if obs.ndim == 1 else self._out.copy()
        return actions, state
