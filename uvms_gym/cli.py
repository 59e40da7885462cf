"""Command line: ``python -m uvms_gym demo`` (or ``uvms-gym demo``)."""

from __future__ import annotations

import argparse

import numpy as np

from uvms_gym import Model


def demo(args: argparse.Namespace) -> int:
    """Print the preset's summary and simulate it passively and under gravity compensation."""
    model = Model.preset(args.preset)
    mass, volume = model.totals
    print(model)
    print(f"  free vehicle DOFs: {model.free_dofs}; joints: {model.joint_names}")
    print(
        f"  dry mass {mass:.2f} kg, displaced volume {volume:.5f} m^3, "
        f"net buoyancy {(model.water_density * volume - mass):+.3f} kg"
    )
    q0 = np.radians([20.0, 70.0, -60.0])[: model.njoints]
    eta0 = np.zeros(6)
    zeta0 = np.zeros(model.ndof)
    tip, rot = model.end_effector(eta0, q0)
    cg, cb = model.centers(eta0, q0)
    print(f"  start: q = {np.degrees(q0).round(1)} deg, tip at {tip.round(3)} m (earth, NED)")
    print(f"  r_CG - r_CB = {(cg - cb).round(4)} m")
    print(f"  M(q) eigenvalues: {np.linalg.eigvalsh(model.mass_matrix(eta0, q0)).round(3)}")

    dt, steps = 0.02, int(args.seconds / 0.02)
    for label, hold in (("passive (tau = 0)", False), ("restoring forces compensated", True)):
        eta, q, zeta = eta0.copy(), q0.copy(), zeta0.copy()
        print(f"\n  {label}, {args.seconds:.0f} s at dt = {dt} s (RK4, 4 substeps):")
        print("     t [s]   x [m]   z [m]  pitch [deg]  q [deg]")
        for k in range(steps + 1):
            if k % int(1.0 / dt) == 0:
                print(
                    f"    {k * dt:5.1f}  {eta[0]:6.3f}  {eta[2]:6.3f}  {np.degrees(eta[4]):9.2f}  "
                    f"{np.degrees(q).round(1)}"
                )
            tau = model.restoring_forces(eta, q) if hold else np.zeros(model.ndof)
            eta, q, zeta = model.step(eta, q, zeta, tau, dt, substeps=4)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uvms-gym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="model summary and a short simulation")
    p.add_argument("--preset", default="paper-planar")
    p.add_argument("--seconds", type=float, default=5.0)
    p.set_defaults(func=demo)
    from uvms_gym import bench

    bench.add_parser(sub)
    from uvms_gym import paper

    paper.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))
