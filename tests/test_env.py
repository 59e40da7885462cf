"""UVMS-v0 as a Gymnasium / SB3 environment."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
import tomllib
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import uvms_gym  # noqa: F401  (registers the envs)
from uvms_gym import Model
from uvms_gym.vector_env import UVMSVectorEnv

SHORT = {"episode_seconds": 0.3}  # 15 steps: autoresets happen in short tests
MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP]


def actions_for(space: gym.spaces.Box, steps: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-0.4, 0.4, space.shape).astype(np.float32) for _ in range(steps)]


@pytest.mark.parametrize("action_mode", ["torque", "residual", "nullspace"])
@pytest.mark.parametrize("render_mode", [None, "rgb_array", "human"])
@pytest.mark.parametrize("env_id", ["UVMS-v0", "UVMS6DOF-v0"])
def test_gymnasium_env_checker(env_id, render_mode, action_mode):
    env = gym.make(env_id, render_mode=render_mode, action_mode=action_mode, episode_seconds=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings are failures here
        check_env(env.unwrapped, skip_render_check=render_mode is None)
    env.close()


@pytest.mark.parametrize("action_mode", ["torque", "residual", "nullspace"])
def test_sb3_env_checker(action_mode):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("UVMS-v0", action_mode=action_mode, episode_seconds=0.2)
    sb3_check_env(env.unwrapped, warn=True)


def test_registration_and_metadata():
    venv = gym.make_vec("UVMS-v0", num_envs=4)
    assert isinstance(venv, UVMSVectorEnv)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.metadata["render_fps"] == 50  # 20 ms control step
    same = gym.make_vec(
        "UVMS-v0",
        num_envs=2,
        vectorization_mode="vector_entry_point",
        autoreset_mode=AutoresetMode.SAME_STEP,
        control_dt=0.01,
    )
    assert same.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert same.metadata["render_fps"] == 100
    six = gym.make("UVMS6DOF-v0")
    assert six.unwrapped.model.free_dofs == ["surge", "sway", "heave", "roll", "pitch", "yaw"]
    assert six.observation_space.shape == (44,) and six.action_space.shape == (10,)
    assert gym.make("UVMS-v0").observation_space.shape == (29,)


@pytest.mark.parametrize("mode", MODES)
def test_native_vector_env_equals_sync_vector_env(mode):
    n, steps = 3, 40
    native = gym.make_vec("UVMS-v0", num_envs=n, autoreset_mode=mode, **SHORT)
    sync = gym.make_vec(
        "UVMS-v0",
        num_envs=n,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        **SHORT,
    )
    o1, _ = native.reset(seed=7)
    o2, _ = sync.reset(seed=7)
    np.testing.assert_array_equal(o1, o2)
    ended = 0
    for a in actions_for(native.action_space, steps):
        r1 = native.step(a)
        r2 = sync.step(a)
        for x, y in zip(r1[:4], r2[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        ended += int(np.sum(r1[2] | r1[3]))
        if mode == AutoresetMode.SAME_STEP and "final_obs" in r2[4]:
            np.testing.assert_array_equal(r1[4]["_final_obs"], r2[4]["_final_obs"])
            for i in np.flatnonzero(r2[4]["_final_obs"]):
                np.testing.assert_array_equal(r1[4]["final_obs"][i], r2[4]["final_obs"][i])
                for key in ("tip_error", "energy", "reward_track"):
                    assert r1[4]["final_info"][key][i] == r2[4]["final_info"][key][i]
    assert ended >= n  # every env finished at least one episode


def trajectory(num_envs: int, num_threads: int, steps: int = 30, mode="torque") -> np.ndarray:
    env = UVMSVectorEnv(
        num_envs, num_threads=num_threads, obs_noise=0.01, action_mode=mode, **SHORT
    )
    obs, _ = env.reset(seed=11)
    out = [obs[:2]]
    for k in range(steps):
        rng = np.random.default_rng(k)
        a = rng.uniform(-0.3, 0.3, (num_envs, env.single_action_space.shape[0]))
        a[:, :] *= 0.2 if mode != "torque" else 1.0
        a[:2] = np.float32(0.2 * np.sin(k + np.arange(2)[:, None]))
        obs, reward, *_ = env.step(a.astype(np.float32))
        out.append(obs[:2])
        out.append(np.repeat(reward[:2, None], obs.shape[1], 1).astype(np.float32))
    return np.concatenate(out)


def test_same_seed_same_trajectory_for_any_batch_size_and_threads():
    ref = trajectory(2, 1)
    for n, threads in [(2, 2), (5, 1), (64, 2)]:
        np.testing.assert_array_equal(trajectory(n, threads), ref)
    for mode in ("residual", "nullspace"):
        ref = trajectory(2, 1, 12, mode)
        np.testing.assert_array_equal(trajectory(16, 2, 12, mode), ref)


def test_reset_mask_resets_only_masked_envs():
    env = UVMSVectorEnv(4)
    obs0, _ = env.reset(seed=3)
    for _ in range(5):
        obs, *_ = env.step(np.full((4, 7), 0.2, np.float32))
    mask = np.array([True, False, True, False])
    obs2, info = env.reset(seed=3, options={"reset_mask": mask})
    np.testing.assert_array_equal(obs2[mask], obs0[mask])
    np.testing.assert_array_equal(obs2[~mask], obs[~mask])
    np.testing.assert_array_equal(info["_tip_error"], mask)


def rodrigues(v: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(v)
    if angle < 1e-15:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


@pytest.mark.parametrize("env_id", ["UVMS-v0", "UVMS6DOF-v0"])
def test_reward_terms_recomputed_from_the_state(env_id):
    weights = {"w_track": 3.0, "w_energy": 2.0, "w_att": 5.0, "w_jl": 0.2, "w_rm": 7.0}
    scales = {
        "track_scale": 0.004,
        "power_scale": 700.0,
        "attitude_scale": 0.05,
        "jl_buffer": 0.3,
        "rm_scale": 0.002,
    }
    env = gym.make(env_id, **weights, **scales).unwrapped
    base = env.model
    spec = tomllib.loads(base.to_toml())
    areas = np.array([np.pi * t["propeller_diameter"] ** 2 / 4 for t in spec["thrusters"]])
    obs, _ = env.reset(seed=5)
    nt = base.nthrusters
    for k, a in enumerate(actions_for(env.action_space, 12, seed=2)):
        qdot_before = env.batch.env_state(0)[2][len(base.free_dofs) :]
        obs, reward, terminated, truncated, info = env.step(a)
        eta, q, zeta, t = env.batch.env_state(0)
        ep = env.batch.episode(0)
        model = base.with_payload(ep["payload_mass"], ep["payload_mass"] / 5000.0)
        # Desired tip: cubic straight line.
        tau = min(t / ep["duration"], 1.0)
        s = 3 * tau**2 - 2 * tau**3
        p_d = ep["start_position"] + s * ep["offset"]
        r_d = rodrigues(s * ep["rotation_offset"]) @ ep["start_rotation"]
        p, r = model.end_effector(eta, q)
        e_p = np.linalg.norm(p_d - p)
        e_r = np.arccos(np.clip((np.trace(r_d @ r.T) - 1) / 2, -1, 1))
        cg, cb = model.centers(eta, q)
        jp1 = 0.5 * np.sum((cg - cb) ** 2)
        lo, hi = base.joint_limits.T
        q_j = (2 * q - (hi + lo)) / (hi - lo)
        jp2 = 0.5 * np.sum(q_j**2)
        jp3 = 0.5 * (eta[3] ** 2 + eta[4] ** 2)
        thrust = env.batch.thrust(0)
        lim = base.thrust_limits
        a64 = np.clip(a.astype(np.float64), -1, 1)
        np.testing.assert_allclose(
            thrust, np.where(a64[:nt] >= 0, a64[:nt] * lim[:, 1], -a64[:nt] * lim[:, 0])
        )
        torque = a64[nt:] * base.max_torques
        qdot = zeta[len(base.free_dofs) :]
        power = np.sum(np.abs(thrust) ** 1.5 / np.sqrt(2 * base.water_density * areas))
        # Joint power by the trapezoid rule over the step (rates at both ends).
        joints = 0.5 * (np.sum(np.abs(torque * qdot_before)) + np.sum(np.abs(torque * qdot)))
        energy = 0.02 * (power + joints)
        # The reward: the weighted mean of 1 - cost, each cost normalised into [0, 1].
        track2 = e_p**2 + (0.3 * e_r) ** 2
        costs = {
            "reward_track": min(np.log1p(track2 / 0.004**2) / np.log1p(2.0**2 / 0.004**2), 1),
            "reward_energy": 1 - np.exp(-energy / 0.02 / 700.0),
            "reward_att": 1 - np.exp(-2 * jp3 / 0.05**2),
            "reward_jl": np.max(np.clip((np.abs(q_j) - 0.3) / 0.7, 0, 1) ** 2),
            "reward_rm": 1 - np.exp(-jp1 / 0.002),
        }
        w = dict(zip(costs, weights.values(), strict=True))
        expected = {
            "tip_error": e_p,
            "orientation_error": e_r,
            "j_p1": jp1,
            "j_p2": jp2,
            "j_p3": jp3,
            "energy": energy,
            "thruster_energy": 0.02 * power,
            "joint_energy": 0.02 * joints,
            "pitch": eta[4],
            "time": 0.02 * (k + 1),
        }
        expected.update({key: w[key] * (1 - c) / sum(weights.values()) for key, c in costs.items()})
        for key, value in expected.items():
            assert info[key] == pytest.approx(value, rel=1e-7, abs=1e-9), key
        terms = [info[k] for k in expected if k.startswith("reward_")]
        assert reward == pytest.approx(sum(terms), rel=1e-12)
        # The observation blocks hold the state they name.
        layout = {name: (at, n) for name, at, n in env.obs_layout}
        at, n = layout["q"]
        np.testing.assert_allclose(obs[at : at + n], q, rtol=1e-6, atol=1e-6)
        # The observed CG-CB offset is the nominal model's: the payload is not observed.
        cg0, cb0 = base.centers(eta, q)
        at, n = layout["rcg_minus_rcb"]
        np.testing.assert_allclose(obs[at : at + n], cg0 - cb0, rtol=1e-5, atol=1e-6)
        if ep["payload_mass"] > 0.5:
            assert np.abs((cg - cb) - (cg0 - cb0)).max() > 1e-3
        if terminated or truncated:
            break


def test_bad_input_raises_and_leaves_the_batch_untouched():
    env = UVMSVectorEnv(3)
    env.reset(seed=0)
    before = [env.batch.env_state(i) for i in range(3)]
    good = np.zeros((3, 7), np.float32)
    cases = [
        (np.zeros((3, 6), np.float32), ValueError, r"actions: expected shape \(3, 7\)"),
        (np.zeros(7, np.float32), ValueError, "actions: expected shape"),
        (np.full((3, 7), "a"), TypeError, "actions: expected real numbers"),
        (good + 1j, TypeError, "actions: expected real numbers"),
        (np.where(np.eye(3, 7) > 0, np.nan, 0), ValueError, r"element \[0, 0\] is NaN"),
        (np.full((3, 7), np.inf), ValueError, "must be finite"),
    ]
    for action, error, match in cases:
        with pytest.raises(error, match=match):
            env.step(action)
    for i in range(3):
        for x, y in zip(env.batch.env_state(i), before[i], strict=True):
            np.testing.assert_array_equal(x, y)
    with pytest.raises(TypeError, match="unknown keyword argument `payload`"):
        UVMSVectorEnv(2, payload=3.0)
    with pytest.raises(TypeError, match="w_track: expected a number"):
        UVMSVectorEnv(2, w_track="high")
    with pytest.raises(ValueError, match=r"control_dt: expected a finite number in \[1e-6, 1\]"):
        gym.make("UVMS-v0", control_dt=-0.01)
    with pytest.raises(ValueError, match="dx_range: expected"):
        gym.make("UVMS-v0", dx_range=[3.0, -3.0])
    with pytest.raises(ValueError, match="action_mode"):
        gym.make("UVMS-v0", action_mode="position")
    for seed, error in [(-1, ValueError), ("x", TypeError), ([1, 2], ValueError), (1.5, TypeError)]:
        with pytest.raises(error, match="seed"):
            env.reset(seed=seed)
    single = gym.make("UVMS-v0").unwrapped
    with pytest.raises(ValueError, match="seed"):
        single.reset(seed=-3)
    single.reset(seed=1)
    with pytest.raises(ValueError, match=r"actions: expected shape \(7,\)"):
        single.step(np.zeros(8))


FRAGILE = """
[[links]]
name = "feather"
joint_origin_xyz = [0.0, 0.0, 0.3]
joint_axis = [0.0, 1.0, 0.0]
joint_limits = [-3.0, 3.0]
max_torque = 1000.0
length = 0.05
mass = 1e-4
center_of_mass = [0.0, 0.0, 0.025]
inertia = [[1e-9, 0.0, 0.0], [0.0, 1e-9, 0.0], [0.0, 0.0, 1e-10]]
diameter = 0.001
drag_coefficient = 0.0
added_mass_coefficient = 0.0
"""


def test_divergence_terminates_only_that_env():
    # A feather-light fourth link with a 1000 N m motor: full torque blows RK4 up at 20 ms.
    text = Model.preset("paper-planar").to_toml()
    cut = text.index("[[thrusters]]")
    model = Model.from_toml_str(text[:cut] + FRAGILE + text[cut:], "fragile")
    env = UVMSVectorEnv(4, model=model, payload_range=[0.0, 0.0])
    env.reset(seed=0)
    a = np.zeros((4, env.single_action_space.shape[0]), np.float32)
    a[1, -1] = 1.0
    obs, reward, terminated, truncated, info = env.step(a)
    assert info["diverged"].tolist() == [False, True, False, False]
    assert terminated.tolist() == [False, True, False, False]
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.zeros_like(a))
        assert not info["diverged"].any() and np.all(np.isfinite(obs))


def test_rgb_render_and_video(tmp_path):
    from uvms_gym.render import record_episode

    env = gym.make("UVMS-v0", render_mode="rgb_array", episode_seconds=0.2)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    from uvms_gym.render import ARM, HULL, PATH, TIP

    for colour in (HULL, ARM, TIP, PATH):  # each element is drawn over the background
        assert np.any(np.all(frame == np.array(colour, np.uint8), axis=-1)), colour
    path = record_episode(env, tmp_path / "episode.gif")
    assert path.stat().st_size > 1000
    venv = UVMSVectorEnv(2, render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (480, 480, 3)


def test_sb3_adapter_semantics():
    from uvms_gym.sb3 import UVMSVecEnv

    env = UVMSVecEnv(num_envs=3, info_keys=["tip_error", "is_success"], **SHORT)
    env.seed(4)
    obs = env.reset()
    assert obs.shape == (3, 29)
    ref = UVMSVectorEnv(3, autoreset_mode=AutoresetMode.SAME_STEP, **SHORT)
    ref_obs, _ = ref.reset(seed=4)
    np.testing.assert_array_equal(obs, ref_obs)
    finished = 0
    for a in actions_for(env.action_space, 20):
        acts = np.repeat(a[None], 3, 0)
        obs, reward, dones, infos = env.step(acts)
        r_obs, r_rew, r_te, r_tr, r_info = ref.step(acts)
        np.testing.assert_array_equal(obs, r_obs)
        assert reward.dtype == np.float32
        for i in np.flatnonzero(dones):
            finished += 1
            np.testing.assert_array_equal(infos[i]["terminal_observation"], r_info["final_obs"][i])
            assert infos[i]["TimeLimit.truncated"] == bool(r_tr[i] and not r_te[i])
            # An ending env reports its last step's info, not the next episode's first.
            for key in ("tip_error", "is_success"):
                assert infos[i][key] == r_info["final_info"][key][i]
        assert "tip_error" in infos[0]
    assert finished >= 3


def test_ppo_runs_on_the_adapter():
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from uvms_gym.sb3 import UVMSVecEnv

    env = VecNormalize(VecMonitor(UVMSVecEnv(num_envs=4, episode_seconds=1.0)))
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=128, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    assert len(model.ep_info_buffer) > 0  # VecMonitor saw finished episodes


def test_speed_limit_ends_the_episode_without_a_divergence_flag():
    env = UVMSVectorEnv(3, max_speed=0.5)
    env.reset(seed=0)
    a = np.zeros((3, 7), np.float32)
    a[0, 4:] = 1.0  # full joint torque in env 0 only
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(a)
        if terminated[0]:
            break
    assert terminated[0] and info["speed_exceeded"][0] and not info["diverged"][0]
    assert not terminated[1:].any()
    assert env.single_observation_space.contains(obs[0])


def test_buffer_misuse_raises_value_error():
    env = UVMSVectorEnv(2)
    env.reset(seed=0)
    b = env.batch
    obs = np.zeros((2, 29), np.float32)
    info = np.zeros((2, len(env.info_fields)))
    flags = np.zeros(2, np.bool_)
    args = [
        np.zeros((2, 7), np.float32),
        obs,
        np.zeros(2),
        flags,
        flags,
        info,
        obs.copy(),
        info.copy(),
        np.zeros(2, np.bool_),
    ]
    with pytest.raises(ValueError, match="truncated: expected a writable buffer"):
        b.step(*args)
    ro = np.zeros((2, 29), np.float32)
    ro.flags.writeable = False
    with pytest.raises(ValueError, match="obs: expected a writable buffer"):
        b.reset(ro, info)
    with pytest.raises(ValueError, match="seed: expected an integer"):
        env.reset(seed=2**64 - 1)
    with pytest.raises(ValueError, match="num_threads: expected an integer >= 0"):
        UVMSVectorEnv(2, num_threads=-1)
    with pytest.raises(TypeError, match="substeps: expected an integer >= 1"):
        UVMSVectorEnv(2, substeps=True)


def _snapshot(x):
    """A deep copy of a step's or reset's results (arrays, dicts, object arrays)."""
    if isinstance(x, dict):
        return {k: _snapshot(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return type(x)(_snapshot(v) for v in x)
    if isinstance(x, np.ndarray) and x.dtype == object:
        out = np.empty(len(x), dtype=object)
        for i, v in enumerate(x):
            out[i] = _snapshot(v)
        return out
    return x.copy() if isinstance(x, np.ndarray) else x


def _assert_same(a, b, where):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)) or (isinstance(a, np.ndarray) and a.dtype == object):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b or (a is None and b is None), where


@pytest.mark.parametrize("mode", MODES)
def test_step_writes_every_row_and_returned_arrays_stay_valid(mode):
    """The native step fills every row of obs/reward/flags/info (also for environments
    being autoreset, and on the parallel path), so copy=True can hand out fresh arrays
    without a copy: nothing returned by a step or reset may change afterwards, through
    later steps, autoresets, masked or full resets."""
    n = 13  # above the sequential threshold: two threads claim runs of environments
    env, twin = (UVMSVectorEnv(n, num_threads=2, autoreset_mode=mode, **SHORT) for _ in range(2))
    first = env.reset(seed=1)
    kept = [(first, _snapshot(first))]
    twin.reset(seed=1)
    od, ni = env.batch.obs_dim, len(env.info_fields)
    ended = 0
    for k, a in enumerate(actions_for(env.action_space, 40)):
        if k in (12, 27):
            mask = np.zeros(n, np.bool_)
            mask[[2, 7]] = True
            for m in (mask, None):  # masked, then full reset, of both
                opts = {} if m is None else {"options": {"reset_mask": m}}
                r = env.reset(seed=5, **opts)
                twin.reset(seed=5, **opts)
                kept.append((r, _snapshot(r)))
        # Poisoned buffers: any row the native step skipped would keep its NaN / True.
        obs_b, rew_b = np.full((n, od), np.nan, np.float32), np.full(n, np.nan)
        term_b, trunc_b = np.ones(n, np.bool_), np.ones(n, np.bool_)
        info_b = np.full((n, ni), np.nan)
        finals = np.zeros((n, od), np.float32), np.zeros((n, ni)), np.zeros(n, np.bool_)
        twin.batch.step(a, obs_b, rew_b, term_b, trunc_b, info_b, *finals)
        out = env.step(a)
        obs, reward, terminated, truncated, info = out
        assert np.isfinite(obs_b).all() and np.isfinite(rew_b).all() and np.isfinite(info_b).all()
        for got, want in [
            (obs, obs_b),
            (reward, rew_b),
            (terminated, term_b),
            (truncated, trunc_b),
        ]:
            np.testing.assert_array_equal(got, want)
        for j, name in enumerate(env.info_fields):
            np.testing.assert_array_equal(info[name], info_b[:, j].astype(info[name].dtype))
        ended += int((terminated | truncated).sum())
        kept.append((out, _snapshot(out)))
    assert ended > 0  # episodes ended and were autoreset within the run
    if mode == AutoresetMode.SAME_STEP:
        assert any("final_info" in out[4] for out, _ in kept if len(out) == 5)
    for i, (out, snap) in enumerate(kept):
        _assert_same(out, snap, f"result {i}")


PAPER_TASK = {
    "dx_range": [3.0, 3.0],
    "dz_range": [2.0, 2.0],
    "dpitch_range": [np.radians(20.0)] * 2,
    "duration_range": [6.0, 6.0],
    "payload_range": [10.0, 10.0],
}


def tip_errors(env, steps, policy=None):
    from uvms_gym.policies import SMCPolicy

    policy = policy or SMCPolicy(env)
    obs, _ = env.reset(seed=3)
    errors = []
    for _ in range(steps):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated, info
        errors.append(info["tip_error"])
    return np.array(errors)


def test_residual_mode_zero_action_is_the_paper_controller():
    """The paper's task with the unknown 10 kg object: the SMC (2 ms inner loop) tracks."""
    env = gym.make("UVMS-v0", action_mode="residual", **PAPER_TASK).unwrapped
    e = tip_errors(env, 500)
    assert np.sqrt(np.mean(e[50:] ** 2)) < 0.02 and e[-1] < 0.01


def test_controller_run_is_accurate_at_the_default_physics_step():
    """Under the SMC, the default physics (one RK4 step per 2 ms controller period) keeps
    the tip within 1 mm of a 1 ms-step RK4 run over 10 s."""
    runs = []
    for substeps in (1, 2):
        env = gym.make(
            "UVMS-v0", action_mode="residual", controller_substeps=substeps, **PAPER_TASK
        ).unwrapped
        env.reset(seed=3)
        tips = []
        for _ in range(500):
            env.step(np.zeros(7, np.float32))
            eta, q, _, _ = env.batch.env_state(0)
            tips.append(env.model.with_payload(10.0, 0.002).end_effector(eta, q)[0])
        runs.append(np.array(tips))
    assert np.linalg.norm(runs[0] - runs[1], axis=1).max() < 1e-3


def test_nullspace_actions_move_the_arm_not_the_tip():
    task = dict(PAPER_TASK, payload_range=[0.0, 0.0])
    zero = gym.make("UVMS-v0", action_mode="nullspace", **task).unwrapped
    moved = gym.make("UVMS-v0", action_mode="nullspace", **task).unwrapped
    zero.reset(seed=1)
    moved.reset(seed=1)
    gamma = np.zeros(6, np.float32)
    gamma[3] = 0.15  # joint 1 rate in the null space: 0.3 rad/s (nullspace_scale 2)
    for _ in range(100):
        _, _, _, _, i0 = zero.step(np.zeros(6, np.float32))
        _, _, _, _, i1 = moved.step(gamma)
        assert i1["tip_error"] < 0.01
    q0 = zero.batch.env_state(0)[1]
    q1 = moved.batch.env_state(0)[1]
    assert np.abs(q1 - q0).max() > 0.05  # the arm took another configuration


def test_smc_policy_in_torque_mode_is_stable():
    from uvms_gym.policies import SMCPolicy

    env = gym.make("UVMS-v0", controller=True, **dict(PAPER_TASK, payload_range=[0.0, 0.0]))
    policy = SMCPolicy(env)
    obs, _ = env.reset(seed=3)
    action, _ = policy.predict(obs)
    assert action.shape == (7,) and np.all(np.abs(action) <= 1) and np.any(action != 0)
    e = tip_errors(env.unwrapped, 500, policy)
    assert e.max() < 0.3  # bounded: the controller held for 20 ms needs scaled-down gains
    with pytest.raises(ValueError, match="controller=True"):
        SMCPolicy(gym.make("UVMS-v0")).predict(np.zeros(29))
