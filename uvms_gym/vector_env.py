"""The native vectorised ``UVMS-v0`` environment: a ``gymnasium.vector.VectorEnv`` whose
batch lives in Rust and is stepped in parallel by one native call per step (GIL released,
results written into preallocated numpy buffers).

Observation, action and reward are documented in ``docs/env.md``.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from uvms_gym import _core
from uvms_gym._core import Model
from uvms_gym.render import EnvRendering, available_render_modes, check_render_mode

#: Control steps per second of simulated time at the default 20 ms period.
DEFAULT_FPS = 50
#: Info fields that are flags (reported as bool arrays).
FLAG_FIELDS = ("is_success", "diverged", "speed_exceeded")
#: Largest seed: environment i of a batch is seeded with seed + i, a u64.
MAX_SEED = 2**64 - 1


def resolve_model(model: str | os.PathLike | Model) -> Model:
    """A preset name, a path to a TOML model file, or a ``Model``."""
    if isinstance(model, Model):
        return model
    if isinstance(model, os.PathLike):
        return Model.from_toml(model)
    if not isinstance(model, str):
        raise TypeError(f"model: expected a preset name, a TOML path or a Model, got {model!r}")
    if model.endswith(".toml"):
        return Model.from_toml(model)
    return Model.preset(model)


def as_actions(actions: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Validate and convert actions to a C-contiguous float32 array of ``shape``.

    Raises TypeError for non-numeric dtypes and ValueError for a wrong shape; non-finite
    values raise ValueError natively before anything changes.
    """
    arr = np.asarray(actions)
    if arr.dtype.kind not in "fiu":
        raise TypeError(f"actions: expected real numbers of shape {shape}, got dtype {arr.dtype}")
    if arr.shape != shape:
        raise ValueError(f"actions: expected shape {shape}, got {arr.shape}")
    # Finiteness is checked natively (one pass, naming the element) before any change.
    if arr.dtype.kind == "f" and arr.dtype.itemsize > 4:
        # A finite value beyond float32 (1e300) is out of range like any other: clipped,
        # not turned into inf by the cast. inf and NaN still reach the native check.
        with np.errstate(over="raise"):
            try:
                return np.ascontiguousarray(arr, dtype=np.float32)
            except FloatingPointError:
                return np.ascontiguousarray(np.clip(arr, -1.0, 1.0), dtype=np.float32)
    return np.ascontiguousarray(arr, dtype=np.float32)


def _is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def seeds_for(seed: int | list[int | None] | None, num_envs: int) -> list[int | None]:
    """Gymnasium's convention: int -> [seed + i]; list -> one per env; None -> keep streams."""
    if seed is None:
        return [None] * num_envs
    if _is_int(seed):
        seed = int(seed)  # NumPy integers wrap in the arithmetic below
        if seed < 0 or seed + num_envs - 1 > MAX_SEED:
            raise ValueError(f"seed: expected an integer in [0, 2**64 - num_envs], got {seed}")
        return [int(seed) + i for i in range(num_envs)]
    if isinstance(seed, (list, tuple)):
        if len(seed) != num_envs:
            raise ValueError(f"seed: expected {num_envs} seeds, got {len(seed)}")
        out: list[int | None] = []
        for s in seed:
            if s is None:
                out.append(None)
            elif (
                isinstance(s, (int, np.integer)) and not isinstance(s, bool) and 0 <= s <= MAX_SEED
            ):
                out.append(int(s))
            else:
                raise ValueError(f"seed: expected integers in [0, 2**64) or None, got {s!r}")
        return out
    raise TypeError(f"seed: expected an int, a list of ints or None, got {type(seed).__name__}")


@dataclasses.dataclass(frozen=True)
class EnvState:
    """A saved env state (``get_state``): the native batch's and the Python side's."""

    buffers: tuple
    extra: dict[str, Any]


class PicklesWithState:
    """Pickling (``pickle``, ``copy.deepcopy``, cloudpickle) of an env that owns a native
    batch: the env travels as the arguments it was made with (``_init_args``; the model as
    its exact description), its Python attributes, and ``get_state()`` (whose native part
    travels as bytes). Unpickling makes the env anew in the receiving process and restores
    the state, so the copy continues bit-identically."""

    # Attributes made by ``__init__`` from the arguments: the native batch, its views, and
    # read-only arrays (pickling would drop their read-only flag).
    _REMADE = ("_batch", "_buf", "_rendering", "_all")
    _init_args: dict[str, Any]

    def __getstate__(self) -> dict[str, Any]:
        attrs = {k: v for k, v in self.__dict__.items() if k not in self._REMADE}
        attrs["_saved_state"] = self.get_state()  # type: ignore[attr-defined]
        return attrs

    def __setstate__(self, attrs: dict[str, Any]) -> None:
        attrs = dict(attrs)
        state = attrs.pop("_saved_state")
        self.__init__(**attrs["_init_args"])  # type: ignore[misc]
        self.__dict__.update(attrs)
        self.set_state(state)  # type: ignore[attr-defined]


class StepBuffers:
    """The preallocated arrays a native batch writes into: observations (N, obs_dim)
    float32, rewards (N,), termination/truncation flags (N,), info (N, len(INFO_FIELDS)),
    and the SAME_STEP final observation/info with its mask."""

    def __init__(self, batch: _core.Batch):
        n, od, ni = batch.num_envs, batch.obs_dim, len(batch.info_fields)
        self.batch = batch
        self.obs = np.zeros((n, od), np.float32)
        self.reward = np.zeros(n, np.float64)
        self.terminated = np.zeros(n, np.bool_)
        self.truncated = np.zeros(n, np.bool_)
        self.info = np.zeros((n, ni), np.float64)
        self.final_obs = np.zeros((n, od), np.float32)
        self.final_info = np.zeros((n, ni), np.float64)
        self.ended = np.zeros(n, np.bool_)

    def reset(
        self, seeds: list[int | None], mask: np.ndarray | None = None, fresh: bool = False
    ) -> None:
        """Reset the environments in ``mask`` (all if None) into ``obs`` and ``info``.

        ``fresh``: into copies of them (rows outside the mask keep their values), swapped
        in when the reset succeeds, so that arrays handed out earlier stay as they were.
        """
        obs, info = (self.obs.copy(), self.info.copy()) if fresh else (self.obs, self.info)
        self.batch.reset(obs, info, seeds, mask)
        self.obs, self.info = obs, info

    _ARRAYS = ("obs", "reward", "terminated", "truncated", "info", "final_obs", "final_info")

    def get_state(self) -> tuple:
        """The native batch's state and copies of these arrays (``set_state`` restores
        both, so that the next outputs and every later step are as from this moment)."""
        return (
            self.batch.get_state(),
            {k: getattr(self, k).copy() for k in (*self._ARRAYS, "ended")},
        )

    def set_state(self, state: tuple) -> None:
        native, arrays = state
        self.batch.set_state(native)
        for k, v in arrays.items():
            setattr(self, k, v.copy())

    def step(self, actions: np.ndarray, fresh: bool = False) -> None:
        """One native step of every environment (GIL released) into these arrays.

        ``fresh``: write ``obs``, ``reward``, ``terminated``, ``truncated`` and ``info``
        into new arrays (the native step writes every row of them), so that the results of
        earlier steps, handed out without a copy, stay as they were. The buffers are
        replaced only when the step succeeds.
        """
        out = (self.obs, self.reward, self.terminated, self.truncated, self.info)
        if fresh:
            out = tuple(np.empty_like(x) for x in out)
        self.batch.step(actions, *out, self.final_obs, self.final_info, self.ended)
        self.obs, self.reward, self.terminated, self.truncated, self.info = out


class UVMSVectorEnv(PicklesWithState, VectorEnv):
    """N native UVMS environments (see ``docs/env.md``).

    Args:
        num_envs: batch size N.
        model: preset name (``"paper-planar"``, ``"paper-6dof"``), TOML path, or Model.
        num_threads: rayon worker threads (0 = all cores). Results do not depend on it.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP``.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        copy: return copies of the observation/reward/flag buffers (default) or the
            internal buffers themselves (fastest; they change on the next step).
        **task: task settings (``control_dt``, ``payload_range``, ``action_mode``, reward
            weights, ...; ``uvms_gym._core.TASK_KEYS`` lists them).
    """

    metadata = {"render_modes": available_render_modes(), "render_fps": DEFAULT_FPS}

    def __init__(
        self,
        num_envs: int = 1,
        model: str | Model = "paper-planar",
        num_threads: int = 0,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        copy: bool = True,
        **task: Any,
    ):
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode: expected NEXT_STEP or SAME_STEP, got {mode}")
        check_render_mode(render_mode, self.metadata["render_modes"])
        if (
            not isinstance(num_envs, (int, np.integer))
            or isinstance(num_envs, bool)
            or num_envs < 1
        ):
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        self.model = resolve_model(model)
        self._init_args = dict(
            num_envs=num_envs,
            model=self.model,
            num_threads=num_threads,
            autoreset_mode=mode,
            render_mode=render_mode,
            copy=copy,
            **task,
        )
        autoreset = "next_step" if mode == AutoresetMode.NEXT_STEP else "same_step"
        self._batch = _core.Batch(self.model, int(num_envs), num_threads, autoreset, **task)
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.copy = copy
        self.metadata = dict(self.metadata)
        self.metadata["autoreset_mode"] = mode
        self.metadata["render_fps"] = 1.0 / self._batch.control_dt
        n, od, na = self.num_envs, self._batch.obs_dim, self._batch.action_dim
        self.single_observation_space = gym.spaces.Box(*self._batch.obs_bounds, (od,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (na,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self.info_fields = list(self._batch.info_fields)
        self._info_spec = [(k, f, f in FLAG_FIELDS) for k, f in enumerate(self.info_fields)]
        # The "every env has this field" mask, shared by all steps (it never changes).
        self._all = np.ones(self.num_envs, np.bool_)
        self._all.flags.writeable = False
        self.obs_layout = list(self._batch.obs_layout)
        self._buf = StepBuffers(self._batch)
        self._seeded = False
        self._rendering = EnvRendering(self.model)

    @property
    def batch(self) -> _core.Batch:
        """The native batch (for native policies such as the paper's controller)."""
        return self._batch

    def get_state(self) -> EnvState:
        """Every environment's full state: physics, model variation, the controller's
        reference and caches, RNG streams, episode bookkeeping and the last outputs.
        ``set_state`` on this env (or one made with the same arguments) continues from it
        bit-identically. It pickles (the native part as bytes), and so does the env."""
        return EnvState(self._buf.get_state(), {"_seeded": self._seeded})

    def set_state(self, state: EnvState) -> None:
        """Restore a state from ``get_state``; a mismatched env (model, size, action
        mode) raises ValueError naming ``state``."""
        if not isinstance(state, EnvState):
            raise TypeError(f"state: expected an EnvState from get_state(), got {state!r}")
        self._buf.set_state(state.buffers)
        self._seeded = state.extra["_seeded"]

    def _infos(self, rows: np.ndarray, mask: np.ndarray, copy: bool = True) -> dict[str, Any]:
        """Gymnasium's vector info: one (N,) array per field (columns of the native info
        matrix, or of one copy of it) and its ``_field`` mask (one array shared by all
        fields)."""
        data = rows.copy() if copy else rows
        infos: dict[str, Any] = {}
        for k, name, flag in self._info_spec:
            infos[name] = data[:, k] != 0 if flag else data[:, k]
            infos["_" + name] = mask
        return infos

    def reset(
        self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None
    ):
        seeds = seeds_for(seed, self.num_envs)
        super().reset(seed=seed if isinstance(seed, int) else None)
        if not self._seeded and all(s is None for s in seeds):
            entropy = np.random.SeedSequence().generate_state(self.num_envs, np.uint64)
            seeds = [int(s >> np.uint64(1)) for s in entropy]
        self._seeded = True
        mask = None
        options = dict(options or {})
        if "reset_mask" in options:
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
                raise TypeError("options['reset_mask']: expected a numpy bool array")
            if mask.shape != (self.num_envs,):
                raise ValueError(
                    f"options['reset_mask']: expected shape ({self.num_envs},), got {mask.shape}"
                )
            if not mask.any():
                raise ValueError("options['reset_mask']: expected at least one True value")
        if options:
            raise ValueError(f"options: unknown keys {sorted(options)}; expected 'reset_mask'")
        b = self._buf
        b.reset(seeds, mask, fresh=self.copy)
        shown = self._all if mask is None else mask
        if self.render_mode == "human":
            self.render()
        return b.obs, self._infos(b.info, shown, copy=not self.copy)

    def step(self, actions: Any):
        acts = as_actions(actions, (self.num_envs, self._batch.action_dim))
        b = self._buf
        # With copy=True every step writes into new arrays, which are then returned as
        # they are: no copy of the results on the (serial) Python side.
        b.step(acts, fresh=self.copy)
        infos = self._infos(b.info, self._all, copy=not self.copy)
        if self.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP and b.ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(b.ended):
                final_obs[i] = b.final_obs[i].copy()
            # One copy of the mask for all of them (the buffer changes with the next step).
            ended = b.ended.copy()
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended
            infos["final_info"] = self._infos(b.final_info, ended)
            infos["_final_info"] = ended
        if self.render_mode == "human":
            self.render()
        return b.obs, b.reward, b.terminated, b.truncated, infos

    def render(self):
        return self._rendering.render(
            self.render_mode, self._batch, range(self.num_envs), self.metadata["render_fps"]
        )

    def close_extras(self, **kwargs: Any):
        # An env whose __init__ raised (bad arguments) has no rendering to close.
        rendering = getattr(self, "_rendering", None)
        if rendering is not None:
            rendering.close()
