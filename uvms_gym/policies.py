"""Policies for ``UVMS-v0``: the paper's controller and its hand-designed variants as native
baselines, and learned policies (shipped ones and those of ``uvms-gym train`` runs).

Every policy has Stable-Baselines3's ``predict(observation, state=None, episode_start=None,
deterministic=True)`` signature and an ``env_kwargs`` dict: the ``gym.make_vec`` keyword
arguments of the environment it acts in (its action mode and, for the baselines, the
controller's settings)::

    import gymnasium as gym
    from uvms_gym import policies

    policy = policies.load("ppo-nullspace")          # one of policies.SHIPPED
    env = gym.make_vec("UVMS-v0", num_envs=64, **policy.env_kwargs)
    obs, _ = env.reset(seed=0)
    action, _ = policy.predict(obs)

* :class:`SMCPolicy` is the paper's controller as a policy: zero actions in the
  ``residual`` and ``nullspace`` modes (the controller already drives the vehicle natively
  at 2 ms), its own thrusts and torques in ``torque`` mode (``controller=True``).
* :data:`BASELINES` names the native hand-designed controllers ``compare`` runs: the
  paper's (``smc``, the proposed index), its horizontal-J_p1 variant, Han's index, inverse
  kinematics only, and the torque-mode SMC. ``baseline(name).bind(env)`` gives the
  predictor for an environment made with its ``env_kwargs``.
* :class:`MLPPolicy` is a learned policy exported to numpy (``policy.npz`` + ``policy.json``):
  the deterministic action of an SB3 MLP policy (PPO, A2C, SAC, TD3) with the training
  run's ``VecNormalize`` observation statistics applied, so no PyTorch or SB3 is needed to
  act. :func:`export` writes one from a trained model; :func:`load` reads a shipped name
  or a run directory.
"""

from __future__ import annotations

import json
import numbers
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uvms_gym import _core

#: Folder of the shipped policies (inside the package).
SHIPPED_DIR = Path(__file__).parent / "shipped"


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


@dataclass(frozen=True)
class Baseline:
    """A native hand-designed controller: ``env_kwargs`` select it in the environment,
    ``bind(env)`` gives its predictor there."""

    name: str
    label: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def bind(self, env: Any) -> SMCPolicy:
        return SMCPolicy(env)


#: The native baselines: the paper's controller (SMC + redundancy resolution with the
#: proposed index, residual mode with zero action) and its variants, tracked by the same
#: SMC at 2 ms; ``smc-torque`` is the SMC held for each 20 ms torque-mode step.
BASELINES: dict[str, Baseline] = {
    b.name: b
    for b in [
        Baseline(
            "smc",
            "paper's controller (proposed index, Eq. 23)",
            {"action_mode": "residual", "controller_index": "proposed"},
        ),
        Baseline(
            "smc-horizontal",
            "proposed index, horizontal J_p1",
            {"action_mode": "residual", "controller_index": "proposed_h"},
        ),
        Baseline(
            "smc-han",
            "Han's index (Eq. 20)",
            {"action_mode": "residual", "controller_index": "han"},
        ),
        Baseline(
            "smc-ik",
            "inverse kinematics only",
            {"action_mode": "residual", "controller_index": "ik"},
        ),
        Baseline(
            "smc-torque",
            "the SMC held for each 20 ms step (torque mode)",
            {"action_mode": "torque", "controller": True},
        ),
    ]
}


def baseline(name: str) -> Baseline:
    try:
        return BASELINES[name]
    except KeyError:
        raise ValueError(
            f"baseline: unknown name {name!r}; expected one of {sorted(BASELINES)}"
        ) from None


_ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "identity": lambda x: x,
}


class MLPPolicy:
    """A learned policy exported to numpy: observation normalisation, an MLP, and the
    deterministic action of its SB3 policy. Build it with :func:`load` or
    :meth:`from_files`.

    Attributes:
        name: the policy's name (a shipped name or the run directory's).
        folder: where it was read from.
        env_kwargs: the ``gym.make_vec`` keyword arguments it was trained for.
        metadata: everything ``policy.json`` holds (algorithm, training command, seeds,
            steps, wall-clock, versions, evaluation results).
    """

    def __init__(
        self,
        arrays: dict[str, np.ndarray],
        metadata: dict[str, Any],
        name: str,
        folder: Path | None = None,
    ):
        self.name = name
        self.folder = folder
        self.metadata = metadata
        self.env_id: str = metadata.get("env_id", "UVMS-v0")
        self.env_kwargs: dict[str, Any] = dict(metadata.get("env_kwargs", {}))
        self._layers = []
        k = 0
        activations = metadata["activations"]
        while f"w{k}" in arrays:
            self._layers.append(
                (arrays[f"w{k}"].astype(np.float64), arrays[f"b{k}"].astype(np.float64))
            )
            k += 1
        if len(activations) != len(self._layers):
            raise ValueError(
                f"policy {name}: {len(self._layers)} layers but {len(activations)} activations"
            )
        self._acts = [_ACTIVATIONS[a] for a in activations]
        self._norm = bool(metadata.get("normalize_obs", False))
        if self._norm:
            self._mean = arrays["obs_mean"].astype(np.float64)
            self._std = np.sqrt(arrays["obs_var"].astype(np.float64) + metadata["obs_epsilon"])
            self._clip = float(metadata["clip_obs"])
        self.obs_dim = self._layers[0][0].shape[1]
        self.action_dim = self._layers[-1][0].shape[0]

    @classmethod
    def from_files(cls, folder: str | Path, name: str | None = None) -> MLPPolicy:
        """Read ``policy.npz`` and ``policy.json`` from ``folder``."""
        folder = Path(folder)
        npz, meta = folder / "policy.npz", folder / "policy.json"
        for f in (npz, meta):
            if not f.is_file():
                raise FileNotFoundError(f"policy: {f} does not exist")
        with np.load(npz) as data:
            arrays = {k: data[k] for k in data.files}
        metadata = json.loads(meta.read_text())
        return cls(arrays, metadata, name or folder.name, folder)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, np.float64)
        if self._norm:
            x = np.clip((x - self._mean) / self._std, -self._clip, self._clip)
        return x

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """Actions (float32, in [-1, 1]) for raw observations of shape (obs_dim,) or
        (N, obs_dim). Always deterministic (the exported policy has no noise)."""
        obs = np.asarray(observation)
        if obs.shape[-1] != self.obs_dim or obs.ndim not in (1, 2):
            raise ValueError(
                f"observation: expected shape ({self.obs_dim},) or (N, {self.obs_dim}), "
                f"got {obs.shape}"
            )
        x = self.normalize(obs)
        for (w, b), act in zip(self._layers, self._acts, strict=True):
            x = act(x @ w.T + b)
        return np.clip(x, -1.0, 1.0).astype(np.float32), state

    def bind(self, env: Any) -> MLPPolicy:
        return self


#: The shield's default settings (:class:`JointLimitShield`). Start, gain and horizon were
#: chosen on validation seeds that ``compare`` does not use; the veto was added for its
#: property after a test episode showed a policy out-pushing the push, and checked on the
#: validation seeds (docs/rl.md, "A joint-limit shield", "All three seeds in the shield").
SHIELD_DEFAULTS = {"start": 0.9, "gain": 0.5, "horizon": 0.1, "veto": 1.0}

#: The suffix of a policy name that wraps it in the default shield (``ppo-torque+shield``).
SHIELD_SUFFIX = "+shield"


class JointLimitShield:
    """A fixed joint-limit safety layer over a ``torque``-mode policy: a hand-designed rule
    between the policy and the actuators, not learned. It reads each joint's angle q and
    rate q̇ from the observation. In the normalised coordinate
    p = (2q - (upper + lower)) / (upper - lower), in [-1, 1] over the joint's range, where p
    or its prediction p̂ (of ``q + horizon * q̇``) is beyond ``±start`` (the outer
    ``1 - start`` of the half-range at each end), it adds to that joint's action (its torque
    as a fraction of ``max_torque``) a push away from the limit they near, growing linearly
    from 0 at ``start`` to ``gain`` at the limit (and beyond it, before clipping to
    [-1, 1]):
    push = gain * (max(0, -min(p, p̂) - start) - max(0, max(p, p̂) - start)) / (1 - start).
    (Where p and p̂ lie near opposite limits, a joint crossing its range within
    ``horizon``, both terms count: the one of the limit it is heading for may win.)
    With ``veto`` > 0 it also takes away part of the policy's own action toward that
    limit, a share growing linearly from 0 at ``start`` to ``veto`` at the limit:
    a → a (1 - veto * min(1, depth)), depth = max(0, max(p, p̂) - start) / (1 - start) for
    a > 0 (the lower limit's for a < 0). With ``veto`` = 1, a joint at its limit gets the
    push alone, however hard the policy drives it there. Thrusters are untouched.

    Args:
        policy: the wrapped policy (``predict``; ``bind`` if it has one), acting in
            ``torque`` mode.
        start: where the push begins, as a fraction of the half-range, in [0, 1).
        gain: the push at the limit, as a fraction of the joint's ``max_torque``, in
            [0, 1000].
        horizon: the look-ahead of the prediction, s, in [0, 10].
        veto: the share of the policy's action toward a limit removed at that limit, in
            [0, 1] (0: the push alone).

    ``env_kwargs``, ``metadata`` (with a ``shield`` entry) and ``folder`` are the wrapped
    policy's. Without ``bind``, ``predict`` takes the joint limits and the observation
    layout of an environment made with ``env_kwargs`` (its ``model``, else
    ``paper-planar``); ``bind(env)`` reads them from ``env``.
    """

    def __init__(
        self,
        policy: Any,
        start: float = SHIELD_DEFAULTS["start"],
        gain: float = SHIELD_DEFAULTS["gain"],
        horizon: float = SHIELD_DEFAULTS["horizon"],
        veto: float = SHIELD_DEFAULTS["veto"],
    ):
        for key, value, ok, form in (
            ("start", start, lambda x: 0.0 <= x < 1.0, "in [0, 1)"),
            ("gain", gain, lambda x: 0.0 <= x <= 1e3, "in [0, 1000]"),
            ("horizon", horizon, lambda x: 0.0 <= x <= 10.0, "in [0, 10] s"),
            ("veto", veto, lambda x: 0.0 <= x <= 1.0, "in [0, 1]"),
        ):
            real = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
            if not real or not np.isfinite(value) or not ok(value):
                raise ValueError(f"shield {key}: expected a number {form}, got {value!r}")
        self.policy = policy
        self.start, self.gain, self.horizon = float(start), float(gain), float(horizon)
        self.veto = float(veto)
        self.name = f"{getattr(policy, 'name', 'policy')}{SHIELD_SUFFIX}"
        self.env_kwargs: dict[str, Any] = dict(getattr(policy, "env_kwargs", {}))
        if self.env_kwargs.get("action_mode", "torque") != "torque":
            raise ValueError(
                f"shield: the policy acts in {self.env_kwargs['action_mode']!r} mode; "
                "expected 'torque'"
            )
        self.metadata: dict[str, Any] = {
            **getattr(policy, "metadata", {}),
            "shield": {
                "start": self.start,
                "gain": self.gain,
                "horizon": self.horizon,
                "veto": self.veto,
            },
        }
        self.folder = getattr(policy, "folder", None)
        self._predictor = policy
        self._layout: tuple[int, slice, slice, np.ndarray, np.ndarray] | None = None

    def bind(self, env: Any) -> JointLimitShield:
        """The shield for ``env`` (a torque-mode uvms-gym environment or a wrapper)."""
        batch = find_batch(env)
        if batch.action_mode != "torque":
            raise ValueError(f"env: a shield acts in 'torque' mode, not {batch.action_mode!r}")
        bound = JointLimitShield(self.policy, self.start, self.gain, self.horizon, self.veto)
        bound._predictor = self.policy.bind(env) if hasattr(self.policy, "bind") else self.policy
        bound._layout = self._layout_of(batch)
        return bound

    @staticmethod
    def _layout_of(batch: _core.Batch) -> tuple[int, slice, slice, np.ndarray, np.ndarray]:
        where = {name: (start, length) for name, start, length in batch.obs_layout}
        (qs, n), (vs, _) = where["q"], where["qdot"]
        limits = np.asarray(batch.model.joint_limits, np.float64)
        mid = 0.5 * (limits[:, 0] + limits[:, 1])
        half = 0.5 * (limits[:, 1] - limits[:, 0])
        return batch.obs_dim, slice(qs, qs + n), slice(vs, vs + n), mid, half

    def push(self, observation: np.ndarray) -> np.ndarray:
        """The shield's addition to the joint actions, (N, njoints) or (njoints,)."""
        return self._push(*self._past_start(observation))

    def _push(self, low: np.ndarray, high: np.ndarray) -> np.ndarray:
        """The push from `_past_start`'s distances."""
        return self.gain * (low - high) / (1.0 - self.start)

    def _past_start(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """How far p or p̂ lies past ``start`` toward the lower and the upper limit (0
        inside, ``1 - start`` at the limit)."""
        if self._layout is None:
            from uvms_gym.vector_env import UVMSVectorEnv

            env = UVMSVectorEnv(1, **self.env_kwargs)
            self._layout = self._layout_of(env.batch)
            env.close()
        dim, qs, vs, mid, half = self._layout
        obs = np.asarray(observation, np.float64)
        if obs.ndim not in (1, 2) or obs.shape[-1] != dim:
            raise ValueError(f"observation: expected shape ({dim},) or (N, {dim}), got {obs.shape}")
        q, qd = obs[..., qs], obs[..., vs]
        p = (q - mid) / half
        ahead = (q + self.horizon * qd - mid) / half
        high = np.maximum(0.0, np.maximum(p, ahead) - self.start)
        low = np.maximum(0.0, -np.minimum(p, ahead) - self.start)
        return low, high

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The wrapped policy's actions, their share toward a near limit taken away
        (``veto``) and the push added to the joint actions (the last
        njoints entries) and clipped to [-1, 1] (float32)."""
        actions, state = self._predictor.predict(observation, state, episode_start, deterministic)
        low, high = self._past_start(observation)
        out = np.array(actions, np.float32, copy=True)
        n = low.shape[-1]
        joint = out[..., -n:].astype(np.float64)
        if self.veto > 0.0:
            depth = np.where(joint > 0.0, high, low) / (1.0 - self.start)
            joint = joint * (1.0 - self.veto * np.minimum(depth, 1.0))
        out[..., -n:] = np.clip(joint + self._push(low, high), -1.0, 1.0)
        return out, state


def _sequential_ops(module: Any) -> list[tuple[str, Any]]:
    """The (kind, layer) list of a torch ``nn.Sequential`` of Linear and activation layers."""
    import torch.nn as nn

    ops: list[tuple[str, Any]] = []
    for layer in module.modules() if isinstance(module, nn.Sequential) else [module]:
        if isinstance(layer, nn.Sequential):
            continue
        if isinstance(layer, nn.Linear):
            ops.append(("linear", layer))
        elif isinstance(layer, nn.Tanh):
            ops.append(("tanh", None))
        elif isinstance(layer, nn.ReLU):
            ops.append(("relu", None))
        elif isinstance(layer, nn.Identity | nn.Flatten):
            continue
        else:
            raise TypeError(f"export: unsupported layer {type(layer).__name__}")
    return ops


def _actor_ops(model: Any) -> list[tuple[str, Any]]:
    """The deterministic actor of an SB3 model as Linear/activation ops."""
    from stable_baselines3 import SAC, TD3

    policy = model.policy
    if isinstance(model, SAC):
        # a = tanh(μ(latent_π)): SB3 squashes and the action space is [-1, 1].
        ops = _sequential_ops(policy.actor.latent_pi) + [("linear", policy.actor.mu)]
        return ops + [("tanh", None)]
    if isinstance(model, TD3):
        return _sequential_ops(policy.actor.mu)
    # PPO / A2C: the mean of the Gaussian, clipped to the action space by predict().
    return _sequential_ops(policy.mlp_extractor.policy_net) + [("linear", policy.action_net)]


def export(
    model: Any,
    folder: str | Path,
    vecnormalize: Any | None = None,
    metadata: dict[str, Any] | None = None,
) -> Path:
    """Write ``policy.npz`` and ``policy.json`` for an SB3 ``model`` (PPO, A2C, SAC, TD3 with
    an MLP policy) and its ``VecNormalize`` (or ``None``) into ``folder``; ``metadata`` is
    stored too (it should hold ``env_id`` and ``env_kwargs``)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ops = _actor_ops(model)
    arrays: dict[str, np.ndarray] = {}
    activations: list[str] = []
    k = 0
    for i, (kind, layer) in enumerate(ops):
        if kind != "linear":
            continue
        arrays[f"w{k}"] = layer.weight.detach().cpu().numpy().astype(np.float32)
        arrays[f"b{k}"] = layer.bias.detach().cpu().numpy().astype(np.float32)
        nxt = ops[i + 1][0] if i + 1 < len(ops) else "identity"
        activations.append(nxt if nxt != "linear" else "identity")
        k += 1
    meta = dict(metadata or {})
    meta["algo"] = type(model).__name__.lower()
    meta["activations"] = activations
    norm = vecnormalize is not None and getattr(vecnormalize, "norm_obs", False)
    meta["normalize_obs"] = bool(norm)
    if norm:
        arrays["obs_mean"] = vecnormalize.obs_rms.mean.astype(np.float64)
        arrays["obs_var"] = vecnormalize.obs_rms.var.astype(np.float64)
        meta["obs_epsilon"] = float(vecnormalize.epsilon)
        meta["clip_obs"] = float(vecnormalize.clip_obs)
    np.savez_compressed(folder / "policy.npz", **arrays)
    (folder / "policy.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return folder


def shipped_names() -> list[str]:
    """Names of the policies shipped in the package (folders of ``SHIPPED_DIR``)."""
    if not SHIPPED_DIR.is_dir():
        return []
    return sorted(p.name for p in SHIPPED_DIR.iterdir() if (p / "policy.npz").is_file())


#: The shipped policies' names.
SHIPPED: list[str] = shipped_names()


def load(name: str | Path) -> MLPPolicy | JointLimitShield:
    """A shipped policy by name (one of :data:`SHIPPED`), or the exported policy of a
    ``uvms-gym train`` run directory (or any folder with ``policy.npz``/``policy.json``);
    either with ``+shield`` appended gives it inside the default :class:`JointLimitShield`
    (learned torque-mode policies only, not the native baselines)."""
    shielded = isinstance(name, str) and name.endswith(SHIELD_SUFFIX)
    if shielded and not (Path(name) / "policy.npz").is_file():
        inner = name[: -len(SHIELD_SUFFIX)]
        if inner.endswith(SHIELD_SUFFIX):
            raise ValueError(f"policy: {name!r} asks for two shields; expected one")
        return JointLimitShield(load(inner))
    if isinstance(name, str) and name in SHIPPED:
        return MLPPolicy.from_files(SHIPPED_DIR / name, name)
    path = Path(name)
    if (path / "policy.npz").is_file():
        return MLPPolicy.from_files(path, path.name)
    raise ValueError(
        f"policy: {str(name)!r} is neither a shipped policy ({', '.join(SHIPPED) or 'none'}) "
        "nor a folder with policy.npz and policy.json"
    )
