"""Ship the exported policy of a training run inside the package.

    python baselines/ship.py ppo-nullspace runs/ppo-nullspace-s0 runs/ppo-nullspace-s1 ...

Of the given runs (the seeds of one configuration), the one with the best held-out return
(validation seeds 2**40 + k, as recorded by ``uvms-gym train``; compare's test seeds are
others) is copied to ``uvms_gym/shipped/NAME/``: ``policy.npz`` and ``policy.json`` (the
policy, its training commands, seeds, steps, wall-clock, versions and commit), ``eval.csv``
(its learning curve) and ``command.txt``; ``seeds.json`` records every seed's held-out
result and which was chosen.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

SHIPPED = Path(__file__).resolve().parent.parent / "uvms_gym" / "shipped"


def main(name: str, runs: list[str]) -> Path:
    candidates = []
    for r in runs:
        run = Path(r)
        meta = json.loads((run / "policy.json").read_text())
        exported = meta.get("exported", {})
        candidates.append((exported.get("return", float("-inf")), run, meta))
    candidates.sort(key=lambda c: c[0], reverse=True)
    _, chosen, meta = candidates[0]
    out = SHIPPED / name
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for f in ("policy.npz", "policy.json", "eval.csv", "command.txt"):
        shutil.copy(chosen / f, out / f)
    seeds = [
        {
            "run": run.name,
            "seed": m.get("seed"),
            "held_out_return": ret,
            "exported": m.get("exported", {}),
            "wall_clock_seconds": m.get("wall_clock_seconds"),
            "timesteps": m.get("timesteps"),
        }
        for ret, run, m in candidates
    ]
    (out / "seeds.json").write_text(
        json.dumps({"chosen": chosen.name, "by": "held-out return", "runs": seeds}, indent=2) + "\n"
    )
    size = sum(f.stat().st_size for f in out.iterdir())
    print(f"{out}: {chosen.name} (seed {meta.get('seed')}), {size / 1e6:.2f} MB")
    return out


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
