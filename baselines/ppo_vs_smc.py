"""Train PPO on UVMS-v0 and compare it with the paper's controller on the same episodes.

    .venv/bin/python baselines/ppo_vs_smc.py --timesteps 200000 --mode residual

PPO (Stable-Baselines3) learns on the native batch through ``uvms_gym.sb3.UVMSVecEnv``
(observations and rewards normalised by ``VecNormalize``). With ``--mode residual`` (the
default) it learns a residual on top of the paper's SMC + redundancy resolution; with
``--mode torque`` it controls thrusters and joints directly. Both policies are then run on
the same seeded evaluation episodes (the paper's controller = zero residual, or the
``controller=True`` torque-mode SMC policy), and the script prints and writes a Markdown
table: mean return, tip error (RMS over the episode), actuator energy per episode (the
shared actuator-disk + joint-power model) and terminations.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def evaluate(policy, env, episodes: int) -> dict[str, float]:
    """Run ``episodes`` environments of ``env`` (an ``UVMSVecEnv``, one episode each, all
    in parallel) with ``policy.predict``; returns the means over episodes."""
    obs = env.reset()
    n = env.num_envs
    done = np.zeros(n, bool)
    ret, energy, err2, steps, terminated = (np.zeros(n) for _ in range(5))
    while not done.all():
        action, _ = policy.predict(obs, deterministic=True)
        obs, reward, dones, infos = env.step(action)
        live = ~done
        ret[live] += reward[live]
        for i in np.flatnonzero(live):
            energy[i] += infos[i]["energy"]
            err2[i] += infos[i]["tip_error"] ** 2
            steps[i] += 1
            if dones[i]:
                terminated[i] = not infos[i]["TimeLimit.truncated"]
        done |= dones
    return {
        "return": float(ret[:episodes].mean()),
        "tip RMS [mm]": float(1000 * np.sqrt(err2 / np.maximum(steps, 1))[:episodes].mean()),
        "energy [J]": float(energy[:episodes].mean()),
        "terminated": float(terminated[:episodes].mean()),
    }


def run(args: argparse.Namespace) -> str:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from uvms_gym.policies import SMCPolicy
    from uvms_gym.sb3 import UVMSVecEnv

    task = {"action_mode": args.mode, "episode_seconds": args.episode_seconds}
    if args.mode == "torque":
        task["controller"] = True  # so that the SMC policy can act in torque mode
    keys = ["energy", "tip_error"]
    train = VecNormalize(VecMonitor(UVMSVecEnv(args.num_envs, info_keys=keys, **task)))
    model = PPO("MlpPolicy", train, n_steps=256, batch_size=256, seed=args.seed, device="cpu")
    model.learn(total_timesteps=args.timesteps)

    def eval_env():
        env = UVMSVecEnv(args.eval_episodes, info_keys=keys, **task)
        env.seed(10_000 + args.seed)
        return env

    smc_env = eval_env()
    rows = {"paper SMC": evaluate(SMCPolicy(smc_env), smc_env, args.eval_episodes)}
    ppo_env = VecNormalize(eval_env(), training=False, norm_reward=False)
    ppo_env.obs_rms = train.obs_rms
    ppo_env.seed(10_000 + args.seed)
    rows[f"PPO ({args.mode}, {args.timesteps} steps)"] = evaluate(
        model, ppo_env, args.eval_episodes
    )
    cols = list(next(iter(rows.values())))
    lines = [
        f"# PPO vs the paper's controller on UVMS-v0 ({args.mode} mode)",
        "",
        f"{args.eval_episodes} evaluation episodes of {args.episode_seconds} s, same seeds.",
        "",
        "| policy | " + " | ".join(cols) + " |",
        "|---|" + "---:|" * len(cols),
    ]
    for name, r in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{r[c]:.3g}" for c in cols) + " |")
    text = "\n".join(lines) + "\n"
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return text


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", default="residual", choices=["residual", "torque", "nullspace"])
    ap.add_argument("--timesteps", type=int, default=200_000)
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--episode-seconds", type=float, default=10.0)
    ap.add_argument("--eval-episodes", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/ppo_vs_smc.md")
    return ap


if __name__ == "__main__":
    print(run(parser().parse_args()))
