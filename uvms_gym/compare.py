"""``uvms-gym compare``: policies on the same seeded episodes, with paired statistics.

    uvms-gym compare --policies smc,smc-horizontal,smc-ik,smc-han,ppo-nullspace \\
        --episodes 128 --out out/compare

Policies: the native baselines of :data:`uvms_gym.policies.BASELINES` (``smc`` is the
paper's controller), shipped learned policies (:data:`uvms_gym.policies.SHIPPED`) and
``uvms-gym train`` run folders. Every policy runs the same ``--episodes`` episodes, episode
k seeded with ``--seed`` + k (``uvms_gym.evaluation``), each in the action mode it was made
for. For each policy it reports, per episode and as means: actuator energy (thrusters and
joints), tip RMS error, final tip error, max |pitch|, mean J_p1, terminations (with their
reasons) and the success rate (the episode runs to its time limit and ends with the tip
within 1 cm and 2° of the goal).

Against the reference policy (``--reference``, default the paper's controller ``smc``), over
the episodes both complete: the relative energy difference Σ E_policy / Σ E_ref − 1 and the
mean paired differences of tip RMS and final error, each with a paired bootstrap 95 %
confidence interval (percentile method, 10,000 resamples of the episodes, a fixed seed: the
same command gives the same numbers). ``scipy.stats.bootstrap`` does the same; it is not
otherwise a dependency, and the resampling is ten lines of numpy (:func:`paired_bootstrap`).

Writes ``compare.json`` (everything, per episode), ``compare.md`` (the tables) and figures:
energy against tracking per episode, energy per policy with its CI, one representative
episode's trajectories, and the learning curves of the training runs among the policies.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from uvms_gym import policies
from uvms_gym.evaluation import Episode, run_episodes, summarize
from uvms_gym.train import COMPARE_SEED, SPREAD_KEYS

#: Task settings that shape only the reward (and the success test): a policy trained with
#: other values is still compared under the common ones, so that returns are comparable.
REWARD_KEYS = frozenset(
    {
        "w_track",
        "w_energy",
        "w_att",
        "w_jl",
        "w_rm",
        "track_scale",
        "power_scale",
        "attitude_scale",
        "jl_buffer",
        "rm_scale",
        "termination_cost",
        "orientation_scale",
        "success_position",
        "success_orientation",
    }
)

#: Task settings that shape only training: the reward's, and the spread of the training
#: episodes (`uvms_gym.train.SPREAD_KEYS`: wider starts, heavier objects). Every policy is
#: compared on the common task.
TRAINING_KEYS = REWARD_KEYS | SPREAD_KEYS

#: Bootstrap resamples and the seed of their generator.
RESAMPLES = 10_000
BOOTSTRAP_SEED = 12345


def acting_kwargs(env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """The env kwargs a policy is compared with: its own, less those that only shaped its
    training (`TRAINING_KEYS`)."""
    return {k: v for k, v in env_kwargs.items() if k not in TRAINING_KEYS}


def resolve(name: str) -> Any:
    """A policy spec by name: a baseline, a shipped policy or a run folder."""
    if name in policies.BASELINES:
        return policies.BASELINES[name]
    return policies.load(name)


def label_of(policy: Any) -> str:
    if isinstance(policy, policies.Baseline):
        return policy.label
    meta = getattr(policy, "metadata", {})
    mode = policy.env_kwargs.get("action_mode", "torque")
    steps = meta.get("timesteps")
    label = f"{meta.get('algo', 'learned').upper()} ({mode}, {steps:.3g} steps)" if steps else mode
    shield = meta.get("shield")
    if not shield:
        return label
    return (
        f"{label} + joint-limit shield (start {shield['start']:g}, gain {shield['gain']:g}, "
        f"horizon {shield['horizon']:g} s, veto {shield.get('veto', 0.0):g})"
    )


def paired_bootstrap(
    statistic: Callable[[np.ndarray], float],
    n: int,
    resamples: int = RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    level: float = 0.95,
) -> tuple[float, float, float]:
    """(estimate, low, high): ``statistic(indices)`` on all n paired episodes and its
    percentile bootstrap interval over ``resamples`` resamples of the episode indices with
    replacement (the pairs stay together)."""
    if n == 0:
        return (math.nan, math.nan, math.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n, size=(resamples, n))
    estimate = statistic(np.arange(n))
    boots = np.array([statistic(i) for i in idx])
    alpha = (1.0 - level) / 2.0
    low, high = np.quantile(boots, [alpha, 1.0 - alpha])
    return float(estimate), float(low), float(high)


def paired_differences(ref: Sequence[Episode], other: Sequence[Episode]) -> dict[str, Any]:
    """The policy against the reference over the episodes both complete: relative energy
    (total, thrusters, joints) and the mean differences of tip RMS and final tip error (m),
    with bootstrap CIs; termination counts."""
    both = [
        k
        for k, (a, b) in enumerate(zip(ref, other, strict=True))
        if not a.terminated and not b.terminated
    ]

    def arr(eps, attr):  # noqa: E306
        return np.array([getattr(eps[k], attr) for k in both], float)

    out: dict[str, Any] = {
        "paired_episodes": len(both),
        "terminated": int(sum(e.terminated for e in other)),
        "terminated_reference": int(sum(e.terminated for e in ref)),
    }
    for key, attr in (
        ("energy", "energy"),
        ("thruster_energy", "thruster_energy"),
        ("joint_energy", "joint_energy"),
    ):
        r, o = arr(ref, attr), arr(other, attr)
        if len(both) and r.sum() > 0:
            out[f"{key}_relative"] = paired_bootstrap(_ratio_minus_one(o, r), len(both))
        else:
            out[f"{key}_relative"] = (math.nan, math.nan, math.nan)
    for key in ("tip_rms", "final_tip_error"):
        d = arr(other, key) - arr(ref, key)
        out[f"{key}_difference"] = paired_bootstrap(_mean_of(d), len(both))
    return out


def _ratio_minus_one(o: np.ndarray, r: np.ndarray) -> Callable[[np.ndarray], float]:
    """Σ o / Σ r − 1 over the resampled episodes."""
    return lambda i: o[i].sum() / r[i].sum() - 1.0


def _mean_of(d: np.ndarray) -> Callable[[np.ndarray], float]:
    return lambda i: d[i].mean()


def learning_curve(policy: Any) -> dict[str, list[float]] | None:
    """The held-out evaluations of the run a learned policy comes from (``eval.csv`` in
    its folder), if any."""
    folder = getattr(policy, "folder", None)
    if folder is None or not (Path(folder) / "eval.csv").is_file():
        return None
    import csv

    with open(Path(folder) / "eval.csv") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]} if rows else None


def compare(args: argparse.Namespace) -> dict[str, Any]:
    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    if args.reference not in names:
        names.insert(0, args.reference)
    # Policies are named by their short names (a run folder by its own name) unless two
    # share one.
    resolved = [(n, resolve(n)) for n in names]
    short = [getattr(spec, "name", n) for n, spec in resolved]
    specs = {
        (s if short.count(s) == 1 else n): spec
        for (n, spec), s in zip(resolved, short, strict=True)
    }
    ref_name = getattr(resolve(args.reference), "name", args.reference)
    if short.count(ref_name) == 1:
        args.reference = ref_name
    seeds = [args.seed + k for k in range(args.episodes)]
    task = dict(policies_env_task(args))
    results: dict[str, list[Episode]] = {}
    traces: dict[str, dict[str, np.ndarray]] = {}
    total = sum(
        int(round(task.get("episode_seconds", 10.0) / task.get("control_dt", 0.02))) for _ in names
    )
    bar = _progress(total, not args.no_progress)
    acting = {name: acting_kwargs(spec.env_kwargs) for name, spec in specs.items()}
    for name, spec in specs.items():
        kwargs = {**task, **acting[name]}
        eps, trace = run_episodes(
            spec,
            seeds,
            kwargs,
            model=args.model,
            trace=args.trace_episode,
            num_threads=args.threads,
            progress=bar.update if bar else None,
        )
        results[name] = eps
        traces[name] = trace
    if bar:
        bar.close()
    ref = results[args.reference]
    report: dict[str, Any] = {
        "episodes": args.episodes,
        "seed": args.seed,
        "seeds": seeds,
        "reference": args.reference,
        "model": args.model,
        "task": task,
        "bootstrap": {"resamples": RESAMPLES, "seed": BOOTSTRAP_SEED, "level": 0.95},
        "policies": {},
    }
    for name, eps in results.items():
        spec = specs[name]
        entry = {
            "label": label_of(spec),
            "env_kwargs": {**task, **acting[name]},
            "summary": summarize(eps),
            "termination_reasons": _count([e.reason for e in eps if e.terminated]),
            "episodes": [e.as_dict() for e in eps],
            "trace": {k: v.tolist() for k, v in (traces[name] or {}).items()},
        }
        if name != args.reference:
            entry["vs_reference"] = paired_differences(ref, eps)
        curve = learning_curve(spec)
        if curve:
            entry["learning_curve"] = curve
        report["policies"][name] = entry
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "compare.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    text = markdown(report)
    (out / "compare.md").write_text(text)
    if not args.no_figures:
        figures(report, out)
    print(text)
    print(
        f"wrote {out / 'compare.json'}, {out / 'compare.md'}"
        + ("" if args.no_figures else " and figures")
    )
    return report


def policies_env_task(args: argparse.Namespace) -> dict[str, Any]:
    from uvms_gym.train import parse_pairs

    return parse_pairs(args.env_kwargs, "--env-kwargs")


def _count(items: Sequence[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for i in items:
        out[i] = out.get(i, 0) + 1
    return out


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc="compare", unit="step")


def _ci(t: Sequence[float], scale: float = 1.0, fmt: str = "{:+.1f}") -> str:
    est, lo, hi = t
    if math.isnan(est):
        return "n/a"
    return f"{fmt.format(scale * est)} [{fmt.format(scale * lo)}, {fmt.format(scale * hi)}]"


def markdown(report: dict[str, Any]) -> str:
    ref = report["reference"]
    lines = [
        f"# Policies on {report['episodes']} paired episodes (seeds {report['seed']} + k)",
        "",
        f"Reference: `{ref}` ({report['policies'][ref]['label']}). Energies and errors are "
        "means over the completed episodes; success: the episode ran to its time limit and "
        "ended with the tip within 1 cm and 2° of the goal.",
        "",
        "| policy | terminated | success | energy [kJ] | thrusters / joints [kJ] | tip RMS [mm] "
        "| final error [mm] | max \\|pitch\\| [°] | mean J_p1 [m²] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, p in report["policies"].items():
        s = p["summary"]
        reasons = ", ".join(f"{k} {v}" for k, v in p["termination_reasons"].items())
        term = f"{s['terminated']}" + (f" ({reasons})" if reasons else "")
        lines.append(
            f"| `{name}` | {term} | {100 * s['success_rate']:.0f} % | {s['energy'] / 1e3:.2f} | "
            f"{s['thruster_energy'] / 1e3:.2f} / {s['joint_energy'] / 1e3:.3f} | "
            f"{1e3 * s['tip_rms']:.2f} | {1e3 * s['final_tip_error']:.2f} | "
            f"{math.degrees(s['max_abs_pitch']):.2f} | {s['mean_jp1']:.2e} |"
        )
    lines += [
        "",
        f"Paired against `{ref}` over the episodes both complete (95 % bootstrap CIs):",
        "",
        "| policy | paired episodes | energy | thrusters | joints | Δ tip RMS [mm] "
        "| Δ final error [mm] | terminations (policy / reference) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, p in report["policies"].items():
        if name == ref:
            continue
        d = p["vs_reference"]
        energy = _ci(d["energy_relative"], 100)
        thrusters = _ci(d["thruster_energy_relative"], 100)
        joints = _ci(d["joint_energy_relative"], 100)
        lines.append(
            f"| `{name}` | {d['paired_episodes']} | {energy} % | {thrusters} % | {joints} % "
            f"| {_ci(d['tip_rms_difference'], 1e3, '{:+.2f}')} "
            f"| {_ci(d['final_tip_error_difference'], 1e3, '{:+.2f}')} "
            f"| {d['terminated']} / {d['terminated_reference']} |"
        )
    lines += ["", "Policies:", ""]
    for name, p in report["policies"].items():
        lines.append(f"- `{name}`: {p['label']}; env kwargs `{p['env_kwargs']}`")
    return "\n".join(lines) + "\n"


def figures(report: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    pols = report["policies"]
    colors = {n: f"C{k}" for k, n in enumerate(pols)}
    # Energy against tracking, per episode.
    fig, ax = plt.subplots(figsize=(7, 5))
    for name, p in pols.items():
        eps = [e for e in p["episodes"] if not e["terminated"]]
        ax.scatter(
            [1e3 * e["tip_rms"] for e in eps],
            [e["energy"] / 1e3 for e in eps],
            s=12,
            alpha=0.6,
            color=colors[name],
            label=name,
        )
    ax.set_xscale("log")
    ax.set_xlabel("tip RMS error per episode [mm]")
    ax.set_ylabel("actuator energy per episode [kJ]")
    ax.set_title("Energy against tracking (completed episodes)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    written.append(out / "energy_vs_tracking.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    # Energy relative to the reference, paired, with CIs.
    ref = report["reference"]
    others = [n for n in pols if n != ref]
    if others:
        fig, ax = plt.subplots(figsize=(7, 4))
        est = np.array([pols[n]["vs_reference"]["energy_relative"] for n in others]) * 100
        ax.bar(
            others,
            est[:, 0],
            color=[colors[n] for n in others],
            yerr=[est[:, 0] - est[:, 1], est[:, 2] - est[:, 0]],
            capsize=4,
        )
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel(f"energy relative to {ref} [%]")
        ax.set_title(f"Actuator energy against {ref} (paired episodes, 95 % bootstrap CI)")
        plt.setp(ax.get_xticklabels(), rotation=20, ha="right", fontsize=8)
        fig.tight_layout()
        written.append(out / "energy_bars.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    # One representative episode.
    traced = {n: p["trace"] for n, p in pols.items() if p.get("trace")}
    if traced:
        fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
        for name, tr in traced.items():
            t = np.asarray(tr["time"])
            axes[0].semilogy(
                t,
                1e3 * np.maximum(np.asarray(tr["tip_error"]), 1e-6),
                color=colors[name],
                label=name,
            )
            axes[1].plot(t, np.degrees(tr["pitch"]), color=colors[name])
            axes[2].plot(
                t,
                (np.asarray(tr["thruster_power"]) + np.asarray(tr["joint_power"])),
                color=colors[name],
            )
        axes[0].set_ylabel("tip error [mm]")
        axes[1].set_ylabel("pitch [°]")
        axes[2].set_ylabel("actuator power [W]")
        axes[2].set_xlabel("time [s]")
        axes[0].legend(fontsize=7)
        axes[0].set_title("One episode (the same seed for every policy)")
        fig.tight_layout()
        written.append(out / "episode.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    # Learning curves.
    curves = {n: p["learning_curve"] for n, p in pols.items() if p.get("learning_curve")}
    if curves:
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for name, c in curves.items():
            steps = np.asarray(c["timesteps"]) / 1e6
            axes[0].semilogy(steps, 1e3 * np.asarray(c["tip_rms"]), color=colors[name], label=name)
            axes[1].plot(steps, np.asarray(c["energy"]) / 1e3, color=colors[name])
        axes[0].set_ylabel("held-out tip RMS [mm]")
        axes[1].set_ylabel("held-out energy [kJ]")
        for a in axes:
            a.set_xlabel("training steps [M]")
        axes[0].legend(fontsize=7)
        fig.suptitle("Learning curves (held-out evaluations during training)")
        fig.tight_layout()
        written.append(out / "learning_curves.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    return written


def add_parser(sub: Any) -> None:
    p = sub.add_parser("compare", help="policies on the same seeded episodes")
    p.add_argument(
        "--policies",
        default="smc,smc-horizontal,smc-ik,smc-han,smc-torque," + ",".join(policies.SHIPPED),
        help="comma-separated: baselines, shipped names, run folders",
    )
    p.add_argument("--reference", default="smc")
    p.add_argument("--episodes", type=int, default=128)
    p.add_argument("--seed", type=int, default=COMPARE_SEED)
    p.add_argument("--model", default="paper-planar", help="preset or TOML path")
    p.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="task settings for all")
    p.add_argument("--trace-episode", type=int, default=0, help="episode to plot over time")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--out", default="out/compare")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=lambda a: 0 if compare(a) else 1)
