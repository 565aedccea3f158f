"""Thrusters: rotor lag, thrust direction following the hip joints, terminal speed, failures."""

import math

import mujoco
import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_common.observation import OBS_SLICES
from apc_sim import model_builder
from apc_sim.thrusters import ThrusterBank
from apc_sim.world_processes import Scenario

from ._simutil import com_velocity, mjdata, quiet_cfg, set_joints, thruster_axis_world

STEPS_PER_S = int(round(1.0 / spec.POLICY_DT_S))


# --------------------------------------------------------------------------------------------
# ThrusterBank on its own
def test_rotor_lag_is_exact_first_order():
    bank = ThrusterBank(1)
    out = np.zeros((1, 4, 4))
    cmd = np.array([[50.0, -40.0, 10.0, 0.0]])
    bank.advance(cmd, 4, out)
    k = np.arange(1, 5)[:, None]
    expected = cmd * (1.0 - np.exp(-k * spec.PHYSICS_DT_S / spec.THRUSTER_TIME_CONSTANT_S))
    np.testing.assert_allclose(out[0], expected, rtol=1e-12)
    assert ThrusterBank(1, time_constant_s=0.0).blend == 1.0


def test_failed_thruster_gives_no_force_but_nominal_feedback():
    bank = ThrusterBank(2)
    bank.set_health([0], 1, 0.0)  # env 0, thruster 1 failed
    bank.set_health([1], 2, 0.5)  # env 1, thruster 2 at half force
    out = np.zeros((2, 4, 4))
    cmd = np.full((2, 4), 50.0)
    for _ in range(3):
        bank.advance(cmd, 4, out)
    assert np.all(out[0, :, 1] == 0.0)
    assert np.all(out[0, :, [0, 2, 3]] > 0.0)
    np.testing.assert_allclose(out[1, :, 2], 0.5 * out[1, :, 0], rtol=1e-12)
    # the ESC feedback is the healthy rotor's thrust for every thruster, failed or not
    np.testing.assert_allclose(bank.feedback_n, bank.feedback_n[0, 0], rtol=1e-12)
    np.testing.assert_allclose(bank.feedback_n[0, 1], out[0, -1, 0], rtol=1e-12)
    bank.reset(np.array([0, 1]))
    assert np.all(bank.health == 1.0) and np.all(bank.rotor_thrust_n == 0.0)


# --------------------------------------------------------------------------------------------
# Direction: the thrust axis is the thruster site's x axis, canted outward at the nominal pose and
# carried by the hip joints
def expected_axis(k: int, hip: float, thigh: float) -> np.ndarray:
    """Hand-derived trunk-frame thrust axis of thruster ``k`` for joint offsets from the nominal pose:
    R_x(hip) R_y(thigh + pitch) (cos cant, side sin cant, 0), side = +1 left, -1 right, pitch = the
    thruster's signed downward pitch."""
    side = 1.0 if spec.LEG_NAMES[k] in ("FL", "RL") else -1.0
    cant = spec.THRUSTER_CANT_OUTWARD_RAD
    x, y, z = math.cos(cant), side * math.sin(cant), 0.0
    pitch = spec.THRUSTER_PITCH_SIGNS[k] * spec.THRUSTER_PITCH_DOWN_RAD
    thigh = thigh + pitch
    x, z = x * math.cos(thigh) + z * math.sin(thigh), -x * math.sin(thigh) + z * math.cos(thigh)
    y, z = y * math.cos(hip) - z * math.sin(hip), y * math.sin(hip) + z * math.cos(hip)
    return np.array([x, y, z])


def test_nominal_thrust_axes_follow_the_cant_and_pitch():
    """At the nominal pose each axis is the trunk's +x turned outward by the cant, then pitched down
    (both 0 = all along +x)."""
    model = model_builder.build_model()
    data = mujoco.MjData(model)
    data.qpos[:] = model_builder.nominal_qpos(model)
    mujoco.mj_kinematics(model, data)
    cant = spec.THRUSTER_CANT_OUTWARD_RAD
    for k, leg in enumerate(spec.LEG_NAMES):
        side = 1.0 if leg in ("FL", "RL") else -1.0
        pitch = spec.THRUSTER_PITCH_SIGNS[k] * spec.THRUSTER_PITCH_DOWN_RAD
        np.testing.assert_allclose(
            thruster_axis_world(model, data, k),
            (math.cos(cant) * math.cos(pitch), side * math.sin(cant), -math.cos(cant) * math.sin(pitch)),
            atol=1e-6,
        )


@pytest.mark.parametrize("hip, thigh", [(0.0, 0.0), (0.3, 0.0), (0.0, 0.8), (0.3, 0.8), (-0.3, 0.8)])
def test_thrust_axis_follows_hip_joints(hip, thigh):
    """Angles are added to the nominal pose; the trunk is level at yaw 0 (trunk frame = world)."""
    model = model_builder.build_model()
    data = mujoco.MjData(model)
    data.qpos[:] = model_builder.nominal_qpos(model)
    data.qpos[7::3] += hip
    data.qpos[8::3] += thigh
    mujoco.mj_kinematics(model, data)
    for k in range(spec.NUM_THRUSTERS):
        np.testing.assert_allclose(thruster_axis_world(model, data, k), expected_axis(k, hip, thigh), atol=1e-6)
    if thigh == 0.8 and hip == 0.0 and spec.THRUSTER_CANT_OUTWARD_RAD == spec.THRUSTER_PITCH_DOWN_RAD == 0.0:
        np.testing.assert_allclose(expected_axis(0, hip, thigh), (0.697, 0.0, -0.717), atol=5e-4)


def _com_dv_from_one_thruster(make_env, k, hip, thigh, thrust_n, steps=3):
    """COM velocity change over ``steps`` policy steps with thruster ``k`` alone at ``thrust_n``,
    minus the same run with no thrust (removes the legs' settling in water); also the thruster's
    initial world axis and the impulse it delivered."""
    targets = spec.NOMINAL_JOINT_POS_RAD.copy()
    targets[3 * k] += hip
    targets[3 * k + 1] += thigh
    env = make_env(2)
    for i in range(2):
        set_joints(env, i, targets)
    axis = thruster_axis_world(env.model, mjdata(env, 0), k)
    v0 = com_velocity(env, 0)
    thrusts = np.zeros((2, 4))
    thrusts[0, k] = thrust_n
    impulse = 0.0
    for _ in range(steps):
        env.step_commands(targets, thrusts)
        impulse += env._thrust_ctrl[0, :, k].sum() * spec.PHYSICS_DT_S
    dv = (com_velocity(env, 0) - v0) - (com_velocity(env, 1) - v0)
    return dv, axis, impulse, env.model.body_subtreemass[env._trunk_id]


@pytest.mark.parametrize("k", range(spec.NUM_THRUSTERS))
@pytest.mark.parametrize("hip, thigh", [(0.0, 0.0), (0.0, 0.8), (0.3, 0.8)])
def test_one_thruster_accelerates_robot_along_its_axis(make_env, k, hip, thigh):
    dv, axis, impulse, mass = _com_dv_from_one_thruster(make_env, k, hip, thigh, 50.0)
    cosine = dv @ axis / np.linalg.norm(dv)
    assert cosine > 0.995, f"COM accelerated along {dv / np.linalg.norm(dv)}, thrust axis {axis}"
    # Newton for the whole robot: momentum change = thrust impulse (drag is still negligible)
    assert np.linalg.norm(dv) == pytest.approx(impulse / mass, rel=0.03)
    expected = expected_axis(k, hip, thigh)
    assert dv @ expected / np.linalg.norm(dv) > 0.995, f"COM accelerated along {dv / np.linalg.norm(dv)}"


def test_reverse_thrust_pushes_backward(make_env):
    dv, axis, _, _ = _com_dv_from_one_thruster(make_env, 0, 0.0, 0.0, -40.0)
    assert dv @ axis / np.linalg.norm(dv) < -0.99


# --------------------------------------------------------------------------------------------
def test_full_forward_thrust_reaches_terminal_speed_where_drag_equals_thrust(make_env):
    """All four at +50 N: the robot speeds up forward, then acceleration -> 0 and the fluid force
    cancels the thrust (world x and y; buoyancy and weight are vertical). Its legs' drag pitches it
    nose-down beyond the 0.4 rad termination, so termination is off here."""
    env = make_env(1, quiet_cfg(termination_angle_rad=3.0))
    action = np.zeros((1, spec.NUM_ACTIONS))
    action[:, :4] = 1.0  # 50 N each
    speeds = []
    for _ in range(6 * STEPS_PER_S):
        env.step(action)
        speeds.append(env.true_readings().base_lin_vel_mps[0].copy())
    speeds = np.array(speeds)
    assert speeds[STEPS_PER_S // 2, 0] > 0.5  # accelerated forward (body +x) within 0.5 s
    terminal = speeds[-1]
    assert terminal[0] > 1.0
    accel = np.linalg.norm(speeds[-1] - speeds[-STEPS_PER_S])  # m/s change over the last second
    assert accel < 0.01 * np.linalg.norm(terminal), f"still accelerating: {accel:.4f} m/s^2"

    data = mjdata(env, 0)
    thrust_world = sum(
        data.ctrl[model_builder.THRUSTER_ACTUATOR_SLICE][k] * thruster_axis_world(env.model, data, k)
        for k in range(spec.NUM_THRUSTERS)
    )
    np.testing.assert_allclose(data.ctrl[model_builder.THRUSTER_ACTUATOR_SLICE], 50.0, rtol=1e-3)  # spun up
    # any outward cants cancel sideways: net thrust = 4 x 50 N x cos(cant), along the trunk's x
    assert np.linalg.norm(thrust_world) == pytest.approx(200.0 * math.cos(spec.THRUSTER_CANT_OUTWARD_RAD), rel=0.02)
    fluid_world = data.qfrc_fluid[:3]  # free-joint translational dofs: total world force
    assert thrust_world[0] > 50.0
    assert fluid_world[0] == pytest.approx(-thrust_world[0], rel=0.03)
    horizontal = np.linalg.norm(thrust_world[:2])
    assert abs(fluid_world[1] + thrust_world[1]) < 0.03 * horizontal
    # vertical balance includes buoyancy (= weight): fluid z cancels thrust z too
    assert abs(fluid_world[2] + thrust_world[2]) < 0.03 * np.linalg.norm(thrust_world)


def test_sideways_swimming_is_reachable_with_flexion_and_abduction_together(make_env):
    """Full thrust with every hip flexed -0.5 rad and abducted -/+0.5 rad swims sideways at > 0.4 m/s
    (about 0.5 measured): lateral speed is physically there, though with parallel thrust axes it
    needs both joints at once (the trained policies do not find it: docs/findings.md)."""
    env = make_env(2, quiet_cfg(termination_angle_rad=3.0))
    action = np.zeros((2, spec.NUM_ACTIONS))
    action[:, :4] = 1.0
    action[:, 5::3] = -1.0  # hip flexion -0.5 rad
    action[0, 4::3], action[1, 4::3] = -1.0, 1.0  # abduction -0.5 / +0.5 rad
    lateral = []
    for step in range(5 * STEPS_PER_S):
        env.step(action)
        if step >= 3 * STEPS_PER_S:
            lateral.append(env.true_readings().base_lin_vel_mps[:, 1].copy())
    vy = np.mean(lateral, axis=0)
    assert vy[0] > 0.4 and vy[1] < -0.4, f"sideways speed {vy}"


# --------------------------------------------------------------------------------------------
def test_failed_thruster_in_env(make_env):
    """Scenario fault at t=0 on thruster 0 of env 0: no force reaches MuJoCo, the robot does not
    accelerate, but the observed thrust feedback equals the healthy env's; the privileged health is 0."""
    env = make_env(2, scenario=Scenario(faults=[(0.0, 0, 0.0)]))
    env.thrusters.health[1] = 1.0  # env 1 is the healthy twin (the scenario applies to every env)
    v0 = [com_velocity(env, i) for i in range(2)]
    action = np.zeros((2, spec.NUM_ACTIONS))
    action[:, 0] = 1.0
    for _ in range(5):
        obs, *_ = env.step(action)
        assert np.all(env._control[0, :, model_builder.THRUSTER_ACTUATOR_SLICE] == 0.0)
        assert np.all(env._control[1, :, model_builder.THRUSTER_ACTUATOR_SLICE.start] > 0.0)
    thrust_obs = obs[:, OBS_SLICES["thrust"]]
    assert thrust_obs[0, 0] > 0.5  # spun up: (1 - e^-2) of 50 N, as fraction of 50 N
    assert thrust_obs[0, 0] == thrust_obs[1, 0]
    assert env.privileged[0, 3] == 0.0 and env.privileged[1, 3] == 1.0
    dv_failed = np.linalg.norm(com_velocity(env, 0) - v0[0])
    dv_healthy = np.linalg.norm(com_velocity(env, 1) - v0[1])
    assert dv_healthy > 0.04
    assert dv_failed < 0.1 * dv_healthy
