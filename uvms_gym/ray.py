"""Ray for users who outgrow one machine (``pip install uvms-gym[ray]``; docs/scale-out.md).

* :func:`ppo_config`: an RLlib ``PPOConfig`` whose env runners step the native batch (one
  native call per step for ``num_envs_per_env_runner`` environments), not N single envs
  wrapped in Gymnasium's ``SyncVectorEnv``.
* :func:`make_env`: the env creator behind it (an RLlib ``env`` callable).
* :func:`sample_rate`: env steps per second of an RLlib env runner, to compare the two
  routes (``uvms-gym bench --rllib``).
* ``uvms-gym sweep``: ``uvms-gym train`` + ``uvms-gym compare`` over seeds x modes x
  algorithms as Ray Tune trials, on a local Ray instance or a cluster (:func:`sweep`).
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

import uvms_gym  # noqa: F401  (registers the env ids in every worker that imports this)

#: The SB3 hyperparameters of the shipped rl-zoo3 files and their RLlib PPO names.
PPO_KEYS = {
    "learning_rate": "lr",
    "gamma": "gamma",
    "gae_lambda": "lambda_",
    "clip_range": "clip_param",
    "ent_coef": "entropy_coeff",
    "n_epochs": "num_epochs",
    "batch_size": "minibatch_size",
    "max_grad_norm": "grad_clip",
}


#: The name :func:`ppo_config` registers :func:`make_env` under (``ray.tune.register_env``).
ENV_NAME = "uvms_gym"


def make_env(config: dict[str, Any]) -> gym.Env | gym.vector.VectorEnv:
    """RLlib's env creator: ``config`` is the ``env_config`` (``env_id``, ``num_threads``
    and any ``gym.make`` kwargs of the task), plus ``num_envs`` when RLlib asks for a
    vector env (``gym_env_vectorize_mode="vector_entry_point"``), which is then one native
    batch of that many environments. Without ``num_envs``: one single env (the route
    RLlib takes with ``gym_env_vectorize_mode="sync"``)."""
    kwargs = dict(config)
    env_id = kwargs.pop("env_id", "UVMS-v0")
    num_envs = kwargs.pop("num_envs", None)
    threads = int(kwargs.pop("num_threads", 1))
    if num_envs is None:
        return gym.make(env_id, num_threads=threads, **kwargs)
    return gym.make_vec(
        env_id,
        num_envs=int(num_envs),
        vectorization_mode="vector_entry_point",
        num_threads=threads,
        **kwargs,
    )


def ppo_config(
    num_envs: int | None = None,
    *,
    env_id: str = "UVMS-v0",
    num_env_runners: int = 0,
    num_threads: int = 1,
    native: bool = True,
    hyperparams: bool = True,
    **env_kwargs: Any,
):
    """An RLlib ``PPOConfig`` on ``env_id`` whose env runners each step one native batch.

    Args:
        num_envs: environments per env runner (``num_envs_per_env_runner``): the size of
            each runner's native batch (default: the shipped file's ``n_envs``, else 64).
        num_env_runners: remote env runners (0: the driver's local runner samples).
        num_threads: native threads of each batch, and the CPUs Ray reserves for each
            runner (``num_cpus_per_env_runner``). Results do not depend on it.
        native: False gives RLlib's own route (``sync``: ``num_envs`` single envs in
            Gymnasium's ``SyncVectorEnv``), for comparison.
        hyperparams: start from the shipped PPO file of the action mode
            (``uvms_gym/hyperparams/ppo-{mode}.yml``, docs/scale-out.md lists what maps and
            what does not) and its ``env_kwargs`` (under the ones given here); False keeps
            RLlib's defaults.
        **env_kwargs: task settings, as for ``gym.make(env_id, ...)`` (``action_mode``, ...).

    Returns:
        ``ray.rllib.algorithms.ppo.PPOConfig``; change it further as usual, then
        ``.build_algo()``.
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    hp: dict[str, Any] = {}
    if hyperparams:
        from uvms_gym.train import hyperparams_file, load_hyperparams, sb3_kwargs

        mode = env_kwargs.get("action_mode", "torque")
        hp, run = sb3_kwargs(load_hyperparams(hyperparams_file("ppo", mode), env_id))
        env_kwargs = {**run["env_kwargs"], **env_kwargs}
        num_envs = run["n_envs"] if num_envs is None else num_envs
    num_envs = 64 if num_envs is None else num_envs
    if num_envs < 1 or num_threads < 1 or num_env_runners < 0:
        raise ValueError(
            "num_envs, num_threads: expected integers >= 1 and num_env_runners >= 0, got "
            f"{num_envs}, {num_threads}, {num_env_runners}"
        )
    # A registered creator reaches every env runner through Ray's registry (RLlib's
    # Algorithm takes a class or a registered name, not a function).
    register_env(ENV_NAME, make_env)
    env_config = {"env_id": env_id, "num_threads": num_threads, **env_kwargs}
    config = (
        PPOConfig()
        .environment(env=ENV_NAME, env_config=env_config)
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=num_envs,
            num_cpus_per_env_runner=num_threads,
            gym_env_vectorize_mode="vector_entry_point" if native else "sync",
        )
    )
    if hp:
        training = {PPO_KEYS[k]: v for k, v in hp.items() if k in PPO_KEYS}
        # SB3's PPO: no KL term, value loss weighted by vf_coef and not clipped; its batch
        # is n_steps from every environment of every runner.
        training.update(
            use_kl_loss=False,
            vf_loss_coeff=float(hp.get("vf_coef", 0.5)),
            vf_clip_param=1e12,
        )
        runners = max(1, num_env_runners)
        training["train_batch_size_per_learner"] = int(hp["n_steps"]) * num_envs * runners
        training["minibatch_size"] = min(
            training.get("minibatch_size", 128), training["train_batch_size_per_learner"]
        )
        if not all(isinstance(v, (int, float)) for v in training.values()):
            raise ValueError(f"hyperparams: schedules do not map onto RLlib ({training})")
        config = config.training(**training)
        arch = (hp.get("policy_kwargs") or {}).get("net_arch", {})
        hidden = arch.get("pi", [64, 64]) if isinstance(arch, dict) else arch
        # SB3's MlpPolicy: tanh layers, separate policy and value networks.
        config = config.rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=list(hidden), fcnet_activation="tanh", vf_share_layers=False
            )
        )
    return config


def sample_rate(config, seconds: float = 5.0) -> float:
    """Env steps per second of ``config``'s local env runner (``EnvRunner.sample``, the
    policy's forward pass included), measured over at least ``seconds``."""
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    runner = SingleAgentEnvRunner(config=config)
    n = config.num_envs_per_env_runner
    chunk = 16 * n
    runner.sample(num_timesteps=chunk, random_actions=False)  # warm up
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        runner.sample(num_timesteps=chunk, random_actions=False)
        steps += chunk
    rate = steps / (time.perf_counter() - start)
    runner.stop()
    return rate


def rllib_bench(args: argparse.Namespace) -> int:
    """``uvms-gym bench --rllib``: RLlib's env-runner sampling rate through the native
    batch (:func:`ppo_config`) against RLlib's own route (``sync``: single envs in
    Gymnasium's ``SyncVectorEnv``), interleaved rounds, same process; the range of the
    rounds and the ratio of their medians."""
    import numpy as np
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    sizes = [int(s) for s in args.rllib_sizes.split(",")]
    lines = [
        "# RLlib sampling: native batch vs single envs",
        "",
        f"Machine: {args.machine}. `SingleAgentEnvRunner.sample` of an untrained PPO "
        f"module (forward pass, connectors and episodes included), {args.repeat} "
        f"interleaved rounds of {args.seconds:g} s per figure; env steps/s.",
        "",
        "| mode | N per runner | native batch | single envs (sync) | native / sync |",
        "|---|---:|---:|---:|---:|",
    ]
    for mode in ("torque", "residual"):
        for n in sizes:
            rates: dict[bool, list[float]] = {True: [], False: []}
            for _ in range(args.repeat):
                for native in (True, False):
                    cfg = ppo_config(num_envs=n, action_mode=mode, native=native)
                    rates[native].append(sample_rate(cfg, args.seconds))
            a, b = np.array(rates[True]), np.array(rates[False])
            row = (
                f"| {mode} | {n} | {a.min():,.0f}–{a.max():,.0f} | {b.min():,.0f}–{b.max():,.0f} "
                f"| {np.median(a) / np.median(b):.1f} |"
            )
            print(row)
            lines.append(row)
    ray.shutdown()
    text = "\n".join(lines) + "\n"
    out = Path(args.out).with_name("bench-rllib.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print("\n" + text + f"\nwritten to {out}")
    return 0


# ---------------------------------------------------------------------------------------
# uvms-gym sweep


#: Left out of what a trial sends back: the SB3 checkpoints and TensorBoard files. The rest
#: (exported policy, evaluations, records, final model) is a few MB at most.
_KEEP_OUT = ("checkpoints", "tb")


def _trial(config: dict[str, Any]) -> None:
    """One Ray Tune trial: ``uvms-gym train`` with the trial's algorithm, mode and seed in
    a scratch folder of the node it runs on; the run folder is reported as the trial's
    Tune checkpoint, which Ray copies to the sweep's storage (``--storage``)."""
    import platform
    import tempfile

    from ray import tune

    from uvms_gym.train import add_parser, train

    name = f"{config['algo']}-{config['mode']}-s{config['seed']}"
    with tempfile.TemporaryDirectory(prefix="uvms-sweep-") as tmp:
        run_dir = Path(tmp) / name
        argv = [
            "train",
            "--algo",
            config["algo"],
            "--env",
            config["env"],
            "--mode",
            config["mode"],
            "--seed",
            str(config["seed"]),
            "--run-dir",
            str(run_dir),
            "--threads",
            str(config["threads"]),
            "--torch-threads",
            str(config["threads"]),
            "--no-progress",
            *config["train_args"],
        ]
        train(_parse(add_parser, argv))
        for sub in _KEEP_OUT:
            shutil.rmtree(run_dir / sub, ignore_errors=True)
        meta = json.loads((run_dir / "meta.json").read_text())
        final = meta.get("final_eval") or {}
        metrics = {
            "run": name,
            "node": platform.node(),
            "eval_return": float(final.get("return", float("nan"))),
        }
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(str(run_dir)))


def _parse(add_parser: Any, argv: list[str], prog: str | None = None) -> argparse.Namespace:
    """``argv`` parsed by one ``uvms-gym`` subcommand's parser (``add_parser``)."""
    parser = argparse.ArgumentParser(prog=prog)
    add_parser(parser.add_subparsers())
    return parser.parse_args(argv)


def _check_train_args(train_args: list[str]) -> None:
    """Parse the trials' ``uvms-gym train`` options once here, so that a mistake fails
    before any trial starts (their own options are set by the sweep)."""
    from uvms_gym.train import add_parser

    owned = {"--algo", "--env", "--mode", "--seed", "--run-dir", "--resume"}
    clash = sorted(owned & set(train_args))
    if clash:
        raise SystemExit(f"uvms-gym sweep: {clash} after -- are set by the sweep itself")
    _parse(add_parser, ["train", *train_args], prog="uvms-gym sweep ... --")


def _sweep_command(args: argparse.Namespace) -> str:
    """The ``uvms-gym sweep`` line that reproduces ``args``, its train options after --."""
    import shlex

    from uvms_gym.train import canonical_command

    rest = [a for a in (args.train_args or []) if a != "--"]
    opts = argparse.Namespace(**{k: v for k, v in vars(args).items() if k != "train_args"})
    line = canonical_command(opts, "sweep")
    return line + (" -- " + shlex.join(rest) if rest else "")


def sweep(args: argparse.Namespace) -> int:
    """``uvms-gym sweep``: every (algorithm, mode, seed) trained as a Ray Tune trial, the
    run folders collected under ``--out``/runs, then one ``compare`` of them all (with
    ``--baselines``) into ``--out``/compare."""
    import ray
    from ray import tune

    from uvms_gym import compare

    out = Path(args.out).resolve()
    runs = out / "runs"
    seeds = [int(s) for s in args.seeds.split(",")]
    modes, algos = args.modes.split(","), args.algos.split(",")
    storage = args.storage or str(out / "tune")
    train_args = [a for a in (args.train_args or []) if a != "--"]
    _check_train_args(train_args)
    owns = not ray.is_initialized()  # a caller's instance (e.g. tests) is used as it is
    if owns and args.ray == "local":
        ray.init(num_cpus=args.num_cpus, include_dashboard=False)
    elif owns:
        ray.init(address=args.ray)
    where = ray.get_runtime_context().gcs_address
    started = time.time()
    space = {
        "algo": tune.grid_search(algos),
        "mode": tune.grid_search(modes),
        "seed": tune.grid_search(seeds),
        "env": args.env,
        "threads": args.threads,
        "train_args": train_args,
    }
    tuner = tune.Tuner(
        tune.with_resources(_trial, {"cpu": args.threads}),
        param_space=space,
        run_config=tune.RunConfig(
            name=args.name, storage_path=storage, verbose=0 if args.no_progress else 1
        ),
    )
    try:
        results = tuner.fit()
    except BaseException:
        if owns:
            ray.shutdown()
        raise
    names, trials = [], []
    for result in results:
        if result.error is not None or result.checkpoint is None:
            print(
                f"  trial {result.config['algo']}-{result.config['mode']}-"
                f"s{result.config['seed']}: failed: {result.error}"
            )
            continue
        m = result.metrics
        target = runs / m["run"]
        if target.exists():
            shutil.rmtree(target)
        result.checkpoint.to_directory(str(target))
        names.append(str(target))
        trials.append({k: m[k] for k in ("run", "node", "eval_return")})
        print(f"  {m['run']}: ran on {m['node']}, held-out return {m['eval_return']:.3f}")
    if owns:
        ray.shutdown()
    out.mkdir(parents=True, exist_ok=True)
    record = {
        "command": _sweep_command(args),
        "args": {k: v for k, v in vars(args).items() if k != "func"},
        "ray": args.ray,
        "ray_address": where,
        "wall_clock_seconds": time.time() - started,
        "trials": trials,
    }
    (out / "sweep.json").write_text(json.dumps(record, indent=2) + "\n")
    expected = len(seeds) * len(modes) * len(algos)
    if not names:
        print("sweep: no trial finished")
        return 1
    policies = [p for p in args.baselines.split(",") if p] + sorted(names)
    cargv = [
        "compare",
        "--policies",
        ",".join(policies),
        "--episodes",
        str(args.episodes),
        "--model",
        "paper-planar" if args.env == "UVMS-v0" else "paper-6dof",
        "--out",
        str(out / "compare"),
        "--threads",
        "0",
    ]
    if args.no_progress:
        cargv.append("--no-progress")
    compare.compare(_parse(compare.add_parser, cargv))
    return 0 if len(names) == expected else 1


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "sweep", help="train + compare over seeds x modes x algorithms as Ray Tune trials"
    )
    p.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    p.add_argument("--modes", default="nullspace", help="comma-separated action modes")
    p.add_argument("--algos", default="ppo", help="comma-separated: ppo, a2c, sac, td3")
    p.add_argument("--env", default="UVMS-v0", help="UVMS-v0 or UVMS6DOF-v0")
    p.add_argument(
        "--ray",
        default="local",
        metavar="local|ADDRESS",
        help="local: start a Ray instance here; else a cluster's address (ray start --head)",
    )
    p.add_argument("--num-cpus", type=int, help="CPUs of the local instance (all)")
    p.add_argument("--threads", type=int, default=1, help="CPUs (native + torch) per trial")
    p.add_argument("--episodes", type=int, default=128, help="compare's paired episodes")
    p.add_argument("--baselines", default="smc,smc-horizontal", help="also compared")
    p.add_argument("--out", default="out/sweep", help="runs/ and compare/ go here")
    p.add_argument(
        "--storage",
        help="Ray Tune's storage (default OUT/tune); on a cluster, a path every node "
        "sees (NFS) or a cloud URI (s3://...)",
    )
    p.add_argument("--name", default="sweep", help="the Tune experiment's name")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "train_args",
        nargs=argparse.REMAINDER,
        help="after --: options for every uvms-gym train (e.g. -- --timesteps 1e6)",
    )
    p.set_defaults(func=sweep)


__all__ = ["ENV_NAME", "PPO_KEYS", "add_parser", "make_env", "ppo_config", "sample_rate", "sweep"]
