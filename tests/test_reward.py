"""The default reward cannot be gamed: with the same seeds, in every action mode, uniform
random actions, saturated constant actions and (in torque mode) doing nothing all score
below the paper's controller, and every step's reward lies in [0, 1], so that ending an
episode early never pays."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uvms_gym  # noqa: F401
from uvms_gym.policies import SMCPolicy

N = 16
SEED = 4321


def episode_returns(mode: str, policy: str) -> tuple[np.ndarray, np.ndarray]:
    """Return and termination flag of N seeded episodes (one per env) under ``policy``."""
    env = gym.make_vec(
        "UVMS-v0",
        num_envs=N,
        action_mode=mode,
        controller=mode == "torque",
        autoreset_mode="SameStep",
    )
    obs, _ = env.reset(seed=SEED)
    na = env.single_action_space.shape[0]
    rng = np.random.default_rng(7)
    smc = SMCPolicy(env)
    done = np.zeros(N, bool)
    ret = np.zeros(N)
    terminated = np.zeros(N, bool)
    while not done.all():
        if policy == "controller":
            action, _ = smc.predict(obs)
        elif policy == "random":
            action = rng.uniform(-1, 1, (N, na)).astype(np.float32)
        elif policy == "zero":
            action = np.zeros((N, na), np.float32)
        else:
            action = np.full((N, na), 1.0 if policy == "plus" else -1.0, np.float32)
        obs, reward, te, tr, _ = env.step(action)
        assert np.all((reward >= 0) & (reward <= 1)), "every step's reward is in [0, 1]"
        live = ~done
        ret[live] += reward[live]
        terminated |= live & te
        done |= te | tr
    return ret, terminated


@pytest.mark.parametrize("mode", ["torque", "residual", "nullspace"])
def test_no_policy_that_games_the_reward_beats_the_controller(mode):
    base, base_terminated = episode_returns(mode, "controller")
    assert not base_terminated.any(), "the paper's controller completes every episode"
    others = ["random", "plus", "minus"] + (["zero"] if mode == "torque" else [])
    for policy in others:
        ret, _ = episode_returns(mode, policy)
        assert ret.mean() < base.mean(), f"{mode}/{policy}: {ret.mean():.1f} >= {base.mean():.1f}"


def test_termination_cost_is_charged_on_the_terminating_step_only():
    """Saturated torques drive the same seeded episodes to a termination; with a
    termination cost the rewards are the same except that step's, which is less by the
    cost."""
    rewards = {}
    for cost in (0.0, 7.5):
        env = gym.make("UVMS-v0", termination_cost=cost)
        env.reset(seed=SEED)
        action = np.ones(env.action_space.shape, np.float32)
        seen = []
        for _ in range(500):
            _, r, te, tr, _ = env.step(action)
            seen.append((r, te))
            if te or tr:
                break
        rewards[cost] = seen
    free, charged = rewards[0.0], rewards[7.5]
    assert len(free) == len(charged) and free[-1][1], "the saturated episode terminates"
    for (a, _), (b, _) in zip(free[:-1], charged[:-1], strict=True):
        assert a == b
    assert charged[-1][0] == pytest.approx(free[-1][0] - 7.5, abs=1e-12)
    # The same in a vector env that resets in the same step: the charged reward survives
    # the reset, once.
    vec = {}
    for cost in (0.0, 7.5):
        env = gym.make_vec("UVMS-v0", num_envs=2, termination_cost=cost, autoreset_mode="SameStep")
        env.reset(seed=SEED)
        action = np.ones((2, *env.single_action_space.shape), np.float32)
        vec[cost] = [env.step(action)[1:3] for _ in range(len(free))]
    for (r0, te0), (r1, te1) in zip(vec[0.0], vec[7.5], strict=True):
        np.testing.assert_array_equal(te0, te1)
        np.testing.assert_allclose(r1, r0 - 7.5 * te0, rtol=0, atol=1e-12)
    assert any(te.any() for _, te in vec[0.0]), "a vector env terminates too"
    with pytest.raises(ValueError, match="termination_cost"):
        gym.make("UVMS-v0", termination_cost=-1.0)
