"""Saving and restoring an env's full state (issue 15, part 1): `get_state` / `set_state`
in-process, and pickling (`pickle`, `copy.deepcopy`, cloudpickle, another process) of the
single env, the vector env and the SB3 adapter. A restored env continues bit-identically,
through autoresets and in every action mode, also in a second env made with the same
arguments; mismatches and damaged bytes are errors naming `state`."""

from __future__ import annotations

import copy
import multiprocessing as mp
import pickle

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest

import uvms_gym
from uvms_gym import _core


def rollout(env, actions):
    return [env.step(a) for a in actions]


def same(a, b) -> bool:
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x[:4], y[:4], strict=True):
            if not np.array_equal(u, v):
                return False
        for k in x[4]:
            if not np.array_equal(x[4][k], y[4][k]):
                return False
    return True


@pytest.mark.parametrize("mode", ["torque", "residual", "nullspace"])
def test_vector_env_continues_bit_identically(mode):
    kw = dict(
        num_envs=6, action_mode=mode, episode_seconds=0.5, vectorization_mode="vector_entry_point"
    )
    env = gym.make_vec("UVMS-v0", **kw)
    env.reset(seed=11)
    rng = np.random.default_rng(3)
    acts = [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(90)]
    rollout(env, acts[:30])
    state = env.unwrapped.get_state()
    first = rollout(env, acts[30:])
    assert sum(int(s[2].sum() + s[3].sum()) for s in first) > 0  # episodes ended and reset
    env.unwrapped.set_state(state)
    assert same(rollout(env, acts[30:]), first)
    # A second env with the same arguments takes the state too.
    other = gym.make_vec("UVMS-v0", **kw)
    other.reset(seed=99)
    other.unwrapped.set_state(state)
    assert same(rollout(other, acts[30:]), first)


def test_single_env_continues_bit_identically():
    env = gym.make("UVMS6DOF-v0", action_mode="residual")
    env.reset(seed=5)
    acts = [np.full(env.action_space.shape, 0.1 * k % 1, np.float32) for k in range(40)]
    rollout(env, acts[:10])
    state = env.unwrapped.get_state()
    first = rollout(env, acts[10:])
    env.unwrapped.set_state(state)
    assert same(rollout(env, acts[10:]), first)


def test_mismatched_states_are_errors():
    a = gym.make_vec(
        "UVMS-v0", num_envs=4, action_mode="residual", vectorization_mode="vector_entry_point"
    )
    b = gym.make_vec(
        "UVMS-v0", num_envs=5, action_mode="residual", vectorization_mode="vector_entry_point"
    )
    c = gym.make_vec(
        "UVMS-v0", num_envs=4, action_mode="torque", vectorization_mode="vector_entry_point"
    )
    a.reset(seed=0)
    state = a.unwrapped.get_state()
    for other in (b, c):
        with pytest.raises(ValueError, match="state: saved from 4 envs"):
            other.unwrapped.set_state(state)
    with pytest.raises(TypeError, match="state: expected an EnvState"):
        a.unwrapped.set_state("nonsense")


COPIERS = {
    "pickle": lambda e: pickle.loads(pickle.dumps(e)),
    "deepcopy": copy.deepcopy,
    "cloudpickle": lambda e: cloudpickle.loads(cloudpickle.dumps(e)),
}


@pytest.mark.parametrize("mode", ["torque", "residual", "nullspace"])
@pytest.mark.parametrize("how", sorted(COPIERS))
def test_a_pickled_vector_env_continues_bit_identically(mode, how):
    env = gym.make_vec(
        "UVMS-v0",
        num_envs=5,
        action_mode=mode,
        episode_seconds=0.4,
        obs_noise=0.01,
        randomize_hydrodynamics=True,
        vectorization_mode="vector_entry_point",
    )
    env.reset(seed=21)
    rng = np.random.default_rng(4)
    acts = [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(60)]
    rollout(env, acts[:25])
    twin = COPIERS[how](env)
    assert twin is not env and twin.unwrapped.batch is not env.unwrapped.batch
    first = rollout(env, acts[25:])
    assert sum(int(s[2].sum() + s[3].sum()) for s in first) > 0  # autoresets in the run
    assert same(rollout(twin, acts[25:]), first)
    # The shared all-True info mask stays read-only in the copy.
    assert not twin.unwrapped._all.flags.writeable
    # Unseeded resets draw from the pickled RNG state too.
    assert np.array_equal(env.reset()[0], twin.reset()[0])


def test_a_pickled_single_env_continues_bit_identically():
    env = gym.make("UVMS-v0", action_mode="nullspace", episode_seconds=0.3)
    env.reset(seed=8)
    acts = [np.full(env.action_space.shape, 0.3 * np.sin(k), np.float32) for k in range(50)]
    rollout(env, acts[:10])
    twin = pickle.loads(pickle.dumps(env))
    assert twin.spec is not None and twin.spec.id == "UVMS-v0"
    # The wrappers' checks are kept: stepping a twin after its episode ended still works
    # through the same reset rules.
    a, b = [], []
    for act in acts[10:]:
        for e, out in ((env, a), (twin, b)):
            r = e.step(act)
            out.append(r)
            if r[2] or r[3]:
                e.reset()
    assert same(a, b)
    # A model from a file travels as its description: the twin of an env of an edited
    # model is of that model.
    m = uvms_gym.Model.preset("paper-planar").with_payload(2.0)
    e2 = gym.make("UVMS-v0", model=m)
    e2.reset(seed=1)
    assert pickle.loads(pickle.dumps(e2)).unwrapped.model.to_toml() == m.to_toml()


def test_the_sb3_adapter_pickles():
    from uvms_gym.sb3 import UVMSVecEnv

    env = UVMSVecEnv(4, action_mode="residual", episode_seconds=0.3)
    env.seed(3)
    env.reset()
    acts = np.random.default_rng(0).uniform(-1, 1, (40, 4, env.action_space.shape[0]))
    for a in acts[:10]:
        env.step(a.astype(np.float32))
    twin = cloudpickle.loads(cloudpickle.dumps(env))
    for a in acts[10:]:
        o1, r1, d1, i1 = env.step(a.astype(np.float32))
        o2, r2, d2, i2 = twin.step(a.astype(np.float32))
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        for x, y in zip(i1, i2, strict=True):
            assert x.keys() == y.keys()
            if "terminal_observation" in x:
                assert np.array_equal(x["terminal_observation"], y["terminal_observation"])


def _continue_in_child(queue, payload, acts):
    env = pickle.loads(payload)
    queue.put([env.step(a)[:2] for a in acts])


@pytest.mark.parametrize("method", ["spawn", "forkserver"])
def test_an_env_state_travels_to_another_process(method):
    env = gym.make_vec(
        "UVMS6DOF-v0", num_envs=2, action_mode="residual", vectorization_mode="vector_entry_point"
    )
    env.reset(seed=2)
    acts = [np.full(env.action_space.shape, 0.05 * k, np.float32) for k in range(12)]
    rollout(env, acts[:4])
    payload = pickle.dumps(env)
    ctx = mp.get_context(method)
    queue = ctx.Queue()
    p = ctx.Process(target=_continue_in_child, args=(queue, payload, acts[4:]))
    p.start()
    theirs = queue.get(timeout=120)
    p.join(timeout=60)
    ours = [env.step(a)[:2] for a in acts[4:]]
    for (o1, r1), (o2, r2) in zip(ours, theirs, strict=True):
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)


def test_state_bytes_are_checked():
    env = gym.make_vec(
        "UVMS-v0", num_envs=3, action_mode="residual", vectorization_mode="vector_entry_point"
    )
    env.reset(seed=0)
    native = env.unwrapped.batch.get_state()
    data = native.to_bytes()
    batch = env.unwrapped.batch
    batch.set_state(_core.BatchState.from_bytes(data))  # its own bytes: fine
    for bad in (data[:-5], data[:40], b"x" * 100):
        with pytest.raises(ValueError, match="state"):
            batch.set_state(_core.BatchState.from_bytes(bad))
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 1
    with pytest.raises(ValueError, match="state: damaged bytes: their checksum"):
        batch.set_state(_core.BatchState.from_bytes(bytes(flipped)))
    with pytest.raises(TypeError, match="data: expected bytes"):
        _core.BatchState.from_bytes("text")
    other = gym.make_vec(
        "UVMS-v0",
        num_envs=3,
        action_mode="residual",
        w_energy=0.5,
        vectorization_mode="vector_entry_point",
    )
    with pytest.raises(ValueError, match="task settings differ"):
        other.unwrapped.batch.set_state(_core.BatchState.from_bytes(data))
