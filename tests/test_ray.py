"""Ray (issue 15, part 4) on a local Ray instance: RLlib's PPO on the native batch (two
iterations), a pickled env shipped to a Ray task, and a two-trial ``uvms-gym sweep``
(train + compare as Ray Tune trials) whose results come back into one report."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

ray = pytest.importorskip("ray")
pytest.importorskip("ray.rllib")

from uvms_gym import cli  # noqa: E402
from uvms_gym import ray as uvms_ray  # noqa: E402
from uvms_gym.vector_env import UVMSVectorEnv  # noqa: E402

SHORT = {"episode_seconds": 0.5}


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_make_env_gives_the_native_batch_or_a_single_env():
    vec = uvms_ray.make_env({"env_id": "UVMS-v0", "num_envs": 7, "action_mode": "residual"})
    assert isinstance(vec.unwrapped, UVMSVectorEnv) and vec.num_envs == 7
    assert vec.unwrapped.batch.num_envs == 7
    single = uvms_ray.make_env({"env_id": "UVMS6DOF-v0"})
    assert isinstance(single, gym.Env) and single.spec.id == "UVMS6DOF-v0"
    with pytest.raises(ValueError, match="num_envs"):
        uvms_ray.ppo_config(num_envs=0)


def test_rllib_ppo_runs_two_iterations_on_the_native_batch(local_ray):
    config = uvms_ray.ppo_config(num_envs=16, action_mode="residual", **SHORT).training(
        train_batch_size_per_learner=512, minibatch_size=128, num_epochs=1
    )
    # The shipped PPO file's settings are carried over, as SB3's PPO has them.
    assert config.lr == pytest.approx(3e-4) and config.lambda_ == pytest.approx(0.95)
    assert config.use_kl_loss is False and config.vf_loss_coeff == pytest.approx(0.5)
    assert config.model_config["fcnet_hiddens"] == [256, 256]
    assert config.env_config["action_mode"] == "residual"
    torque = uvms_ray.ppo_config(action_mode="torque")
    assert torque.num_envs_per_env_runner == 128  # the file's n_envs
    assert torque.env_config["jl_buffer"] == 0.6  # the file's env_kwargs
    algo = config.build_algo()
    try:
        env = algo.env_runner.env
        # One native batch of num_envs_per_env_runner environments, not SyncVectorEnv.
        assert isinstance(env.unwrapped, UVMSVectorEnv)
        assert env.unwrapped.batch.num_envs == 16
        sampled = []
        for _ in range(2):
            result = algo.train()
            sampled.append(result["num_env_steps_sampled_lifetime"])
        assert sampled[0] >= 512 and sampled[1] >= sampled[0] + 512
        losses = result["learners"]["default_policy"]
        assert np.isfinite(losses["total_loss"])
    finally:
        algo.stop()


def test_rllib_single_env_route_is_sync_vector_env():
    config = uvms_ray.ppo_config(num_envs=3, native=False, hyperparams=False)
    assert config.gym_env_vectorize_mode == "sync"
    env = gym.make_vec(
        "UVMS-v0", num_envs=3, vectorization_mode=config.gym_env_vectorize_mode, num_threads=1
    )
    assert isinstance(env, gym.vector.SyncVectorEnv)


def test_a_pickled_env_steps_in_a_ray_task(local_ray):
    env = gym.make_vec(
        "UVMS-v0", num_envs=4, action_mode="nullspace", vectorization_mode="vector_entry_point"
    )
    env.reset(seed=3)
    action = np.full(env.action_space.shape, 0.2, np.float32)
    env.step(action)

    @ray.remote
    def step_there(e, a):
        return e.step(a)[:2]

    obs, reward = ray.get(step_there.remote(env, action))
    here_obs, here_reward = env.step(action)[:2]
    assert np.array_equal(obs, here_obs) and np.array_equal(reward, here_reward)


def test_a_two_trial_sweep_collects_one_report(local_ray, tmp_path):
    out = tmp_path / "sweep"
    argv = [
        "sweep",
        "--seeds",
        "0,1",
        "--modes",
        "residual",
        "--episodes",
        "6",
        "--baselines",
        "smc",
        "--out",
        str(out),
        "--no-progress",
        "--",
        "--timesteps",
        "512",
        "--eval-freq",
        "512",
        "--eval-episodes",
        "2",
        "--hyperparams",
        "n_envs=4",
        "n_steps=128",
        "batch_size=128",
        "n_epochs=1",
        "--env-kwargs",
        "episode_seconds=0.5",
    ]
    with pytest.raises(SystemExit):  # a bad train option fails before any trial
        cli.main([*argv, "--no-such-option"])
    assert cli.main(argv) == 0
    for seed in (0, 1):
        run = out / "runs" / f"ppo-residual-s{seed}"
        assert (run / "policy.npz").is_file() and (run / "eval.csv").is_file()
        meta = json.loads((run / "meta.json").read_text())
        assert meta["seed"] == seed and meta["timesteps"] == 512
        assert not (run / "checkpoints").exists()  # left on the trial's node
    report = json.loads((out / "compare" / "compare.json").read_text())
    assert list(report["policies"]) == ["smc", "ppo-residual-s0", "ppo-residual-s1"]
    assert all(len(p["episodes"]) == 6 for p in report["policies"].values())
    record = json.loads((out / "sweep.json").read_text())
    assert sorted(t["run"] for t in record["trials"]) == ["ppo-residual-s0", "ppo-residual-s1"]
    assert (
        record["command"].startswith("uvms-gym sweep")
        and "-- --timesteps 512" in (record["command"])
    )
