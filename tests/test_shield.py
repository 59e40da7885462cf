"""The joint-limit shield (``uvms_gym.policies.JointLimitShield``): its push, its wrapping of
a shipped policy, and what it does to a policy that drives a joint into its limit."""

from __future__ import annotations

import numpy as np
import pytest

from uvms_gym import policies
from uvms_gym.evaluation import run_episodes
from uvms_gym.vector_env import UVMSVectorEnv


class Constant:
    """A torque-mode policy that always sends ``row``."""

    env_kwargs = {"action_mode": "torque"}

    def __init__(self, row):
        self.row = np.asarray(row, np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation)
        return np.broadcast_to(self.row, obs.shape[:-1] + self.row.shape).copy(), state


def _obs_with(q, qdot):
    env = UVMSVectorEnv(1)
    layout = {name: (s, n) for name, s, n in env.batch.obs_layout}
    obs = np.zeros((len(q), env.single_observation_space.shape[0]), np.float32)
    (qs, n), (vs, _) = layout["q"], layout["qdot"]
    obs[:, qs : qs + n] = q
    obs[:, vs : vs + n] = qdot
    limits = np.asarray(env.batch.model.joint_limits)
    env.close()
    return obs, limits


def test_the_push_is_zero_inside_and_opposes_each_limit():
    lim = 1.3962634  # the paper-planar joints' ±80°
    q = np.array([[0.0, 0.5, -0.5], [0.95 * lim, 0.0, -0.95 * lim], [0.0, 0.85 * lim, 0.0]])
    qdot = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    obs, limits = _obs_with(q, qdot)
    assert np.allclose(limits[:, 1], lim)
    shield = policies.JointLimitShield(Constant(np.zeros(7)), start=0.9, gain=0.5, horizon=0.1)
    push = shield.push(obs)
    assert np.all(push[0] == 0.0), "well inside the range: no push"
    # Halfway through the outer tenth: half the gain, away from the limit.
    np.testing.assert_allclose(push[1], [-0.25, 0.0, 0.25], atol=1e-6)
    # At 0.85 of the range but moving out at 2 rad/s: the 0.1 s prediction is past 0.9.
    ahead = (0.85 * lim + 0.2) / lim - 0.9
    np.testing.assert_allclose(push[2], [0.0, -0.5 * ahead / 0.1, 0.0], rtol=1e-5)
    actions, _ = shield.predict(obs)
    assert actions.dtype == np.float32
    np.testing.assert_array_equal(actions[:, :4], 0.0)  # thrusters untouched
    np.testing.assert_allclose(actions[:, 4:], np.clip(push, -1, 1), atol=1e-7)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"start": 1.0},
        {"start": -0.1},
        {"gain": -1.0},
        {"horizon": float("nan")},
        {"gain": "1"},
        {"gain": True},
    ],
)
def test_bad_settings_name_the_field(kwargs):
    key = next(iter(kwargs))
    with pytest.raises(ValueError, match=f"shield {key}"):
        policies.JointLimitShield(Constant(np.zeros(7)), **kwargs)


def test_numpy_settings_and_a_wrong_observation():
    shield = policies.JointLimitShield(
        Constant(np.zeros(7)), start=np.float32(0.9), gain=np.int64(1)
    )
    assert shield.start == pytest.approx(0.9) and shield.gain == 1.0
    with pytest.raises(ValueError, match="observation: expected shape"):
        shield.push(np.zeros((2, 10)))
    with pytest.raises(ValueError, match="two shields"):
        policies.load("ppo-torque+shield+shield")


def test_only_torque_mode_policies_take_a_shield():
    with pytest.raises(ValueError, match="torque"):
        policies.load("ppo-residual+shield")
    shield = policies.load("ppo-torque+shield")
    with pytest.raises(ValueError, match="torque"):
        shield.bind(UVMSVectorEnv(2, action_mode="residual"))


def test_the_shipped_policy_with_its_shield_acts_deterministically():
    shield = policies.load("ppo-torque+shield")
    base = policies.load("ppo-torque")
    assert shield.metadata["shield"] == policies.SHIELD_DEFAULTS
    assert shield.env_kwargs == base.env_kwargs
    env = UVMSVectorEnv(8, **shield.env_kwargs)
    bound = shield.bind(env)
    obs, _ = env.reset(seed=3)
    for _ in range(30):
        a1, _ = bound.predict(obs)
        a2, _ = bound.predict(obs.copy())
        np.testing.assert_array_equal(a1, a2)
        b, _ = base.predict(obs)
        np.testing.assert_array_equal(a1[:, :4], b[:, :4])
        assert np.all(np.abs(a1) <= 1.0)
        obs, *_ = env.step(a1)


def test_a_shield_keeps_a_joint_driven_into_its_limit_off_it():
    # Joint 1 at a constant 0.2 of its torque (no thrust): without the shield every
    # episode ends at its limit within 0.5 s; the default shield's push (up to 0.5 at the
    # limit) outweighs it, so none does (the undriven vehicle may still drift off the task).
    drive = np.zeros(7, np.float32)
    drive[4] = 0.2
    seeds = list(range(100, 106))
    kwargs = {"action_mode": "torque", "episode_seconds": 3.0}
    bare, _ = run_episodes(Constant(drive), seeds, kwargs)
    assert all(e.reason == "joint_limit" for e in bare), [e.reason for e in bare]
    shielded, _ = run_episodes(policies.JointLimitShield(Constant(drive)), seeds, kwargs)
    assert not any(e.reason == "joint_limit" for e in shielded), [e.reason for e in shielded]
    assert sum(e.steps for e in shielded) > 3 * sum(e.steps for e in bare)


def test_the_veto_takes_away_the_policys_action_toward_a_near_limit():
    lim = 1.3962634
    # Joint 1 at 0.95 of its upper half-range (halfway through the zone), joint 2 at its
    # lower limit, joint 3 inside; no motion.
    q = np.array([[0.95 * lim, -lim, 0.0]] * 2)
    obs, _ = _obs_with(q, np.zeros_like(q))
    row = np.array([0, 0, 0, 0, 1.0, -1.0, 0.7], np.float32)
    away = np.array([0, 0, 0, 0, -0.3, 0.4, -0.7], np.float32)
    for veto, want in [(0.0, [0.75, -0.5, 0.7]), (0.5, [0.5, 0.0, 0.7]), (1.0, [0.25, 0.5, 0.7])]:
        shield = policies.JointLimitShield(
            Constant(row), start=0.9, gain=0.5, horizon=0.1, veto=veto
        )
        push = shield.push(obs)
        np.testing.assert_allclose(push[0], [-0.25, 0.5, 0.0], atol=1e-6)
        actions, _ = shield.predict(obs)
        # Toward the limit: 1 - veto x depth of the action is kept (depth 0.5 for joint 1,
        # 1 for joint 2), then the push is added; joint 3 is inside, untouched.
        np.testing.assert_allclose(actions[0, 4:], want, atol=1e-6)
        # Actions away from the limits are not vetoed: the push alone is added.
        shield = policies.JointLimitShield(
            Constant(away), start=0.9, gain=0.5, horizon=0.1, veto=veto
        )
        actions, _ = shield.predict(obs)
        np.testing.assert_allclose(actions[0, 4:], np.clip(away[4:] + push[0], -1, 1), atol=1e-6)
    # With veto 0 the shield is the push alone, bit for bit (the rule before the veto).
    zero = policies.JointLimitShield(Constant(row), start=0.9, gain=0.5, horizon=0.1, veto=0.0)
    want = np.clip(row[4:] + zero.push(obs), -1.0, 1.0).astype(np.float32)
    np.testing.assert_array_equal(zero.predict(obs)[0][:, 4:], want)
    assert policies.SHIELD_DEFAULTS["veto"] == 1.0
    with pytest.raises(ValueError, match="shield veto"):
        policies.JointLimitShield(Constant(row), veto=1.5)


def test_a_full_veto_keeps_a_joint_driven_at_full_torque_off_its_limit():
    # Joint 1 at its full torque: the push alone (0.5 at the limit) does not outweigh it,
    # so every episode ends at the limit; with veto 1 the drive is taken away at the limit.
    drive = np.zeros(7, np.float32)
    drive[4] = 1.0
    seeds = list(range(100, 104))
    kwargs = {"action_mode": "torque", "episode_seconds": 3.0}
    pushed, _ = run_episodes(policies.JointLimitShield(Constant(drive), veto=0.0), seeds, kwargs)
    assert all(e.reason == "joint_limit" for e in pushed), [e.reason for e in pushed]
    vetoed, _ = run_episodes(policies.JointLimitShield(Constant(drive), veto=1.0), seeds, kwargs)
    assert not any(e.reason == "joint_limit" for e in vetoed), [e.reason for e in vetoed]
