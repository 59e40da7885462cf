"""Reproduction of the paper's simulations (Sec. 5, Figs. 4-16).

``python -m uvms_gym paper --out DIR`` (or ``uvms-gym paper``) runs, on the ``paper-planar``
preset, with the same sliding-mode controller (SMC) for every trajectory generator:

1. Simulation 1: the tool held at its initial pose; joints start at 20, 70, -60 deg, the
   vehicle at the origin, level, at rest; no payload.
2. Simulation 2: the tool moves along a straight line by dx = 3.0 m, dz = 2.0 m (earth
   frame, z down) and turns by +20 deg over 6 s with a cubic profile, then holds 2 s,
   carrying a 10 kg object that neither the redundancy resolution nor the SMC knows (the
   SMC knows the bound 10 kg).

Methods: ``ik`` (inverse kinematics only, gamma = 0), ``han`` (Han's index, Eq. 20),
``proposed`` (the paper's index, Eq. 23) and ``proposed_h`` (Eq. 23 with the horizontal
part of r_CG - r_CB only, the part that produces a restoring moment).

It writes a CSV time series per run, PNG figures in the style of the paper's (stick
diagrams; vehicle pose and joints, desired dotted vs actual solid; performance index;
thruster forces; joint torques) and ``summary.md`` with one table per simulation. Every
number comes from the native closed loop (``uvms_gym._core.run_paper``); the algorithm
parameters are ``uvms_gym._core.paper_setup()`` and are documented in
``rust/uvms-core/src/paper.rs`` and ``docs/paper-reproduction.md``.
"""

from __future__ import annotations

import argparse
import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from uvms_gym import _core

METHODS: dict[str, str] = {
    "ik": "inverse kinematics only",
    "han": "Han's index (Eq. 20)",
    "proposed": "proposed index (Eq. 23)",
    "proposed_h": "proposed, horizontal J_p1",
}
SIMULATIONS: dict[int, str] = {
    1: "Simulation 1: tool held at its initial pose (no payload)",
    2: "Simulation 2: straight line dx = 3 m, dz = 2 m, +20 deg in 6 s, unknown 10 kg object",
}
COLORS: dict[str, str] = {"ik": "C0", "han": "C1", "proposed": "C2", "proposed_h": "C3"}
# Hull of the paper-planar vehicle (Table 1: L x H = 0.8 x 0.5 m), centred on the body
# origin (the centre of buoyancy), for the stick diagrams.
HULL_LENGTH = 0.8
HULL_HEIGHT = 0.5


@dataclass
class Run:
    """One simulation with one method: time series (column name -> (T,) array) and
    summary metrics (radians and SI units)."""

    simulation: int
    method: str
    trace: dict[str, np.ndarray]
    summary: dict[str, float | list[float]]


def run(simulation: int, method: str, preset: str = "paper-planar", **settings) -> Run:
    """Run one simulation natively; ``settings`` override ``paper_setup()`` keys."""
    trace, summary = _core.run_paper(simulation, method, preset, **settings)
    return Run(simulation, method, trace, summary)


def run_all(
    preset: str = "paper-planar",
    simulations: tuple[int, ...] = (1, 2),
    methods: tuple[str, ...] = tuple(METHODS),
    **settings,
) -> dict[tuple[int, str], Run]:
    return {(s, m): run(s, m, preset, **settings) for s in simulations for m in methods}


def write_csv(path: Path, trace: dict[str, np.ndarray]) -> None:
    """One column per trace entry (SI units, radians), one row per recorded step."""
    names = list(trace)
    cols = np.column_stack([trace[n] for n in names])
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in cols:
            w.writerow([f"{x:.9g}" for x in row])


# --------------------------------------------------------------------------------------
# Summary tables


def _deg(x: float) -> float:
    return math.degrees(x)


def summary_row(r: Run) -> dict[str, str]:
    """The table row of one run (degrees and mm for reading)."""
    s = r.summary
    qmin, qmax = np.degrees(s["joint_min"]), np.degrees(s["joint_max"])
    joints = ", ".join(f"{a:.1f}..{b:.1f}" for a, b in zip(qmin, qmax, strict=True))
    if r.method == "ik":
        own = "n/a (gamma = 0)"
    else:
        own = "yes" if s["own_index_max_increase"] <= 0.0 else "no"
    jp_trend = "yes" if s["jp_max_increase"] <= 0.0 else "no"
    return {
        "method": METHODS[r.method],
        "max abs pitch [deg]": f"{_deg(s['max_abs_pitch']):.2f}",
        "joint range [deg]": joints,
        "own index non-increasing": own,
        "J_p (Eq. 23) start -> end": f"{s['jp_start']:.4f} -> {s['jp_end']:.4f} ({jp_trend})",
        "J_p1 start -> end": f"{s['jp1_start']:.5f} -> {s['jp1_end']:.5f}",
        "final abs(x_CG - x_CB) [mm]": f"{1e3 * s['final_horizontal_offset']:.1f}",
        "tool RMS after 1 s [mm]": f"{1e3 * s['tip_rms_after_1s']:.2f}",
        "final tool error [mm, deg]": (
            f"{1e3 * s['tip_final_error']:.2f}, {_deg(s['tip_final_angle_error']):.2f}"
        ),
        "int ||F||^2 dt [N^2 s]": f"{s['thrust_effort']:.4g}",
        "int ||tau_m||^2 dt [N^2 m^2 s]": f"{s['torque_effort']:.4g}",
        "thruster energy [J]": f"{s['thruster_energy']:.0f}",
        "joint energy [J]": f"{s['joint_energy']:.1f}",
        "min thrust scale": f"{s['min_thrust_scale']:.2f}",
    }


def markdown_table(rows: list[dict[str, str]]) -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(r[k] for k in keys) + " |" for r in rows]
    return "\n".join(lines)


def summary_markdown(runs: dict[tuple[int, str], Run], setup: dict) -> str:
    out = [
        "# Paper reproduction: summary",
        "",
        "Every method is tracked by the same SMC; the planner and the SMC use the model "
        "without the payload. Energy model: thrusters by the actuator-disk ideal power "
        "|T|^1.5 / sqrt(2 rho A), joints by |tau * qdot| (uvms-core `energy`). "
        "'J_p (Eq. 23)' is the proposed index evaluated along every method's generated "
        "trajectory; 'own index' the one the method minimises; J_p1 and x_CG - x_CB are those "
        "of the plant (x_CG - x_CB with the payload). Tool errors: plant against target.",
        "",
    ]
    for sim, title in SIMULATIONS.items():
        rows = [summary_row(r) for (s, _), r in runs.items() if s == sim]
        if rows:
            out += [f"## {title}", "", markdown_table(rows), ""]
    out += [
        "## Parameters",
        "",
        "| setting | value |",
        "|---|---|",
    ]
    for k, v in setup.items():
        out.append(f"| {k} | {v} |")
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------
# Figures


def _hull(frame: np.ndarray) -> np.ndarray:
    """Corners (5, 2) [x, z] of the hull outline in the earth frame."""
    hx, hz = HULL_LENGTH / 2, HULL_HEIGHT / 2
    c = np.array([[hx, 0, hz], [hx, 0, -hz], [-hx, 0, -hz], [-hx, 0, hz], [hx, 0, hz]])
    p = (frame[:3, :3] @ c.T).T + frame[:3, 3]
    return p[:, [0, 2]]


def stick_diagram(ax, model, r: Run, every: float = 0.5) -> None:
    """Hull and arm at instants `every` s apart (paper Figs. 4, 7, 11), tool path."""
    tr = r.trace
    t = tr["t"]
    nj = model.njoints
    marks = np.arange(0.0, t[-1] + 1e-9, every)
    idx = sorted({int(np.argmin(np.abs(t - m))) for m in marks})
    cmap = __import__("matplotlib").colormaps["viridis"]
    for k, i in enumerate(idx):
        eta = np.array([tr[c][i] for c in ("x", "y", "z", "roll", "pitch", "yaw")])
        q = np.array([tr[f"q{j + 1}"][i] for j in range(nj)])
        f = model.frames(eta, q)
        col = cmap(k / max(1, len(idx) - 1))
        h = _hull(f[0])
        ax.plot(h[:, 0], h[:, 1], color=col, lw=1.0)
        arm = f[1:, :3, 3]
        ax.plot(arm[:, 0], arm[:, 2], "-o", color=col, lw=1.5, ms=2.5)
    ax.plot(tr["tip_target_x"], tr["tip_target_z"], "r:", lw=1.2, label="target tool path")
    ax.plot(tr["tip_x"], tr["tip_z"], "b-", lw=0.8, label="tool")
    ax.set_aspect("equal")
    ax.invert_yaxis()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m] (down)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=7)


def _desired_actual(axes, tr, pairs) -> None:
    t = tr["t"]
    for ax, (col, label, scale) in zip(axes, pairs, strict=True):
        ax.plot(t, scale * tr[f"{col}_d"], "r:", lw=1.5, label="desired")
        ax.plot(t, scale * tr[col], "b-", lw=1.0, label="actual")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")


def figures(runs: dict[tuple[int, str], Run], out: Path, preset: str) -> list[Path]:
    """Write the PNG figures; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = _core.Model.preset(preset)
    nj = model.njoints
    paths: list[Path] = []

    def save(fig, name: str) -> None:
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    for (sim, method), r in runs.items():
        tag = f"sim{sim}_{method}"
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        stick_diagram(ax, model, r)
        ax.set_title(f"Simulation {sim}, {METHODS[method]}: stick diagram")
        save(fig, f"{tag}_stick.png")

        fig, axes = plt.subplots(3, 1, figsize=(6.5, 6), sharex=True)
        _desired_actual(
            axes,
            r.trace,
            [("x", "x [m]", 1.0), ("z", "z [m]", 1.0), ("pitch", "pitch [deg]", 180 / np.pi)],
        )
        axes[0].set_title(f"Simulation {sim}, {METHODS[method]}: vehicle")
        save(fig, f"{tag}_vehicle.png")

        fig, axes = plt.subplots(nj, 1, figsize=(6.5, 2 * nj), sharex=True)
        _desired_actual(
            np.atleast_1d(axes),
            r.trace,
            [(f"q{j + 1}", f"q{j + 1} [deg]", 180 / np.pi) for j in range(nj)],
        )
        for ax in np.atleast_1d(axes):
            for lim in (-80, 80):
                ax.axhline(lim, color="k", lw=0.6, ls="--")
        np.atleast_1d(axes)[0].set_title(f"Simulation {sim}, {METHODS[method]}: joints")
        save(fig, f"{tag}_joints.png")

    for sim in sorted({s for s, _ in runs}):
        rs = {m: r for (s, m), r in runs.items() if s == sim}
        fig, axes = plt.subplots(3, 1, figsize=(6.5, 7), sharex=True)
        for m, r in rs.items():
            t = r.trace["t"]
            if m != "ik":
                own = r.trace["jp_own"]
                axes[0].plot(t, own / own[0], label=METHODS[m], color=COLORS[m])
            axes[1].plot(t, r.trace["jp"], label=METHODS[m], color=COLORS[m])
            axes[2].plot(t, 1e3 * r.trace["offset_x"], label=METHODS[m], color=COLORS[m])
        axes[0].set_ylabel("own index / start")
        axes[1].set_ylabel("J_p (Eq. 23)")
        axes[1].set_yscale("log")
        axes[2].set_ylabel("x_CG - x_CB [mm]")
        axes[2].set_xlabel("t [s]")
        for ax in axes:
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        axes[1].legend(fontsize=7)
        axes[0].set_title(f"Simulation {sim}: performance index and restoring-moment arm")
        save(fig, f"sim{sim}_index.png")

        nk = model.nthrusters
        fig, axes = plt.subplots(nk, 1, figsize=(6.5, 1.8 * nk), sharex=True)
        for m, r in rs.items():
            for k in range(nk):
                axes[k].plot(
                    r.trace["t"],
                    r.trace[f"thrust{k + 1}"],
                    label=METHODS[m],
                    color=COLORS[m],
                    lw=0.9,
                )
        for k, name in enumerate(model.thruster_names):
            axes[k].set_ylabel(f"{name} [N]", fontsize=7)
            axes[k].grid(alpha=0.3)
        axes[0].legend(fontsize=6)
        axes[0].set_title(f"Simulation {sim}: thruster forces")
        axes[-1].set_xlabel("t [s]")
        save(fig, f"sim{sim}_thrust.png")

        nf = model.ndof - nj
        fig, axes = plt.subplots(nj, 1, figsize=(6.5, 2 * nj), sharex=True)
        for m, r in rs.items():
            for j in range(nj):
                axes[j].plot(
                    r.trace["t"], r.trace[f"tau{nf + j}"], label=METHODS[m], color=COLORS[m], lw=0.9
                )
        for j in range(nj):
            axes[j].set_ylabel(f"tau{j + 1} [N m]")
            axes[j].grid(alpha=0.3)
        axes[0].legend(fontsize=6)
        axes[0].set_title(f"Simulation {sim}: joint torques")
        axes[-1].set_xlabel("t [s]")
        save(fig, f"sim{sim}_torques.png")

        fig, ax = plt.subplots(figsize=(6.5, 3))
        for m, r in rs.items():
            ax.plot(
                r.trace["t"], 1e3 * r.trace["tip_error"], label=METHODS[m], color=COLORS[m], lw=0.9
            )
        ax.set_ylabel("tool position error [mm]")
        ax.set_xlabel("t [s]")
        ax.set_yscale("symlog", linthresh=0.1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"Simulation {sim}: tool error (actual vs target)")
        save(fig, f"sim{sim}_tool_error.png")
    return paths


# --------------------------------------------------------------------------------------
# Command line


def reproduce(
    out: Path,
    preset: str = "paper-planar",
    simulations: tuple[int, ...] = (1, 2),
    methods: tuple[str, ...] = tuple(METHODS),
    make_figures: bool = True,
    **settings,
) -> dict[tuple[int, str], Run]:
    """Run, then write CSVs, figures and summary.md into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    runs = run_all(preset, simulations, methods, **settings)
    for (sim, m), r in runs.items():
        write_csv(out / f"sim{sim}_{m}.csv", r.trace)
    setup = _core.paper_setup(preset, **settings)
    (out / "summary.md").write_text(summary_markdown(runs, setup))
    if make_figures:
        figures(runs, out, preset)
    return runs


def main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    methods = tuple(args.methods.split(",")) if args.methods else tuple(METHODS)
    for m in methods:
        if m not in METHODS:
            raise SystemExit(f"--methods: unknown method {m!r}; expected {', '.join(METHODS)}")
    sims = tuple(int(s) for s in args.sim.split(",")) if args.sim else (1, 2)
    runs = reproduce(out, args.preset, sims, methods, make_figures=not args.no_figures)
    print((out / "summary.md").read_text())
    print(f"wrote {len(runs)} runs (CSV), summary.md and figures to {out}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("paper", help="reproduce the paper's simulations (CSV, PNG, summary)")
    p.add_argument("--out", default="out/paper", help="output directory")
    p.add_argument("--preset", default="paper-planar")
    p.add_argument("--sim", default="", help="simulations to run, e.g. 1,2 (default both)")
    p.add_argument("--methods", default="", help=f"comma-separated subset of {list(METHODS)}")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=main)
