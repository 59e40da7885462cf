"""``uvms-gym train``: Stable-Baselines3 on the native batch, with hyperparameters in
rl-zoo3's YAML format, TensorBoard logs, evaluation on held-out seeds, checkpoints with
their ``VecNormalize`` statistics, resume, and a run folder that records how it was made.

    uvms-gym train --algo ppo --mode nullspace --seed 0 --timesteps 2e6
    uvms-gym train --resume runs/ppo-nullspace-s0 --timesteps 3e6

Hyperparameters come from ``uvms_gym/hyperparams/{algo}-{mode}.yml`` (shipped, keyed by env
id as rl-zoo3's files are; ``--conf-file`` for another), overridden by ``--hyperparams
key=value ...``; env keyword arguments from the file's ``env_kwargs`` and ``--env-kwargs
key=value ...``. The same files drive rl-zoo3 itself::

    python -m rl_zoo3.train --algo ppo --env UVMS-v0 --gym-packages uvms_gym \\
        --conf-file uvms_gym/hyperparams/ppo-torque.yml

The run folder (``--run-dir``, default ``runs/{algo}-{mode}-s{seed}``) holds:
``command.txt`` (the command of every session of the run, with every option spelled out),
``args.yml``, ``config.yml`` (the resolved hyperparameters and env kwargs), ``meta.json``
(each command with the package, SB3, PyTorch and numpy versions and the git commit it ran
with; seeds, timesteps, wall-clock), ``eval.csv`` (the held-out evaluations, also in
TensorBoard under ``tb/``), ``checkpoints/`` (model and VecNormalize every
``--checkpoint-freq`` steps), the final ``model.zip`` and ``vecnormalize.pkl``, ``best/``
(the model with the best held-out return so far, as SB3's ``EvalCallback`` keeps it), and
the exported numpy policy ``policy.npz``/``policy.json`` of the best one, which
``uvms_gym.policies.load`` and ``uvms-gym compare`` read (``uvms-gym export RUN --which
final|STEPS`` exports another).
"""

from __future__ import annotations

import argparse
import ast
import csv
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"
ALGOS = ("ppo", "a2c", "sac", "td3")
MODES = ("torque", "residual", "nullspace")
#: Seeds of the held-out evaluation episodes: episode k of an evaluation has seed
#: EVAL_SEED + k. Training episodes are seeded from the run's seed (env i of the batch with
#: seed · 10⁶ + i, then its own stream; a resumed session with seed · 10⁶ + the steps done
#: + i); compare uses its own range (COMPARE_SEED).
EVAL_SEED = 2**40
COMPARE_SEED = 2**41

#: Task settings that only widen the spread of the training episodes (more starts near a
#: joint limit, more heavy objects). The held-out evaluations and ``compare`` run the
#: common task without them, so that a run is selected and measured on the task it is
#: for; the reward's settings are kept in the evaluations (they are the run's objective).
SPREAD_KEYS = frozenset({"start_joint_fraction", "payload_range"})


def target_task(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` without the training-only spread (`SPREAD_KEYS`)."""
    return {k: v for k, v in env_kwargs.items() if k not in SPREAD_KEYS}


def parse_value(text: str) -> Any:
    """A Python literal (number, bool, list, dict, None, quoted string) or the text itself."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_pairs(items: list[str] | None, what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"{what}: expected key=value, got {item!r}")
        out[key] = parse_value(value)
    return out


def hyperparams_file(algo: str, mode: str) -> Path:
    return HYPERPARAMS_DIR / f"{algo}-{mode}.yml"


def load_hyperparams(conf: Path, env_id: str) -> dict[str, Any]:
    """The entry for ``env_id`` of an rl-zoo3-format YAML file (``default`` if absent)."""
    import yaml

    if not conf.is_file():
        raise SystemExit(f"--conf-file: {conf} does not exist")
    data = yaml.safe_load(conf.read_text()) or {}
    if env_id in data:
        return dict(data[env_id])
    if "default" in data:
        return dict(data["default"])
    raise SystemExit(f"{conf}: no entry for {env_id!r} (keys: {sorted(data)})")


def _schedule(value: Any) -> Any:
    """rl-zoo3's ``lin_<v>``: linear decay from v to 0 over training."""
    if isinstance(value, str) and value.startswith("lin_"):
        start = float(value[4:])
        return lambda progress: progress * start
    return value


def sb3_kwargs(hp: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(algorithm kwargs, run settings) from an rl-zoo3 hyperparameter entry."""
    import torch.nn as nn

    hp = dict(hp)
    run = {
        "n_envs": int(hp.pop("n_envs", 1)),
        "n_timesteps": float(hp.pop("n_timesteps", 1e6)),
        "normalize": hp.pop("normalize", False),
        "env_kwargs": dict(hp.pop("env_kwargs", {}) or {}),
    }
    for key in ("frame_stack", "env_wrapper", "callback", "vec_env_wrapper"):
        if key in hp:
            raise SystemExit(f"hyperparameters: `{key}` is not supported by uvms-gym train")
    if isinstance(hp.get("policy_kwargs"), str):
        hp["policy_kwargs"] = eval(hp["policy_kwargs"], {"dict": dict, "nn": nn})  # noqa: S307
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in hp:
            hp[key] = _schedule(hp[key])
    return hp, run


def normalize_kwargs(normalize: Any, gamma: float) -> dict[str, Any] | None:
    """VecNormalize kwargs from rl-zoo3's ``normalize`` (bool, dict or its string form)."""
    if normalize is False or normalize is None:
        return None
    if isinstance(normalize, str):
        normalize = ast.literal_eval(normalize) if normalize.startswith("{") else True
    kw = dict(normalize) if isinstance(normalize, dict) else {}
    kw.setdefault("gamma", gamma)
    return kw


def make_env(
    env_id: str,
    n_envs: int,
    env_kwargs: dict[str, Any],
    seed: int,
    threads: int,
    norm: dict[str, Any] | None,
    info_keys: tuple[str, ...] = ("is_success",),
):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from uvms_gym.registration import ENVS
    from uvms_gym.sb3 import UVMSVecEnv

    if env_id not in ENVS:
        raise SystemExit(f"--env: expected one of {sorted(ENVS)}, got {env_id!r}")
    kwargs = {**ENVS[env_id], **env_kwargs}
    env = UVMSVecEnv(n_envs, num_threads=threads, info_keys=info_keys, **kwargs)
    env.seed(seed)
    env = VecMonitor(env, info_keywords=info_keys)
    if norm is not None:
        env = VecNormalize(env, **norm)
    return env


class _Sb3Policy:
    """An SB3 model with its (current) VecNormalize statistics as a policy."""

    def __init__(self, model: Any, vecnorm: Any | None):
        self.model, self.vecnorm = model, vecnorm

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        x = self.vecnorm.normalize_obs(obs) if self.vecnorm is not None else obs
        action, _ = self.model.predict(x, deterministic=True)
        return action, state


def git_commit() -> dict[str, Any]:
    """The commit (and whether the tree was dirty) of the uvms-gym source, if it is a git
    checkout."""
    src = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(
            ["git", "-C", str(src), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(src), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        return {"commit": head, "dirty": bool(dirty)}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3
    import torch

    import uvms_gym

    return {
        "uvms_gym": uvms_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def canonical_command(args: argparse.Namespace, command: str = "train") -> str:
    """The ``uvms-gym COMMAND`` line that reproduces ``args`` (every option that was given
    a value), whatever way the command was called."""
    parts = ["uvms-gym", command]
    for key, value in vars(args).items():
        if key in ("func", "command") or value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        if value is True:
            parts.append(flag)
        elif isinstance(value, list):
            parts += [flag, *map(str, value)]
        else:
            parts += [flag, str(value)]
    return shlex.join(parts)


def _latest_checkpoint(run_dir: Path) -> tuple[Path, Path | None, int] | None:
    best = None
    for f in (run_dir / "checkpoints").glob("model_*_steps.zip"):
        steps = int(f.stem.split("_")[1])
        if best is None or steps > best[2]:
            vn = run_dir / "checkpoints" / f"model_vecnormalize_{steps}_steps.pkl"
            best = (f, vn if vn.is_file() else None, steps)
    return best


def train(args: argparse.Namespace) -> Path:
    import stable_baselines3 as sb3
    import torch
    import yaml
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from uvms_gym.evaluation import run_episodes, summarize

    resume = Path(args.resume) if args.resume else None
    init = Path(args.init_from) if getattr(args, "init_from", None) else None
    if resume is not None and init is not None:
        raise SystemExit("--resume and --init-from: give one (a resumed run keeps its start)")
    saved: dict[str, Any] = {}
    if resume is not None:
        if not (resume / "args.yml").is_file():
            raise SystemExit(f"--resume: {resume} is not a uvms-gym train run (no args.yml)")
        saved = yaml.safe_load((resume / "args.yml").read_text())
        for key in ("algo", "env", "mode", "seed", "conf_file", "env_kwargs", "hyperparams"):
            setattr(args, key, saved[key])
        args.run_dir = str(resume)
    # Options left unset take the resumed run's value, else their default.
    for key, default in OPTION_DEFAULTS.items():
        if getattr(args, key) is None:
            setattr(args, key, saved.get(key, default))
    algo, mode, env_id = args.algo, args.mode, args.env
    conf = Path(args.conf_file) if args.conf_file else hyperparams_file(algo, mode)
    hp = load_hyperparams(conf, env_id)
    hp.update(parse_pairs(args.hyperparams, "--hyperparams"))
    algo_kwargs, run = sb3_kwargs(hp)
    env_kwargs = {**run["env_kwargs"], **parse_pairs(args.env_kwargs, "--env-kwargs")}
    env_kwargs.setdefault("action_mode", mode)
    if env_kwargs["action_mode"] != mode:
        raise SystemExit(f"--mode {mode} but env_kwargs action_mode {env_kwargs['action_mode']!r}")
    timesteps = int(float(args.timesteps)) if args.timesteps else int(run["n_timesteps"])
    run_dir = Path(args.run_dir or f"runs/{algo}-{mode}-s{args.seed}")
    if run_dir.exists() and resume is None and any(run_dir.iterdir()) and not args.force:
        raise SystemExit(f"--run-dir: {run_dir} exists; pass --resume {run_dir} or --force")
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(max(1, args.torch_threads))
    algo_cls = {"ppo": sb3.PPO, "a2c": sb3.A2C, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    gamma = float(algo_kwargs.get("gamma", 0.99))
    norm = normalize_kwargs(run["normalize"], gamma)
    env = make_env(env_id, run["n_envs"], env_kwargs, args.seed, args.threads, norm)

    started = time.time()
    meta_path = run_dir / "meta.json"
    meta = json.loads(meta_path.read_text()) if resume and meta_path.exists() else None
    if resume is None:
        args_record = {k: v for k, v in vars(args).items() if k != "func"}
        (run_dir / "args.yml").write_text(yaml.safe_dump(args_record, sort_keys=True))
        config = {
            "env_id": env_id,
            "algo": algo,
            "hyperparams_file": str(conf),
            "hyperparams": hp,
            "env_kwargs": env_kwargs,
        }
        (run_dir / "config.yml").write_text(yaml.safe_dump(config, sort_keys=True))
    if meta is None:
        # A new run, or a resumed one that was interrupted before its first meta.json.
        meta = {
            "env_id": env_id,
            "algo": algo,
            "seed": args.seed,
            "env_kwargs": env_kwargs,
            "commands": [],
            "wall_clock_seconds": 0.0,
            "eval_seed": EVAL_SEED,
            "eval_episodes": args.eval_episodes,
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        }
    command = canonical_command(args)
    with open(run_dir / "command.txt", "a") as f:
        f.write(command + "\n")
    meta["commands"].append(
        {
            "command": command,
            "argv": sys.argv,
            "source": git_commit(),
            "versions": versions(),
        }
    )
    # Written now as well as at the end, so that an interrupted run can be resumed.
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")

    def load(model_path: Path, vn_path: Path | None):
        """A saved model on this run's env, with its VecNormalize statistics if any."""
        nonlocal env
        if vn_path is not None and vn_path.is_file():
            env = VecNormalize.load(str(vn_path), env.venv)
        return algo_cls.load(model_path, env=env, device=args.device)

    if resume is not None:
        found = _latest_checkpoint(run_dir)
        if found is None:
            raise SystemExit(f"--resume: no checkpoint in {run_dir / 'checkpoints'}")
        model_path, vn_path, _ = found
        model = load(model_path, vn_path)
    elif init is not None:
        model_path, vn_path = init / "best" / "model.zip", init / "best" / "vecnormalize.pkl"
        if not model_path.is_file():
            found = _latest_checkpoint(init)
            if found is None:
                raise SystemExit(f"--init-from: no best model or checkpoint in {init}")
            model_path, vn_path, _ = found
        model = load(model_path, vn_path)
        model.tensorboard_log = str(run_dir / "tb")
        parent_meta = init / "meta.json"
        parent = json.loads(parent_meta.read_text()) if parent_meta.is_file() else {}
        meta.setdefault(
            "init_from",
            {
                "run": str(init),
                "model": str(model_path),
                "timesteps": int(model.num_timesteps),
                "wall_clock_seconds": parent.get("wall_clock_seconds"),
                "env_kwargs": parent.get("env_kwargs"),
            },
        )
    else:
        model = algo_cls(
            hp.get("policy", "MlpPolicy"),
            env,
            seed=args.seed,
            device=args.device,
            tensorboard_log=str(run_dir / "tb"),
            verbose=0,
            **{k: v for k, v in algo_kwargs.items() if k != "policy"},
        )
    # SB3 seeds the env with `seed` (env i: seed + i), which makes the runs of seeds 0, 1, 2
    # start on shifted copies of the same episodes: seed them apart (applied at the reset
    # that learn() starts with).
    env.seed(args.seed * 1_000_000 + model.num_timesteps)
    vecnorm = model.get_vec_normalize_env()
    eval_seeds = [EVAL_SEED + k for k in range(args.eval_episodes)]
    eval_csv = run_dir / "eval.csv"

    class HeldOutEval(BaseCallback):
        """Every ``eval_freq`` steps: the held-out episodes (same seeds every time) with the
        deterministic policy, logged to TensorBoard and ``eval.csv``."""

        def __init__(self, every: int):
            super().__init__()
            self.every = every
            # learn() counts a new run (also --init-from) from 0, a resumed one on.
            self.next = (model.num_timesteps if resume is not None else 0) + every

        def evaluate(self) -> dict[str, float]:
            episodes, _ = run_episodes(
                _Sb3Policy(self.model, vecnorm),
                eval_seeds,
                target_task(env_kwargs),
                num_threads=args.threads,
            )
            s = summarize(episodes)
            # The best policy by held-out return (the objective, on the validation seeds;
            # compare's are others), as SB3's EvalCallback keeps its best model.
            if s["return"] > meta.get("best", {}).get("return", -math.inf):
                best = run_dir / "best"
                best.mkdir(exist_ok=True)
                self.model.save(best / "model.zip")
                if vecnorm is not None:
                    vecnorm.save(str(best / "vecnormalize.pkl"))
                meta["best"] = {"timesteps": int(self.model.num_timesteps), **s}
            row = {
                "timesteps": self.model.num_timesteps,
                "wall_clock": meta["wall_clock_seconds"] + time.time() - started,
                **s,
            }
            new = not eval_csv.exists()
            with open(eval_csv, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(row))
                if new:
                    w.writeheader()
                w.writerow(row)
            for key in ("return", "tip_rms", "energy", "terminated", "success_rate"):
                self.logger.record(f"eval/{key}", s[key])
            self.logger.dump(self.model.num_timesteps)
            return s

        def _on_step(self) -> bool:
            # The last one is the final evaluation, after the last update.
            if self.every > 0 and self.next <= self.num_timesteps < timesteps:
                self.next += self.every
                self.evaluate()
            return True

    evaluator = HeldOutEval(int(float(args.eval_freq)))
    ckpt = CheckpointCallback(
        save_freq=max(int(float(args.checkpoint_freq)) // run["n_envs"], 1),
        save_path=str(run_dir / "checkpoints"),
        name_prefix="model",
        save_vecnormalize=True,
    )
    # A resumed run continues to `timesteps` in all; a new one (also --init-from) runs them.
    remaining = timesteps - model.num_timesteps if resume is not None else timesteps
    # learn(0) runs no rollout but sets up the callbacks and the logger that the final
    # evaluation writes to.
    model.learn(
        max(remaining, 0),
        callback=CallbackList([evaluator, ckpt]),
        progress_bar=not args.no_progress,
        reset_num_timesteps=resume is None,
        tb_log_name="run",
    )
    final = evaluator.evaluate()
    model.save(run_dir / "model.zip")
    if vecnorm is not None:
        vecnorm.save(str(run_dir / "vecnormalize.pkl"))
    meta["wall_clock_seconds"] += time.time() - started
    meta["timesteps"] = int(model.num_timesteps)
    meta["final_eval"] = final
    meta_path.write_text(json.dumps(meta, indent=2, default=str) + "\n")
    export_run(run_dir, "best")
    env.close()
    print(
        f"{run_dir}: {meta['timesteps']} steps in {meta['wall_clock_seconds']:.0f} s; held-out "
        f"evaluation ({len(eval_seeds)} episodes): return {final['return']:.1f}, tip RMS "
        f"{1000 * final['tip_rms']:.2f} mm, energy {final['energy']:.0f} J, terminated "
        f"{final['terminated']}, success {final['success_rate']:.2f}"
    )
    return run_dir


#: Options whose value a resumed run keeps unless given again.
OPTION_DEFAULTS: dict[str, Any] = {
    "eval_freq": "5e5",
    "eval_episodes": 64,
    "checkpoint_freq": "1e6",
    "threads": 1,
    "torch_threads": 1,
    "device": "cpu",
}


def export_run(run_dir: str | Path, which: str = "best") -> Path:
    """Export the policy of a run folder (``policy.npz``/``policy.json`` in it): ``best``
    (the best held-out return; the final model if none was kept), ``final``, or a checkpoint's
    step count."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    from uvms_gym import policies

    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "meta.json").read_text())
    algo_cls = {"ppo": sb3.PPO, "a2c": sb3.A2C, "sac": sb3.SAC, "td3": sb3.TD3}[meta["algo"]]
    if which == "best" and (run_dir / "best" / "model.zip").is_file():
        model_path, vn_path = run_dir / "best" / "model.zip", run_dir / "best" / "vecnormalize.pkl"
        chosen = {"policy": "best", **meta["best"]}
    elif which in ("best", "final"):
        model_path, vn_path = run_dir / "model.zip", run_dir / "vecnormalize.pkl"
        chosen = {"policy": "final", **meta.get("final_eval", {}), "timesteps": meta["timesteps"]}
    else:
        steps = int(float(which))
        model_path = run_dir / "checkpoints" / f"model_{steps}_steps.zip"
        vn_path = run_dir / "checkpoints" / f"model_vecnormalize_{steps}_steps.pkl"
        chosen = {"policy": f"checkpoint {steps}", "timesteps": steps}
        rows = _eval_rows(run_dir)
        chosen.update(next((r for r in rows if int(r["timesteps"]) == steps), {}))
    if not model_path.is_file():
        raise SystemExit(f"export: {model_path} does not exist")
    model = algo_cls.load(model_path, device="cpu")
    vecnorm = None
    if vn_path.is_file():
        env = make_env(meta["env_id"], 1, meta["env_kwargs"], 0, 1, None)
        vecnorm = VecNormalize.load(str(vn_path), env)
    out = policies.export(
        model,
        run_dir,
        vecnorm,
        metadata={**meta, "training_run": run_dir.name, "exported": chosen},
    )
    print(f"{run_dir}: exported the {chosen['policy']} policy ({chosen['timesteps']} steps)")
    return out


def _eval_rows(run_dir: Path) -> list[dict[str, float]]:
    f = run_dir / "eval.csv"
    if not f.is_file():
        return []
    with open(f) as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def add_export_parser(sub: Any) -> None:
    p = sub.add_parser("export", help="export a training run's policy (policy.npz)")
    p.add_argument("run_dir")
    p.add_argument(
        "--which", default="best", help="best (held-out return), final, or a checkpoint's steps"
    )
    p.set_defaults(func=lambda a: 0 if export_run(a.run_dir, a.which) else 1)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("train", help="train an SB3 agent on the native batch")
    p.add_argument("--algo", choices=ALGOS, default="ppo")
    p.add_argument("--env", default="UVMS-v0", help="UVMS-v0 or UVMS6DOF-v0")
    p.add_argument("--mode", choices=MODES, default="torque", help="action mode")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", help="total env steps (default: the file's n_timesteps)")
    p.add_argument("--run-dir", help="default runs/{algo}-{mode}-s{seed}")
    p.add_argument("--conf-file", help="rl-zoo3-format YAML (default: the shipped one)")
    p.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE")
    p.add_argument("--hyperparams", nargs="*", metavar="KEY=VALUE")
    p.add_argument("--eval-freq", help="env steps between evaluations (5e5)")
    p.add_argument("--eval-episodes", type=int, help="held-out episodes per evaluation (64)")
    p.add_argument("--checkpoint-freq", help="env steps between checkpoints (1e6)")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue a run from its checkpoint")
    p.add_argument(
        "--init-from",
        metavar="RUN_DIR",
        help="a new run that starts from another run's best model and VecNormalize "
        "statistics (fine-tuning, e.g. under other --env-kwargs); meta.json records it",
    )
    p.add_argument("--force", action="store_true", help="reuse an existing --run-dir")
    p.add_argument("--threads", type=int, help="native threads (1; 0 = all cores)")
    p.add_argument("--torch-threads", type=int, help="PyTorch threads (1)")
    p.add_argument("--device", help="PyTorch device (cpu)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=lambda a: 0 if train(a) else 1)
