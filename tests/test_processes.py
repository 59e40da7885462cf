"""Environments across processes: an env made before ``fork`` works in the child (its
thread pool is rebuilt there on first use), with every start method, and in SB3's
``SubprocVecEnv`` with a pre-built model (models pickle as their exact description).

Every child is waited for with a deadline, so a regression fails instead of hanging."""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import time

import gymnasium as gym
import numpy as np
import pytest

from uvms_gym import Model

DEADLINE = 60.0
posix_only = pytest.mark.skipif(sys.platform == "win32", reason="fork is POSIX only")


def _steps(env, n=5, seed=1):
    env.reset(seed=seed)
    a = np.zeros((env.num_envs, env.single_action_space.shape[0]), np.float32)
    for _ in range(n):
        obs, reward, *_ = env.step(a)
    return obs, reward


@posix_only
@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("mode", ["torque", "residual"])
def test_an_env_made_before_fork_works_in_the_child(threads, mode):
    env = gym.make_vec("UVMS-v0", num_envs=64, num_threads=threads, action_mode=mode)
    expected, _ = _steps(env)  # the pool's threads are running in the parent now
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: same results as the parent, through its own pool
        try:
            obs, _ = _steps(env)
            os.write(w, b"same" if np.array_equal(obs, expected) else b"diff")
        finally:
            os._exit(0)
    os.close(w)
    start = time.time()
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.time() - start > DEADLINE:
            os.kill(pid, 9)
            os.waitpid(pid, 0)
            pytest.fail(f"the child hung (threads {threads}, {mode})")
        time.sleep(0.02)
    assert os.read(r, 4) == b"same"
    os.close(r)
    obs, _ = _steps(env)  # and the parent still works
    np.testing.assert_array_equal(obs, expected)


def _child(queue, env):
    obs, _ = _steps(env) if env is not None else _steps(gym.make_vec("UVMS-v0", num_envs=8))
    queue.put(obs)


@pytest.mark.parametrize("method", ["fork", "forkserver", "spawn"])
def test_every_start_method(method):
    if method not in mp.get_all_start_methods():
        pytest.skip(f"no {method} here")
    ctx = mp.get_context(method)
    parent = gym.make_vec("UVMS-v0", num_envs=8, num_threads=2)
    expected, _ = _steps(parent)
    queue = ctx.Queue()
    # fork inherits the env itself; the others start fresh and build their own.
    p = ctx.Process(target=_child, args=(queue, parent if method == "fork" else None))
    p.start()
    try:
        obs = queue.get(timeout=DEADLINE)
    finally:
        p.join(DEADLINE)
        if p.is_alive():
            p.kill()
    assert p.exitcode == 0
    np.testing.assert_array_equal(obs, expected)


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_sb3_subprocvecenv_with_a_prebuilt_model(method):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    model = Model.preset("paper-planar").with_payload(2.0)
    venv = make_vec_env(
        "UVMS-v0",
        n_envs=2,
        seed=3,
        env_kwargs={"model": model},
        vec_env_cls=SubprocVecEnv,
        vec_env_kwargs={"start_method": method},
    )
    try:
        obs = venv.reset()
        for _ in range(3):
            obs, reward, done, info = venv.step(np.zeros((2, 7), np.float32))
        assert obs.shape == (2, venv.observation_space.shape[0]) and np.all(np.isfinite(obs))
        # The model reached the workers exactly (it was pickled with the env factory).
        assert [m.to_toml() for m in venv.get_attr("model")] == [model.to_toml()] * 2
    finally:
        venv.close()
