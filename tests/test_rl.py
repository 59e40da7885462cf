"""The learned-control tooling: train -> export -> load -> compare, compare's paired
statistics, the same episodes for every policy, rl-zoo3 on the shipped hyperparameters,
and a short PPO run that must learn."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym  # noqa: F401
from uvms_gym import compare, evaluation, policies, train

ROOT = Path(__file__).resolve().parent.parent
SHORT = ["episode_seconds=1.0"]


def train_args(run_dir: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    train.add_parser(sub)
    return parser.parse_args(["train", "--run-dir", str(run_dir), "--no-progress", *extra])


def compare_args(out: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    compare.add_parser(sub)
    return parser.parse_args(["compare", "--out", str(out), "--no-progress", *extra])


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "ppo-residual"
    args = train_args(
        run_dir,
        "--mode",
        "residual",
        "--timesteps",
        "2048",
        "--hyperparams",
        "n_envs=4",
        "n_steps=128",
        "batch_size=128",
        "n_epochs=1",
        "--eval-episodes",
        "4",
        "--eval-freq",
        "1024",
        "--checkpoint-freq",
        "1024",
        "--env-kwargs",
        *SHORT,
    )
    train.train(args)
    return run_dir


def test_training_run_folder_records_how_it_was_made(tiny_run):
    for name in ("command.txt", "args.yml", "config.yml", "meta.json", "eval.csv", "model.zip"):
        assert (tiny_run / name).is_file(), name
    assert (tiny_run / "best" / "model.zip").is_file()
    assert (tiny_run / "vecnormalize.pkl").is_file()
    assert sorted(p.name for p in (tiny_run / "checkpoints").iterdir()) == [
        "model_1024_steps.zip",
        "model_2048_steps.zip",
        "model_vecnormalize_1024_steps.pkl",
        "model_vecnormalize_2048_steps.pkl",
    ]
    meta = json.loads((tiny_run / "meta.json").read_text())
    assert meta["timesteps"] == 2048 and meta["seed"] == 0
    assert meta["env_kwargs"]["action_mode"] == "residual"
    (cmd,) = meta["commands"]
    assert "--mode residual" in cmd["command"]
    assert cmd["versions"]["uvms_gym"] == uvms_gym.__version__
    assert "commit" in cmd["source"]
    rows = (tiny_run / "eval.csv").read_text().splitlines()
    assert rows[0].startswith("timesteps,") and len(rows) == 3  # 1024, then the final one


def test_exported_policy_acts_as_the_trained_model(tiny_run):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    policy = policies.load(tiny_run)
    assert policy.env_kwargs["action_mode"] == "residual"
    # The run's policy is its best by held-out return (kept in best/).
    assert policy.metadata["exported"]["policy"] == "best"
    best = json.loads((tiny_run / "meta.json").read_text())["best"]
    assert policy.metadata["exported"]["timesteps"] == best["timesteps"]
    env = train.make_env("UVMS-v0", 2, policy.env_kwargs, 0, 1, None)
    vecnorm = VecNormalize.load(str(tiny_run / "best" / "vecnormalize.pkl"), env)
    model = PPO.load(tiny_run / "best" / "model.zip", device="cpu")
    rng = np.random.default_rng(0)
    obs = rng.normal(0, 1, (50, policy.obs_dim)).astype(np.float32) * vecnorm.obs_rms.var**0.5
    want, _ = model.predict(vecnorm.normalize_obs(obs), deterministic=True)
    got, _ = policy.predict(obs)
    np.testing.assert_allclose(got, want, atol=1e-5)
    # Deterministic, and one observation works too.
    np.testing.assert_array_equal(policy.predict(obs)[0], got)
    np.testing.assert_array_equal(policy.predict(obs[3])[0], got[3])
    with pytest.raises(ValueError, match="observation: expected shape"):
        policy.predict(obs[:, :5])


def test_resume_continues_from_the_checkpoint(tiny_run, tmp_path):
    import shutil

    run = tmp_path / "resumed"
    shutil.copytree(tiny_run, run)
    train.train(train_args(run, "--resume", str(run), "--timesteps", "3072"))
    meta = json.loads((run / "meta.json").read_text())
    assert meta["timesteps"] == 3072
    assert len(meta["commands"]) == 2 and "--resume" in meta["commands"][1]["command"]


def test_init_from_starts_a_new_run_from_the_parents_best_model(tiny_run, tmp_path):
    """Fine-tuning: the new run's first weights and normalisation are the parent's best
    ones, its own steps and evaluations count from 0, and meta.json names the parent."""
    import pickle

    import torch
    from stable_baselines3 import PPO

    small = ["--hyperparams", "n_envs=4", "n_steps=128", "batch_size=128", "n_epochs=1"]
    common = ["--mode", "residual", "--init-from", str(tiny_run), "--eval-episodes", "2"]
    kwargs = ["--env-kwargs", *SHORT, "w_energy=1.0"]
    # No steps: exactly the parent's weights, and its statistics continued.
    start = tmp_path / "start"
    train.train(train_args(start, *common, "--timesteps", "0", *small, *kwargs))
    meta = json.loads((start / "meta.json").read_text())
    assert meta["init_from"]["run"] == str(tiny_run) and meta["init_from"]["timesteps"] > 0
    assert meta["env_kwargs"]["w_energy"] == 1.0
    parent = PPO.load(tiny_run / "best" / "model.zip")
    child = PPO.load(start / "model.zip")
    for a, b in zip(parent.policy.parameters(), child.policy.parameters(), strict=True):
        assert torch.equal(a, b)
    with open(tiny_run / "best" / "vecnormalize.pkl", "rb") as f:
        vn_parent = pickle.load(f)
    with open(start / "vecnormalize.pkl", "rb") as f:
        vn_child = pickle.load(f)
    # learn() folds in its first reset only.
    assert vn_child.obs_rms.count == vn_parent.obs_rms.count + 4
    # Some steps: counted and evaluated on the new run's own schedule.
    tuned = tmp_path / "tuned"
    train.train(
        train_args(tuned, *common, "--timesteps", "1024", "--eval-freq", "512", *small, *kwargs)
    )
    meta = json.loads((tuned / "meta.json").read_text())
    assert meta["timesteps"] == 1024
    rows = (tuned / "eval.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [512, 1024]
    with pytest.raises(SystemExit, match="--resume and --init-from"):
        train.train(train_args(start, "--resume", str(start), "--init-from", str(tiny_run)))


def test_same_seeds_give_every_mode_the_same_episodes():
    seeds = [7, 123456, 2**40 + 3]
    draws = []
    for kwargs in (
        {"action_mode": "torque"},
        {"action_mode": "residual"},
        {"action_mode": "nullspace", "controller_index": "han"},
    ):
        env = gym.make_vec("UVMS-v0", num_envs=3, **kwargs)
        env.reset(seed=seeds)
        draws.append([env.unwrapped.batch.episode(i) for i in range(3)])
    for other in draws[1:]:
        for a, b in zip(draws[0], other, strict=True):
            for key in a:
                np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), key)


def test_compare_strips_training_only_kwargs():
    trained = {
        "action_mode": "torque",
        "controller_index": "han",
        "jl_buffer": 0.6,
        "w_jl": 0.5,
        "start_joint_fraction": 0.95,
        "payload_range": [5.0, 10.0],
    }
    assert compare.acting_kwargs(trained) == {"action_mode": "torque", "controller_index": "han"}
    # The held-out evaluations of a run drop the spread but keep its reward.
    assert train.target_task(trained) == {
        "action_mode": "torque",
        "controller_index": "han",
        "jl_buffer": 0.6,
        "w_jl": 0.5,
    }
    # Every stripped key is a real env setting.
    env = gym.make("UVMS-v0", **{k: trained[k] for k in compare.TRAINING_KEYS & trained.keys()})
    env.close()


def recompute(ref: list[dict], other: list[dict]) -> dict[str, float]:
    """The paired statistics of compare, from the per-episode records alone."""
    both = [
        k
        for k, (a, b) in enumerate(zip(ref, other, strict=True))
        if not a["terminated"] and not b["terminated"]
    ]
    e_ref = np.array([ref[k]["energy"] for k in both])
    e_oth = np.array([other[k]["energy"] for k in both])
    d_rms = np.array([other[k]["tip_rms"] - ref[k]["tip_rms"] for k in both])
    rng = np.random.default_rng(compare.BOOTSTRAP_SEED)
    idx = rng.integers(0, len(both), size=(compare.RESAMPLES, len(both)))
    boots = e_oth[idx].sum(1) / e_ref[idx].sum(1) - 1
    lo, hi = np.quantile(boots, [0.025, 0.975])
    return {
        "paired": len(both),
        "energy": e_oth.sum() / e_ref.sum() - 1,
        "energy_lo": lo,
        "energy_hi": hi,
        "tip_rms": d_rms.mean(),
    }


def test_compare_statistics_recomputed_from_the_episodes(tiny_run, tmp_path):
    args = compare_args(
        tmp_path / "a",
        "--policies",
        f"smc,smc-horizontal,smc-ik,{tiny_run}",
        "--episodes",
        "12",
        "--env-kwargs",
        *SHORT,
    )
    report = compare.compare(args)
    saved = json.loads((tmp_path / "a" / "compare.json").read_text())
    assert set(saved["policies"]) == {"smc", "smc-horizontal", "smc-ik", tiny_run.name}
    ref = saved["policies"]["smc"]["episodes"]
    assert [e["seed"] for e in ref] == [train.COMPARE_SEED + k for k in range(12)]
    for name, p in saved["policies"].items():
        if name == "smc":
            continue
        d = p["vs_reference"]
        want = recompute(ref, p["episodes"])
        assert d["paired_episodes"] == want["paired"]
        assert d["energy_relative"][0] == pytest.approx(want["energy"], rel=1e-12)
        assert d["energy_relative"][1] == pytest.approx(want["energy_lo"], rel=1e-12)
        assert d["energy_relative"][2] == pytest.approx(want["energy_hi"], rel=1e-12)
        assert d["tip_rms_difference"][0] == pytest.approx(want["tip_rms"], rel=1e-12, abs=1e-15)
        lo, est, hi = d["energy_relative"][1], d["energy_relative"][0], d["energy_relative"][2]
        assert lo <= est <= hi
        # Summaries are means over the completed episodes.
        done = [e for e in p["episodes"] if not e["terminated"]]
        assert p["summary"]["energy"] == pytest.approx(np.mean([e["energy"] for e in done]))
        assert p["summary"]["terminated"] == len(p["episodes"]) - len(done)
    for fig in ("energy_vs_tracking.png", "energy_bars.png", "episode.png", "learning_curves.png"):
        assert (tmp_path / "a" / fig).is_file(), fig
    # The same command gives the same numbers.
    again = compare.compare(compare_args(tmp_path / "b", *sys_args(args)))
    assert json.dumps(again["policies"], default=float) == json.dumps(
        report["policies"], default=float
    )


def sys_args(args: argparse.Namespace) -> list[str]:
    return [
        "--policies",
        args.policies,
        "--episodes",
        str(args.episodes),
        "--env-kwargs",
        *args.env_kwargs,
        "--no-figures",
    ]


def test_evaluation_counts_terminations_and_their_reasons():
    # IK only has no null-space motion, so no joint-limit buffer: some default episodes
    # end at a joint limit; the paper's controller completes them.
    seeds = [train.COMPARE_SEED + k for k in range(32)]
    ik, _ = evaluation.run_episodes(
        policies.baseline("smc-ik"), seeds, {"action_mode": "residual", "controller_index": "ik"}
    )
    smc, _ = evaluation.run_episodes(
        policies.baseline("smc"), seeds, policies.BASELINES["smc"].env_kwargs
    )
    assert not any(e.terminated for e in smc)
    assert all(e.success for e in smc)
    assert any(e.reason == "joint_limit" for e in ik)
    for e in ik:
        assert e.terminated == (e.reason != "") and (e.steps < 500) == e.terminated


def test_rl_zoo3_trains_with_the_shipped_hyperparameters(tmp_path):
    conf = ROOT / "uvms_gym" / "hyperparams" / "ppo-torque.yml"
    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "UVMS-v0",
        "--gym-packages", "uvms_gym", "--conf-file", str(conf), "-n", "256",
        "-params", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1",
        "--eval-freq", "-1", "-f", str(tmp_path), "--seed", "3",
    ]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    assert (tmp_path / "ppo" / "UVMS-v0_1" / "UVMS-v0.zip").is_file()
    assert (tmp_path / "ppo" / "UVMS-v0_1" / "UVMS-v0" / "vecnormalize.pkl").is_file()


def test_ppo_learns_an_easy_variant(tmp_path):
    """Holding the tip still in 2 s episodes: 150k steps of PPO must raise the held-out
    return clearly above its first evaluation and end no more episodes than then (both
    measured on the same 32 held-out episodes). It can fail: a policy that does not learn
    stays near the first value."""
    run = tmp_path / "easy"
    train.train(
        train_args(
            run,
            "--mode",
            "torque",
            "--seed",
            "1",
            "--timesteps",
            "150000",
            "--hyperparams",
            "n_envs=32",
            "n_steps=64",
            "batch_size=512",
            "n_epochs=5",
            "policy_kwargs='dict(net_arch=[64, 64], log_std_init=-1.0)'",
            "--eval-episodes",
            "32",
            "--eval-freq",
            "25000",
            "--checkpoint-freq",
            "1e9",
            "--env-kwargs",
            "episode_seconds=2.0",
            "dx_range=[0.0,0.0]",
            "dz_range=[0.0,0.0]",
            "dpitch_range=[0.0,0.0]",
            "payload_range=[0.0,0.0]",
        )  # fmt: skip
    )
    import csv

    rows = list(csv.DictReader((run / "eval.csv").open()))
    first, last = rows[0], rows[-1]
    assert float(last["return"]) > float(first["return"]) + 3.0, rows
    assert int(last["terminated"]) <= int(first["terminated"]), rows
