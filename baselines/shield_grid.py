"""The joint-limit shield's settings on a seed block: a shipped torque-mode policy alone
and inside ``JointLimitShield`` for each setting of a grid, with terminations (and why),
tip RMS and energy over the completed episodes (docs/rl.md, "A joint-limit shield").

    python baselines/shield_grid.py --episodes 2048 --first-seed 6597069766656
    python baselines/shield_grid.py --episodes 2048 --first-seed 6597069766656 \\
        --settings 0.85,0.5,0.1 0.9,0.5,0.05 0.9,0.5,0.1 --env-kwargs start_joint_fraction=0.95
    python baselines/shield_grid.py --policy ppo-torque-seed1 --vetos 0.5,1 --episodes 2048

The validation seeds (6597069766656 + k, i.e. 3 x 2^41 + k) are disjoint from
``compare``'s test seeds (2^41 + k) for any k < 2^41. The policy acts on the task of
``compare`` (its own env kwargs less the training-only ones), with ``--env-kwargs`` on top.
"""

from __future__ import annotations

import argparse
import itertools
import json

import numpy as np

from uvms_gym import policies
from uvms_gym.compare import acting_kwargs
from uvms_gym.evaluation import run_episodes
from uvms_gym.train import parse_pairs

GRID = {
    "start": (0.8, 0.85, 0.9, 0.95),
    "gain": (0.25, 0.5, 1.0),
    "horizon": (0.05, 0.1, 0.2),
    "veto": (0.0,),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="ppo-torque")
    ap.add_argument("--episodes", type=int, default=2048)
    ap.add_argument("--first-seed", type=int, default=6597069766656)
    ap.add_argument(
        "--settings",
        nargs="*",
        help="start,gain,horizon[,veto] settings (default: the whole grid, GRID). A setting "
        "without a veto has veto 0 (the rule before the veto, so that earlier commands give "
        "their numbers), not the library default",
    )
    ap.add_argument(
        "--vetos", default="0", help="comma-separated veto values of the grid (default: 0)"
    )
    ap.add_argument("--env-kwargs", nargs="*", default=[], help="key=value task settings")
    args = ap.parse_args()
    if args.settings and args.vetos != "0":
        ap.error("--vetos applies to the grid; with --settings give each veto in its setting")
    base = policies.load(args.policy)
    kwargs = {
        **acting_kwargs(dict(base.env_kwargs)),
        **parse_pairs(args.env_kwargs, "--env-kwargs"),
    }
    seeds = [args.first_seed + k for k in range(args.episodes)]
    grid = {**GRID, "veto": tuple(float(v) for v in args.vetos.split(","))}
    settings = (
        [tuple(float(x) for x in s.split(",")) for s in args.settings]
        if args.settings
        else list(itertools.product(*grid.values()))
    )
    for s in settings:
        if len(s) not in (len(GRID) - 1, len(GRID)):
            ap.error(f"--settings: expected start,gain,horizon[,veto], got {s}")
    settings = [s if len(s) == len(GRID) else (*s, 0.0) for s in settings]
    # The shields are built (and their settings checked) before any episode runs.
    shields = [policies.JointLimitShield(base, *s) for s in settings]
    for setting, policy in zip([None, *settings], [base, *shields], strict=True):
        episodes, _ = run_episodes(policy, seeds, kwargs)
        done = [e for e in episodes if not e.terminated]
        reasons: dict[str, int] = {}
        for e in episodes:
            if e.terminated:
                reasons[e.reason] = reasons.get(e.reason, 0) + 1
        row = {
            "setting": dict(zip(GRID, setting, strict=True)) if setting else "none",
            "terminated": sum(reasons.values()),
            "reasons": reasons,
            # Means over the completed episodes (None if none completed).
            "tip_rms_mm": round(1e3 * float(np.mean([e.tip_rms for e in done])), 2)
            if done
            else None,
            "energy_kj": round(float(np.mean([e.energy for e in done])) / 1e3, 3) if done else None,
        }
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
