"""Batched env: termination, reward eqs. (6)-(10), determinism, observation layout."""

import dataclasses
import math

import numpy as np
import pytest

from apc_common import observation
from apc_common import robot_spec as spec
from apc_common.observation import OBS_SLICES
from apc_sim import reward

from ._simutil import quat_pitch, quat_roll, quiet_cfg, set_quat, zeros_action


# --------------------------------------------------------------------------------------------
def test_termination_at_0_4_rad(make_env):
    angles = [
        ("roll", 0.41),
        ("roll", 0.39),
        ("roll", -0.41),
        ("pitch", 0.41),
        ("pitch", 0.39),
        ("pitch", -0.41),
        ("pitch", -0.39),
        ("roll", 0.0),
    ]
    env = make_env(len(angles))
    for i, (kind, angle) in enumerate(angles):
        set_quat(env, i, quat_roll(angle) if kind == "roll" else quat_pitch(angle))
    env.episode_step[:] = 7
    _, _, terminated, truncated, info = env.step(zeros_action(env))
    expected = np.array([abs(a) > 0.4 for _, a in angles])
    np.testing.assert_array_equal(terminated, expected)
    assert not truncated.any()
    np.testing.assert_array_equal(info["episode_step"], 8)
    # terminated envs were auto-reset (clock 0, upright); the others run on
    np.testing.assert_array_equal(env.episode_step, np.where(expected, 0, 8))
    roll, pitch = observation.roll_pitch(env.state[:, env._qpos][:, 3:7])
    assert np.all(np.abs(roll[expected]) < 1e-9) and np.all(np.abs(pitch[expected]) < 1e-9)


def test_truncation_at_episode_length(make_env):
    env = make_env(2, quiet_cfg(episode_length_s=0.1))
    assert env.cfg.episode_length_steps == 5
    for step in range(1, 6):
        _, _, terminated, truncated, _ = env.step(zeros_action(env))
        assert not terminated.any()
        assert truncated.all() == (step == 5)
    assert np.all(env.episode_step == 0)


# --------------------------------------------------------------------------------------------
def test_reward_terms_equal_hand_computed_values():
    v = np.array([[0.5, -0.2, 0.1], [0.3, 0.1, -0.2]])
    w = np.array([[0.3, -0.4, 0.2], [0.0, 0.0, 0.7]])
    cmd = np.array([[1.0, 0.0, 0.1, 0.5], [0.3, 0.1, -0.2, 0.7]])
    tau = np.array([np.full(12, 10.0), np.zeros(12)])
    thrust = np.array([[50.0, -40.0, 0.0, 0.0], np.zeros(4)])
    dq = np.array([np.full(12, 0.1), np.zeros(12)])
    terms = reward.reward_terms(v, w, cmd, tau, thrust, dq)
    # env 0 by hand: (6) exp(-2*0.5^2) + exp(-2*0.2^2) + exp(0); (7) exp(-2*(0.2-0.5)^2);
    # (8) -(0.3^2 + 0.4^2); (9) -1e-4 (12*10^2 + 50^2 + 40^2) - 0.01 * 12 * 0.1^2
    r_vel = math.exp(-0.5) + math.exp(-0.08) + 1.0
    r_ang = math.exp(-0.18)
    r_orn = -0.25
    r_pen = -1e-4 * 1200 - 1e-4 * (2500 + 1600) - 0.01 * 0.12
    assert r_vel == pytest.approx(2.529647, abs=1e-6) and r_pen == pytest.approx(-0.5312)
    total = 2 * r_vel + 2 * r_ang + 0.5 * r_orn + r_pen
    assert total == pytest.approx(6.073634, abs=1e-6)
    expected = {
        "r_vel": [r_vel, 3.0],
        "r_ang": [r_ang, 1.0],
        "r_orn": [r_orn, 0.0],
        "r_penalty": [r_pen, 0.0],
        "r_total": [total, 8.0],
    }  # env 1: perfect tracking, no effort
    assert set(terms) == set(expected)
    for name, values in expected.items():
        np.testing.assert_allclose(terms[name], values, rtol=1e-12, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(
        reward.normalised_tracking(terms["r_vel"], terms["r_ang"]), [(r_vel + r_ang) / 4, 1.0], rtol=1e-12
    )
    # a lighter thrust weight (EnvConfig.thrust_penalty) changes only the thrust part of (9)
    light = reward.reward_terms(v, w, cmd, tau, thrust, dq, thrust_penalty=1e-5)
    assert light["r_penalty"][0] == pytest.approx(-1e-4 * 1200 - 1e-5 * 4100 - 0.01 * 0.12, abs=1e-12)
    assert light["r_vel"][0] == terms["r_vel"][0]
    # the optional precision shaping (not the paper's) adds w * sum exp(-(e / sigma)^2) to r_total only
    shaped = reward.reward_terms(
        v, w, cmd, tau, thrust, dq, precision_weight=0.5, precision_sigma_mps=0.2, precision_sigma_radps=0.6
    )
    # env 0: errors vx -0.5, vy -0.2, vz 0 [m/s], yaw rate -0.3 [rad/s]
    r_precision = math.exp(-6.25) + math.exp(-1.0) + 1.0 + math.exp(-0.25)
    np.testing.assert_allclose(shaped["r_precision"], [r_precision, 4.0], rtol=1e-12)
    np.testing.assert_allclose(shaped["r_total"], [total + 0.5 * r_precision, 10.0], rtol=1e-12)
    for name in ("r_vel", "r_ang", "r_orn", "r_penalty"):
        np.testing.assert_array_equal(shaped[name], terms[name])


def test_env_reward_uses_true_state_thrust_and_target_change(make_env):
    """The env's reward terms: r_vel/r_ang/r_orn from the true velocities and commands, the target
    change from the previous joint targets, the penalty from measured torques and produced thrust."""
    env = make_env(2)
    env.set_commands(np.array([0.5, 0.0, 0.0, 0.2]))
    action = np.zeros((2, spec.NUM_ACTIONS))
    action[:, 4:] = 0.2  # every joint target moves by 0.1 rad
    action[1, 0] = 1.0
    _, r_total, _, _, info = env.step(action)
    t = env.true_readings()
    terms = info["reward_terms"]
    r_vel = np.exp(-2 * (t.base_lin_vel_mps - [0.5, 0.0, 0.0]) ** 2).sum(-1)
    np.testing.assert_allclose(terms["r_vel"], r_vel, rtol=1e-12)
    np.testing.assert_allclose(terms["r_ang"], np.exp(-2 * (t.base_ang_vel_radps[:, 2] - 0.2) ** 2), rtol=1e-12)
    produced = env._thrust_ctrl[:, -1]
    assert produced[1, 0] > 0 and np.all(produced[0] == 0)
    penalty = -1e-4 * (t.joint_torque_nm**2).sum(-1) - 1e-4 * (produced**2).sum(-1) - 0.01 * 12 * 0.1**2
    np.testing.assert_allclose(terms["r_penalty"], penalty, rtol=1e-9)
    np.testing.assert_allclose(
        r_total, 2 * terms["r_vel"] + 2 * terms["r_ang"] + 0.5 * terms["r_orn"] + terms["r_penalty"], rtol=1e-12
    )
    # the second step with the same targets has no target-change penalty
    _, _, _, _, info = env.step(action)
    t = env.true_readings()
    penalty = -1e-4 * (t.joint_torque_nm**2).sum(-1) - 1e-4 * (env._thrust_ctrl[:, -1] ** 2).sum(-1)
    np.testing.assert_allclose(info["reward_terms"]["r_penalty"], penalty, rtol=1e-9)
    # EnvConfig.thrust_penalty reaches the env's reward
    light = make_env(2, quiet_cfg(thrust_penalty=1e-5))
    light.set_commands(np.array([0.5, 0.0, 0.0, 0.2]))
    _, _, _, _, info = light.step(action)
    t = light.true_readings()
    penalty = (
        -1e-4 * (t.joint_torque_nm**2).sum(-1) - 1e-5 * (light._thrust_ctrl[:, -1] ** 2).sum(-1) - 0.01 * 12 * 0.1**2
    )
    np.testing.assert_allclose(info["reward_terms"]["r_penalty"], penalty, rtol=1e-9)


# --------------------------------------------------------------------------------------------
def _trajectory(seed, steps=25):
    from apc_sim.batched_env import BatchedAmphibiousEnv

    env = BatchedAmphibiousEnv(4, seed=seed)  # default config: noise, disturbances, faults on
    try:
        actions = np.random.default_rng(99).uniform(-1, 1, (steps, 4, spec.NUM_ACTIONS))
        obs, priv, rew = [env.obs.copy()], [env.privileged.copy()], []
        for a in actions:
            o, r, *_ = env.step(a)
            obs.append(o.copy())
            priv.append(env.privileged.copy())
            rew.append(r.copy())
        return np.array(obs), np.array(priv), np.array(rew), env.state.copy()
    finally:
        env.close()


def test_same_seed_same_trajectory_bit_for_bit():
    a, b, c = _trajectory(7), _trajectory(7), _trajectory(8)
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
        assert x.tobytes() == y.tobytes()
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[1], c[1])


# --------------------------------------------------------------------------------------------
def test_observation_layout_is_the_papers():
    names = [name for name, _ in observation.OBS_BLOCKS]
    assert names == [
        "base_lin_vel",
        "base_ang_vel",
        "projected_gravity",
        "commands",
        "prev_actions",
        "joint_pos",
        "joint_vel",
        "thrust",
    ]
    sizes = [3, 3, 3, 4, 16, 12, 12, 4]
    start = 0
    for name, size in zip(names, sizes):
        assert OBS_SLICES[name] == slice(start, start + size)
        start += size
    assert start == observation.OBS_DIM == 57
    assert observation.PRIVILEGED_DIM == 7


def test_euler_angles_of_a_rotation_are_its_zyx_angles():
    """roll_pitch and yaw invert a ZYX rotation (yaw about z, then pitch about y, then roll about x)."""
    from scipy.spatial.transform import Rotation

    angles = np.array([[0.3, -0.2, 2.5], [-0.1, 0.4, -3.0], [0.0, 0.0, 0.7]])  # roll, pitch, yaw [rad]
    xyzw = Rotation.from_euler("ZYX", angles[:, ::-1]).as_quat()
    wxyz = np.roll(xyzw, 1, axis=-1)
    roll, pitch = observation.roll_pitch(wxyz)
    np.testing.assert_allclose(np.stack([roll, pitch, observation.yaw(wxyz)], axis=-1), angles, atol=1e-9)
    assert float(observation.yaw(wxyz[0])) == pytest.approx(2.5)  # one quaternion: a scalar array


def test_build_observation_puts_each_block_in_its_slice():
    rng = np.random.default_rng(0)
    lin, ang = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    quat = np.array([[1.0, 0, 0, 0], quat_roll(0.3)])
    cmd, prev = rng.normal(size=(2, 4)), rng.normal(size=(2, 16))
    jpos, jvel, thr = rng.normal(size=(2, 12)), rng.normal(size=(2, 12)), rng.normal(size=(2, 4))
    obs = observation.build_observation(lin, ang, quat, cmd, prev, jpos, jvel, thr)
    assert obs.shape == (2, 57) and obs.dtype == np.float32
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
    np.testing.assert_array_equal(obs[:, 0:3], f32(2.0 * lin))
    np.testing.assert_array_equal(obs[:, 3:6], f32(0.25 * ang))
    np.testing.assert_allclose(obs[0, 6:9], [0, 0, -1], atol=1e-7)
    np.testing.assert_allclose(obs[1, 6:9], [0, -math.sin(0.3), -math.cos(0.3)], atol=1e-7)
    np.testing.assert_array_equal(obs[:, 9:13], f32(cmd * [2, 2, 2, 0.25]))
    np.testing.assert_array_equal(obs[:, 13:29], f32(prev))
    np.testing.assert_array_equal(obs[:, 29:41], f32(jpos - spec.NOMINAL_JOINT_POS_RAD))
    np.testing.assert_array_equal(obs[:, 41:53], f32(0.05 * jvel))
    # build_observation multiplies by 1 / 50 where this divides by 50: two float64 roundings, so compare to
    # float32 precision (the blocks above repeat the implementation's own operations and are exact)
    np.testing.assert_allclose(obs[:, 53:57], thr / 50.0, rtol=1e-6)
    with pytest.raises(ValueError, match="joint_pos"):
        observation.build_observation(lin, ang, quat, cmd, prev, jpos[:, :11], jvel, thr)
    p = observation.build_privileged(np.array([[50.0, -25.0, 5.0]]), np.array([[1.0, 0.0, 1.0, 0.5]]))
    np.testing.assert_allclose(p, [[1.0, -0.5, 0.1, 1.0, 0.0, 1.0, 0.5]], rtol=1e-6)
    force, health = observation.split_privileged(p)
    np.testing.assert_allclose(force, [[50.0, -25.0, 5.0]], rtol=1e-6)


def test_env_observation_and_privileged(make_env):
    env = make_env(3, level=False)  # random yaw at reset
    assert env.obs.shape == (3, 57) and env.obs.dtype == np.float32
    assert env.privileged.shape == (3, 7) and env.privileged.dtype == np.float32
    np.testing.assert_allclose(env.obs[:, OBS_SLICES["projected_gravity"]], np.tile([0, 0, -1], (3, 1)), atol=1e-6)
    np.testing.assert_allclose(env.privileged, np.tile([0, 0, 0, 1, 1, 1, 1], (3, 1)))
    force = np.array([30.0, -20.0, 10.0])
    env.set_disturbance(force)
    env.set_commands(np.array([0.4, -0.1, 0.2, 1.0]), env_ids=[1])
    action = np.random.default_rng(1).uniform(-0.5, 0.5, (3, spec.NUM_ACTIONS))
    obs, *_ = env.step(action)
    t = env.true_readings()  # noise is off: the observation is the true state, scaled
    np.testing.assert_allclose(obs[:, OBS_SLICES["base_lin_vel"]], 2.0 * t.base_lin_vel_mps, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(
        obs[:, OBS_SLICES["projected_gravity"]], observation.projected_gravity(t.quat_wxyz), atol=1e-7
    )
    np.testing.assert_allclose(obs[:, OBS_SLICES["commands"]][1], [0.8, -0.2, 0.4, 0.25], rtol=1e-6)
    np.testing.assert_allclose(obs[[0, 2]][:, OBS_SLICES["commands"]], 0.0)
    np.testing.assert_allclose(obs[:, OBS_SLICES["prev_actions"]], action, rtol=1e-6)
    np.testing.assert_allclose(obs[:, OBS_SLICES["joint_pos"]], t.joint_pos_rad - spec.NOMINAL_JOINT_POS_RAD, atol=1e-7)
    np.testing.assert_allclose(obs[:, OBS_SLICES["thrust"]], t.thrust_feedback_n / 50.0, rtol=1e-6)
    # privileged force: the held world force seen from each (yawed) trunk, / 50 N
    body = env.privileged[:, :3] * 50.0
    np.testing.assert_allclose(np.linalg.norm(body, axis=1), np.linalg.norm(force), rtol=1e-5)
    np.testing.assert_allclose(body, env.disturbance_force_body_n, rtol=1e-5, atol=1e-4)
    assert body[:, 2] == pytest.approx(np.full(3, 10.0), abs=1.0)  # nearly level: z unchanged
    assert not np.allclose(body[0], body[1])  # different yaws


def test_noise_on_perturbs_observation_within_table_bounds(make_env):
    cfg = quiet_cfg()
    cfg.noise.enabled = True
    env = make_env(64, cfg)
    env.step(zeros_action(env))
    t = env.true_readings()
    obs = env.obs
    d_lin = obs[:, OBS_SLICES["base_lin_vel"]] / 2.0 - t.base_lin_vel_mps
    d_jpos = obs[:, OBS_SLICES["joint_pos"]] - (t.joint_pos_rad - spec.NOMINAL_JOINT_POS_RAD)
    d_jvel = obs[:, OBS_SLICES["joint_vel"]] / 0.05 - t.joint_vel_radps
    assert np.abs(d_lin).max() <= 0.02 + 1e-6 and np.abs(d_lin).max() > 0.015
    assert np.abs(d_jpos).max() <= 0.1 + 1e-6 and np.abs(d_jpos).max() > 0.09
    assert np.abs(d_jvel).max() <= 1.5 + 1e-4 and np.abs(d_jvel).max() > 1.3
    np.testing.assert_allclose(
        obs[:, OBS_SLICES["projected_gravity"]], observation.projected_gravity(t.quat_wxyz), atol=1e-6
    )  # not noised


def test_state_restored_into_another_env_continues_identically(make_env):
    """get_state / set_state carry physics, world processes, faults, commands and the random stream:
    an env built with another seed continues bit for bit after set_state (exact training resume)."""
    from apc_sim.env_config import EnvConfig

    cfg = dataclasses.replace(
        EnvConfig(), fault_probability=0.5, fault_onset="any_step", world_period_s=0.2, termination_angle_rad=3.0
    )
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (60, 3, spec.NUM_ACTIONS))
    source = make_env(3, cfg, seed=1, scenario=None, level=False)  # all random processes on
    for a in actions[:30]:
        source.step(a)
    copy = make_env(3, cfg, seed=99, scenario=None, level=False)
    copy.set_state(source.get_state())
    np.testing.assert_array_equal(copy.obs, source.obs)
    failed = 0
    for a in actions[30:]:
        obs_a, rew_a, _, _, _ = source.step(a)
        obs_b, rew_b, _, _, _ = copy.step(a)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        np.testing.assert_array_equal(source.thrusters.health, copy.thrusters.health)
        failed += int((source.thrusters.health < 1).sum())
    assert failed > 0  # the fault process ran


def test_state_of_another_batch_size_is_refused_without_change(make_env):
    small, large = make_env(2), make_env(3)
    before = large.obs.copy()
    with pytest.raises(ValueError, match="shape"):
        large.set_state(small.get_state())
    state = small.get_state()
    del state["rng"]
    with pytest.raises(ValueError, match="incomplete"):
        small.set_state(state)
    np.testing.assert_array_equal(large.obs, before)
