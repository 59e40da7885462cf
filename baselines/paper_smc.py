"""The paper's controller as a step-by-step policy: redundancy resolution + sliding-mode
control (``uvms_gym._core.PaperController``) driving the plant through ``Model.step``.

    python baselines/paper_smc.py --method proposed --payload 10

Runs the paper's Simulation 2 task (the tool moves by dx = 3 m, dz = 2 m and turns by
+20 deg in 6 s, then holds) with a payload the controller does not know, and prints the
tool error, the vehicle pitch and the thruster effort once a second. The native
``uvms_gym._core.run_paper`` runs the same loop without the Python overhead (and is what
``python -m uvms_gym paper`` uses); this script shows the API a policy wrapper or an RL
residual would use.
"""

from __future__ import annotations

import argparse

import numpy as np

from uvms_gym import Model, _core


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="proposed", choices=_core.PAPER_METHODS)
    ap.add_argument("--payload", type=float, default=10.0, help="unknown payload, kg")
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args()

    base = Model.preset("paper-planar")
    plant = base.with_payload(args.payload)
    ctl = _core.PaperController(base, args.method, payload_bound_mass=max(args.payload, 1e-9))
    eta, q, zeta = np.zeros(6), np.radians([20.0, 70.0, -60.0]), np.zeros(6)
    p0, r0 = base.end_effector(eta, q)
    traj = _core.TipTrajectory.line_by(p0, r0, [3.0, 0.0, 2.0], [0.0, np.radians(20.0), 0.0], 6.0)
    ctl.reset(eta, q, traj)
    dt = ctl.control_dt
    effort = 0.0
    print("  t [s]  tool error [mm]  pitch [deg]  int |F|^2 dt [N^2 s]")
    for k in range(int(round(args.seconds / dt)) + 1):
        t = k * dt
        if k % int(round(1.0 / dt)) == 0:
            p, _ = plant.end_effector(eta, q)
            err = np.linalg.norm(p - traj.sample(t)["position"])
            print(f"  {t:5.1f}  {1e3 * err:15.2f}  {np.degrees(eta[4]):11.2f}  {effort:20.4g}")
        u = ctl.act(eta, q, zeta)
        effort += float(np.sum(u["thrust"] ** 2)) * dt
        eta, q, zeta = plant.step(eta, q, zeta, u["tau_applied"], dt)


if __name__ == "__main__":
    main()
