"""Command line: ``python -m uvms_gym demo`` (or ``uvms-gym demo``)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from uvms_gym import Model


def demo(args: argparse.Namespace) -> int:
    """The main job: the shipped learned policies against the paper's controller and its
    hand-designed variants on the same seeded episodes (``uvms-gym compare``), then one
    episode of the paper's task with the paper's controller, written as a GIF."""
    from uvms_gym import compare, policies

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
    tip, rot = model.end_effector(eta0, q0)
    cg, cb = model.centers(eta0, q0)
    print(f"  start: q = {np.degrees(q0).round(1)} deg, tip at {tip.round(3)} m (earth, NED)")
    print(f"  r_CG - r_CB = {(cg - cb).round(4)} m")
    print(f"  M(q) eigenvalues: {np.linalg.eigvalsh(model.mass_matrix(eta0, q0)).round(3)}")

    if args.preset == "paper-planar":
        names = ["smc", "smc-horizontal", "smc-han", "smc-ik", "smc-torque", *policies.SHIPPED]
        # The shipped torque-mode policies (the three training seeds) once more, inside the
        # joint-limit shield.
        torque = [
            n for n in policies.SHIPPED if policies.load(n).env_kwargs["action_mode"] == "torque"
        ]
        names += [n + policies.SHIELD_SUFFIX for n in torque]
        print(
            f"\n  Learned policies against the paper's controller: {len(names)} policies on "
            f"the same {args.episodes} seeded episodes of UVMS-v0 (uvms-gym compare)\n"
        )
        parser = argparse.ArgumentParser()
        compare.add_parser(parser.add_subparsers())
        cargs = parser.parse_args(
            [
                "compare",
                "--policies",
                ",".join(names),
                "--episodes",
                str(args.episodes),
                "--out",
                str(Path(args.out) / "compare"),
            ]
        )
        compare.compare(cargs)
    episode(args)
    return 0


def episode(args: argparse.Namespace) -> None:
    """The paper's task in UVMS-v0, driven by the paper's controller (residual mode, zero
    residual), with the 10 kg object it does not know; writes a GIF of the episode."""
    import gymnasium as gym

    from uvms_gym.policies import SMCPolicy
    from uvms_gym.render import save_video

    env_id = "UVMS-v0" if args.preset == "paper-planar" else "UVMS6DOF-v0"
    task = {
        "dx_range": [3.0, 3.0],
        "dz_range": [2.0, 2.0],
        "dpitch_range": [np.radians(20.0)] * 2,
        "duration_range": [6.0, 6.0],
        "payload_range": [10.0, 10.0],
        "episode_seconds": args.seconds,
    }
    env = gym.make(env_id, action_mode="residual", render_mode="rgb_array", **task)
    policy = SMCPolicy(env)
    obs, _ = env.reset(seed=0)
    print(
        f"\n  {env_id}: the paper's task (tip 3 m forward, 2 m down, +20 deg in 6 s) with an"
        " unknown 10 kg object,\n  from the env's random start (seed 0), driven by the"
        " paper's SMC + redundancy resolution\n  (action_mode='residual', zero residual):"
    )
    print("     t [s]  tip error [mm]  pitch [deg]  energy so far [J]  reward")
    frames, energy, total = [env.render()], 0.0, 0.0
    steps = int(round(args.seconds / 0.02))
    for k in range(1, steps + 1):
        action, _ = policy.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        energy += info["energy"]
        total += reward
        if k % 5 == 0:
            frames.append(env.render())
        if k % 50 == 0 or terminated or truncated:
            pitch = np.degrees(obs[2] if env_id == "UVMS-v0" else obs[4])
            print(
                f"    {info['time']:5.1f}  {1000 * info['tip_error']:14.2f}  {pitch:11.2f}"
                f"  {energy:17.0f}  {reward:7.3f}"
            )
        if terminated or truncated:
            break
    print(f"  return {total:.2f}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = save_video(frames, out / "demo.gif", fps=10)
    print(f"  wrote {path} ({len(frames)} frames, every 0.1 s)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="uvms-gym", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("demo", help="the main job: learned policies against the paper's controller")
    p.add_argument("--preset", default="paper-planar")
    p.add_argument("--episodes", type=int, default=256, help="paired episodes to compare")
    p.add_argument("--seconds", type=float, default=8.0, help="length of the GIF's episode")
    p.add_argument("--out", default="out", help="folder for compare/ and demo.gif")
    p.set_defaults(func=demo)
    from uvms_gym import bench

    bench.add_parser(sub)
    from uvms_gym import paper

    paper.add_parser(sub)
    from uvms_gym import compare, train

    train.add_parser(sub)
    train.add_export_parser(sub)
    compare.add_parser(sub)
    from uvms_gym import ray as uvms_ray  # imports Ray only when a sweep runs

    uvms_ray.add_parser(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))
