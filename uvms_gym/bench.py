"""Throughput benchmark: ``uvms-gym bench`` (or ``python -m uvms_gym bench``).

Environment steps per second of ``UVMS-v0`` through the Python API for N = 1, 64, 1024,
4096 with 1 and 2 threads, the same batch stepped from Rust alone (no Python per step),
Gymnasium's MuJoCo ``Reacher-v5`` and ``Hopper-v5`` (``gym.make_vec``, sync) and, when
``envpool`` is installed (benchmark only: ``pip install envpool``), EnvPool's C++ batched
``Reacher-v5`` and ``Hopper-v5`` at N = 1024, in the same run on the same machine.
Reported as ratios, since absolute numbers depend on the machine and its load. Zero
actions everywhere; default task settings. Each figure is the best of ``--repeat`` rounds,
each round measuring every case once (load from elsewhere on a shared machine only ever
slows a window down, and a burst of it cannot favour one case).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from uvms_gym.vector_env import UVMSVectorEnv


def _rate(step, n: int, seconds: float) -> float:
    """Env steps per second of ``step()`` (which advances n envs), over ~``seconds``."""
    for _ in range(3):
        step()
    calls, start = 0, time.perf_counter()
    while True:
        for _ in range(8):
            step()
        calls += 8
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return n * calls / elapsed


class _UVMSCase:
    """UVMS-v0 (or UVMS6DOF-v0) with N envs on ``threads`` threads in an action mode: a
    window through the Python API and one of the same batch stepped from Rust alone."""

    def __init__(self, n: int, threads: int, mode: str = "torque", model: str = "paper-planar"):
        env_id = "UVMS-v0" if model == "paper-planar" else "UVMS6DOF-v0"
        self.key = (env_id, n, threads, mode)
        self.n = n
        self.env = UVMSVectorEnv(n, model=model, num_threads=threads, action_mode=mode)
        self.env.reset(seed=0)
        self.action = np.zeros((n, self.env.single_action_space.shape[0]), np.float32)

    def measure(self, seconds: float) -> tuple[float, float]:
        python = _rate(lambda: self.env.step(self.action), self.n, seconds)
        steps = max(8, int(python * seconds / self.n))
        return python, self.n * steps / self.env.batch.bench_native(steps)

    def close(self) -> None:
        self.env.close()


class _MujocoCase:
    """A Gymnasium MuJoCo env, ``gym.make_vec`` sync with N envs."""

    def __init__(self, env_id: str, n: int):
        self.key = (env_id, n, 1, "")
        self.n = n
        self.env = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync")
        self.env.reset(seed=0)
        self.action = np.zeros((n, *self.env.single_action_space.shape), np.float32)

    def measure(self, seconds: float) -> tuple[float, float]:
        rate = _rate(lambda: self.env.step(self.action), self.n, seconds)
        return rate, rate

    def close(self) -> None:
        self.env.close()


class _EnvPoolCase(_MujocoCase):
    """EnvPool's C++ batched env (``envpool.make_gymnasium``), N envs on ``threads``
    threads: the strongest CPU vector-env anchor (a benchmark-only dependency)."""

    def __init__(self, env_id: str, n: int, threads: int):
        import envpool

        self.key = (f"EnvPool {env_id}", n, threads, "")
        self.n = n
        self.env = envpool.make_gymnasium(env_id, num_envs=n, batch_size=n, num_threads=threads)
        self.env.reset()
        self.action = np.zeros((n, *self.env.action_space.shape), np.float32)


def measure_all(cases: list, seconds: float, repeat: int) -> dict:
    """Best (Python, Rust-alone) rates per case over ``repeat`` rounds; each round measures
    every case once, so a burst of load from elsewhere cannot favour one case."""
    best: dict = {c.key: (0.0, 0.0) for c in cases}
    for r in range(max(1, repeat)):
        for c in cases:
            p, q = c.measure(seconds)
            best[c.key] = (max(best[c.key][0], p), max(best[c.key][1], q))
        print(f"round {r + 1}/{repeat} done")
    return best


def _rss_mib() -> float:
    """Resident set size of this process, MiB (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
    except OSError:
        return 0.0
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(args: argparse.Namespace) -> int:
    """``--soak STEPS``: STEPS env steps of UVMS-v0 (N = 1024, random actions in [−1.5, 1.5]
    so that some episodes saturate, diverge or end, autoreset on), reporting the resident
    memory at start, after the first tenth and at the end. Not part of CI."""
    n, mode = 1024, args.soak_mode
    env = UVMSVectorEnv(n, num_threads=0, action_mode=mode)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    actions = rng.uniform(-1.5, 1.5, (16, n, env.single_action_space.shape[0])).astype(np.float32)
    calls = max(1, int(args.soak) // n)
    rss0, start, ended = _rss_mib(), time.perf_counter(), 0
    rss_warm = rss0
    for k in range(calls):
        _, _, term, trunc, _ = env.step(actions[k % 16])
        ended += int(term.sum() + trunc.sum())
        if k == calls // 10:
            rss_warm = _rss_mib()
    elapsed = time.perf_counter() - start
    rss1 = _rss_mib()
    print(
        f"soak: {calls * n:,} env steps ({mode}, N = {n}) in {elapsed:.0f} s, {ended:,} episodes "
        f"ended; RSS {rss0:.1f} MiB at start, {rss_warm:.1f} MiB after a tenth, "
        f"{rss1:.1f} MiB at the end ({rss1 - rss_warm:+.1f} MiB over the last nine tenths)"
    )
    env.close()
    return 0


def run(args: argparse.Namespace) -> int:
    if args.soak:
        return soak(args)
    if args.rllib:
        from uvms_gym.ray import rllib_bench

        return rllib_bench(args)
    sizes = [int(s) for s in args.sizes.split(",")]
    mode_sizes = [int(s) for s in args.mode_sizes.split(",")] if args.mode_sizes else []
    cases: list = [_UVMSCase(n, t) for n in sorted(set(sizes) | set(mode_sizes)) for t in (1, 2)]
    # The controller modes, beside torque mode in the same rounds.
    for n in mode_sizes:
        for t in (1, 2):
            cases += [_UVMSCase(n, t, mode) for mode in ("residual", "nullspace")]
    if args.six_dof:
        for t in (1, 2):
            cases += [_UVMSCase(1024, t, m, "paper-6dof") for m in ("torque", "residual")]
    for env_id in ("Reacher-v5", "Hopper-v5"):
        for n in (1, 64):
            try:
                cases.append(_MujocoCase(env_id, n))
            except Exception as exc:  # noqa: BLE001 - report and go on
                print(f"{env_id}: not available ({exc})")
                break
    for env_id in ("Reacher-v5", "Hopper-v5"):
        try:
            cases += [_EnvPoolCase(env_id, 1024, t) for t in (1, 2)]
        except Exception as exc:  # noqa: BLE001 - envpool is optional: report and go on
            print(f"EnvPool {env_id}: not available ({exc}); pip install envpool")
            break
    best = measure_all(cases, args.seconds, args.repeat)
    for c in cases:
        c.close()
    rows = []
    modes: dict = {}
    baselines = {}
    envpool: dict = {}
    for (name, n, threads, mode), (python, rust) in best.items():
        if name.startswith("UVMS"):
            modes[(name, n, threads, mode)] = (python, rust)
            label = f"{name} {mode:9s} N={n:5d} threads={threads}"
            print(f"{label}: {python:10.0f} steps/s (Rust alone {rust:10.0f})")
            if name == "UVMS-v0" and mode == "torque" and n in sizes:
                rows.append((n, threads, python, rust))
        elif name.startswith("EnvPool"):
            envpool[(name, n, threads)] = python
            print(f"{name} N={n:5d} threads={threads}: {python:10.0f} steps/s")
        else:
            baselines[(name, n)] = python
            print(f"{name} N={n:3d} (sync): {python:10.0f} steps/s")
    reacher = max((v for (k, _), v in baselines.items() if k == "Reacher-v5"), default=None)
    hopper = max((v for (k, _), v in baselines.items() if k == "Hopper-v5"), default=None)
    lines = [
        "# uvms-gym throughput",
        "",
        f"Machine: {args.machine}. Zero actions, default task (20 ms control step); "
        f"best of {args.repeat} rounds of {args.seconds:g} s windows per figure.",
        "",
        "| N | threads | Python API steps/s | Rust alone steps/s | binding overhead "
        "| x Reacher-v5 | x Hopper-v5 |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n, threads, python, rust in rows:
        xr = f"{python / reacher:.1f}" if reacher else "n/a"
        xh = f"{python / hopper:.1f}" if hopper else "n/a"
        lines.append(
            f"| {n} | {threads} | {python:,.0f} | {rust:,.0f} | {1 - python / rust:.1%} "
            f"| {xr} | {xh} |"
        )
    lines += ["", "| baseline (gym.make_vec, sync) | N | steps/s |", "|---|---:|---:|"]
    for (env_id, n), v in baselines.items():
        lines.append(f"| {env_id} | {n} | {v:,.0f} |")
    if envpool:
        lines += [
            "",
            "EnvPool (C++ batched, `envpool.make_gymnasium`, N = 1024), and `UVMS-v0` "
            "(torque mode, Python API) at the same N and threads as a multiple of it:",
            "",
            "| EnvPool env | threads | steps/s | UVMS-v0 x it |",
            "|---|---:|---:|---:|",
        ]
        uvms = {(n, t): p for n, t, p, _ in rows}
        for (name, n, t), v in envpool.items():
            x = f"{uvms[(n, t)] / v:.1f}" if (n, t) in uvms else "n/a"
            lines.append(f"| {name[len('EnvPool ') :]} | {t} | {v:,.0f} | {x} |")
    by = {(n, t): (p, r) for n, t, p, r in rows}
    lines += ["", "Thread scaling (Python API, 2 threads / 1 thread):", ""]
    for n in sizes:
        if (n, 1) in by and (n, 2) in by:
            lines.append(f"- N = {n}: {by[(n, 2)][0] / by[(n, 1)][0]:.2f}x")
    controlled = [k for k in modes if k[3] != "torque"]
    if controlled:
        lines += [
            "",
            "Action modes: the paper's controller runs natively at 2 ms inside each 20 ms "
            "step (`residual`, `nullspace`); the cost of a step relative to a `torque`-mode "
            "step of the same batch size and threads, measured in the same rounds:",
            "",
            "| env | mode | N | threads | Python API steps/s | Rust alone steps/s "
            "| cost x torque (Python) | cost x torque (Rust) |",
            "|---|---|---:|---:|---:|---:|---:|---:|",
        ]
        for key in sorted(modes, key=lambda k: (k[0], k[1], k[2], k[3] != "torque", k[3])):
            name, n, t, mode = key
            torque = modes.get((name, n, t, "torque"))
            if torque is None or (mode == "torque" and (name, n, t, "residual") not in modes):
                continue
            p, r = modes[key]
            lines.append(
                f"| {name} | {mode} | {n} | {t} | {p:,.0f} | {r:,.0f} "
                f"| {torque[0] / p:.1f} | {torque[1] / r:.1f} |"
            )
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print("\n" + text + f"\nwritten to {out}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("bench", help="throughput vs MuJoCo Reacher-v5/Hopper-v5")
    p.add_argument("--sizes", default="1,64,1024,4096", help="comma-separated batch sizes")
    p.add_argument(
        "--mode-sizes",
        default="64,1024",
        help="batch sizes for the controller modes (empty: none)",
    )
    p.add_argument("--six-dof", action="store_true", help="also UVMS6DOF-v0, N = 1024")
    p.add_argument("--seconds", type=float, default=1.0, help="measuring window, s")
    p.add_argument("--repeat", type=int, default=3, help="rounds (the best window is kept)")
    p.add_argument("--out", default="out/bench.md")
    p.add_argument("--machine", default="this machine")
    p.add_argument(
        "--soak",
        type=float,
        default=0,
        help="instead: a soak run of this many env steps (e.g. 1e7), reporting memory",
    )
    p.add_argument("--soak-mode", default="torque", help="action mode of the soak run")
    p.add_argument(
        "--rllib",
        action="store_true",
        help="instead: RLlib sampling through the native batch vs single envs (needs ray)",
    )
    p.add_argument("--rllib-sizes", default="64,256", help="envs per env runner, --rllib")
    p.set_defaults(func=run)
