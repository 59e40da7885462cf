"""Seeded evaluation episodes: one episode per seed, all stepped in one native batch, with
the per-episode measures that ``uvms-gym compare`` and the training runs' evaluations
report (``docs/rl.md``, "Measures").

Episode ``k`` of a run with seeds ``s_0 .. s_{n-1}`` is environment ``k`` of a batch reset
with ``seed=[s_0, ..., s_{n-1}]``: its task (start joints, goal, duration, payload and any
randomised hydrodynamics) depends on ``s_k`` alone, whatever the policy, the action mode,
the batch size or the thread count, so the same seeds give every policy the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from uvms_gym.vector_env import UVMSVectorEnv

#: Measures of one episode (SI units; energies in J).
MEASURES = (
    "return",
    "steps",
    "terminated",
    "reason",
    "success",
    "thruster_energy",
    "joint_energy",
    "energy",
    "tip_rms",
    "final_tip_error",
    "final_orientation_error",
    "max_abs_pitch",
    "mean_jp1",
    "payload_mass",
)


@dataclass
class Episode:
    """What one episode did. ``reason`` is ``""`` for an episode that ran to its time limit,
    else ``diverged``, ``speed``, ``tip`` (the tip farther than ``max_tip_error`` from its
    target) or ``joint_limit``."""

    seed: int
    ret: float
    steps: int
    terminated: bool
    reason: str
    success: bool
    thruster_energy: float
    joint_energy: float
    tip_rms: float
    final_tip_error: float
    final_orientation_error: float
    max_abs_pitch: float
    mean_jp1: float
    payload_mass: float

    @property
    def energy(self) -> float:
        return self.thruster_energy + self.joint_energy

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["energy"] = self.energy
        return d


#: Per-step quantities recorded for a traced episode.
TRACE_FIELDS = (
    "time",
    "tip_error",
    "orientation_error",
    "pitch",
    "thruster_power",
    "joint_power",
    "j_p1",
)


def run_episodes(
    policy: Any,
    seeds: Sequence[int],
    env_kwargs: dict[str, Any] | None = None,
    model: Any = "paper-planar",
    trace: int | None = None,
    num_threads: int = 0,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[Episode], dict[str, np.ndarray] | None]:
    """One episode per seed with ``policy`` (``bind(env)``/``predict`` as in
    :mod:`uvms_gym.policies`, or any object with SB3's ``predict``), in environments made
    with ``env_kwargs``. Returns the episodes and, when ``trace`` is an index into
    ``seeds``, that episode's per-step :data:`TRACE_FIELDS`. ``progress(steps)`` is called
    after every batched step."""
    kwargs = dict(env_kwargs or {})
    n = len(seeds)
    if n == 0:
        raise ValueError("seeds: expected at least one seed")
    env = UVMSVectorEnv(n, model=model, num_threads=num_threads, copy=False, **kwargs)
    predictor = policy.bind(env) if hasattr(policy, "bind") else policy
    max_tip_error = float(kwargs.get("max_tip_error", 2.0))
    dt = env.batch.control_dt
    obs, _ = env.reset(seed=[int(s) for s in seeds])
    live = np.ones(n, bool)
    ret = np.zeros(n)
    steps = np.zeros(n, np.int64)
    e_thr = np.zeros(n)
    e_jnt = np.zeros(n)
    err2 = np.zeros(n)
    max_pitch = np.zeros(n)
    jp1 = np.zeros(n)
    terminated = np.zeros(n, bool)
    success = np.zeros(n, bool)
    reason = [""] * n
    final_err = np.zeros(n)
    final_ori = np.zeros(n)
    payload = np.zeros(n)
    rows: dict[str, list[float]] = {f: [] for f in TRACE_FIELDS}
    while live.any():
        action, _ = predictor.predict(obs, deterministic=True)
        obs, reward, te, tr, info = env.step(action)
        ret[live] += reward[live]
        steps[live] += 1
        e_thr[live] += info["thruster_energy"][live]
        e_jnt[live] += info["joint_energy"][live]
        err2[live] += info["tip_error"][live] ** 2
        jp1[live] += info["j_p1"][live]
        max_pitch[live] = np.maximum(max_pitch[live], np.abs(info["pitch"][live]))
        if trace is not None and live[trace]:
            k = trace
            rows["time"].append(info["time"][k])
            rows["tip_error"].append(info["tip_error"][k])
            rows["orientation_error"].append(info["orientation_error"][k])
            rows["pitch"].append(info["pitch"][k])
            rows["thruster_power"].append(info["thruster_energy"][k] / dt)
            rows["joint_power"].append(info["joint_energy"][k] / dt)
            rows["j_p1"].append(info["j_p1"][k])
        for k in np.flatnonzero(live & (te | tr)):
            live[k] = False
            terminated[k] = bool(te[k])
            success[k] = bool(info["is_success"][k])
            final_err[k] = info["tip_error"][k]
            final_ori[k] = info["orientation_error"][k]
            payload[k] = info["payload_mass"][k]
            if te[k]:
                if info["diverged"][k]:
                    reason[k] = "diverged"
                elif info["speed_exceeded"][k]:
                    reason[k] = "speed"
                elif info["tip_error"][k] > max_tip_error:
                    reason[k] = "tip"
                else:
                    reason[k] = "joint_limit"
        if progress is not None:
            progress(1)
    env.close()
    episodes = [
        Episode(
            seed=int(seeds[k]),
            ret=float(ret[k]),
            steps=int(steps[k]),
            terminated=bool(terminated[k]),
            reason=reason[k],
            success=bool(success[k]),
            thruster_energy=float(e_thr[k]),
            joint_energy=float(e_jnt[k]),
            tip_rms=float(np.sqrt(err2[k] / max(steps[k], 1))),
            final_tip_error=float(final_err[k]),
            final_orientation_error=float(final_ori[k]),
            max_abs_pitch=float(max_pitch[k]),
            mean_jp1=float(jp1[k] / max(steps[k], 1)),
            payload_mass=float(payload[k]),
        )
        for k in range(n)
    ]
    traced = {f: np.asarray(v) for f, v in rows.items()} if trace is not None else None
    return episodes, traced


def summarize(episodes: Sequence[Episode]) -> dict[str, float]:
    """Means over the episodes (energies and errors over the completed ones, so that an
    episode cut short by a termination does not look cheap), with counts."""
    done = [e for e in episodes if not e.terminated]
    mean = lambda xs: float(np.mean(xs)) if len(xs) else float("nan")  # noqa: E731
    return {
        "episodes": len(episodes),
        "terminated": sum(e.terminated for e in episodes),
        "success_rate": mean([e.success for e in episodes]),
        "return": mean([e.ret for e in episodes]),
        "energy": mean([e.energy for e in done]),
        "thruster_energy": mean([e.thruster_energy for e in done]),
        "joint_energy": mean([e.joint_energy for e in done]),
        "tip_rms": mean([e.tip_rms for e in done]),
        "final_tip_error": mean([e.final_tip_error for e in done]),
        "max_abs_pitch": mean([e.max_abs_pitch for e in done]),
        "mean_jp1": mean([e.mean_jp1 for e in done]),
    }
