"""The land gait's task: foot contact, air clocks, the legged rewards, the fall test, idle thrusters in air."""

import dataclasses

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_controller.learning.config import WALK_ENV_OVERRIDES, make_env_config
from apc_sim import locomotion
from apc_sim.locomotion import LocomotionConfig
from apc_sim.water import WaterConfig

from ._simutil import quiet_cfg, zeros_action

DT = spec.POLICY_DT_S


def land_cfg(**overrides):
    fields = {
        "water": WaterConfig(enabled=False),
        "floor_contact": True,
        "spawn_height_m": 0.56,
        "locomotion": LocomotionConfig(),
        "disturbance_max_n": 0.0,
        "fault_probability": 0.0,
    }
    return quiet_cfg(**{**fields, **overrides})


def test_air_clock_counts_the_flight_and_restarts_at_touchdown():
    clock = np.zeros((1, 4))
    pattern = [True, False, False, True, True]  # foot 0: down, two steps up, down, down
    touchdowns, landed = [], []
    for down in pattern:
        contact = np.array([[down, True, True, True]])
        touchdown, landed_after, clock = locomotion.update_air_time(contact, clock, DT)
        touchdowns.append(bool(touchdown[0, 0]))
        landed.append(float(landed_after[0, 0]))
        assert not touchdown[0, 1:].any()  # feet that never left the ground never "touch down"
    assert touchdowns == [False, False, False, True, False]
    assert landed[3] == pytest.approx(3 * DT)  # the two steps up and the landing step
    assert clock[0, 0] == 0.0


def test_reward_terms_by_hand():
    cfg = LocomotionConfig()
    n = 2
    lin = np.array([[0.5, 0.0, 0.1], [0.0, 0.0, 0.0]])
    ang = np.array([[0.1, 0.2, 1.0], [0.0, 0.0, 0.0]])
    gravity = np.array([[0.1, 0.0, -0.99], [0.0, 0.0, -1.0]])
    commands = np.array([[0.5, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 0.0]])
    torques = np.full((n, 12), 10.0)
    thrusts = np.zeros((n, 4))
    change = np.zeros((n, 16))
    change[0, 0] = 0.5
    touchdown = np.zeros((n, 4), dtype=bool)
    touchdown[0, :3] = True
    landed = np.where(touchdown, 0.35, 0.0)
    landed[0, 2] = 0.06  # a tap shorter than the target: no reward, no cost
    height = np.array([0.45, 0.35])
    knees = np.array([[False, False, False, False], [True, False, True, False]])
    terms = locomotion.reward_terms(
        cfg, lin, ang, gravity, commands, torques, thrusts, change, touchdown, landed, height, knees
    )
    assert terms["tracking_lin_vel"] == pytest.approx([1.0, np.exp(-1.0 / 0.25)])
    assert terms["tracking_ang_vel"] == pytest.approx([1.0, 1.0])
    assert terms["lin_vel_z"] == pytest.approx([0.01, 0.0])
    assert terms["ang_vel_xy"] == pytest.approx([0.05, 0.0])
    assert terms["orientation"] == pytest.approx([0.01, 0.0])
    assert terms["torques"] == pytest.approx([1200.0, 1200.0])
    assert terms["action_rate"] == pytest.approx([0.25, 0.0])
    assert terms["feet_air_time"] == pytest.approx([2 * (0.35 - cfg.feet_air_time_target_s), 0.0])
    assert terms["base_height"] == pytest.approx([0.0, 0.01])
    assert terms["collision"] == pytest.approx([0.0, 2.0])
    weights = locomotion.DEFAULT_WEIGHTS
    expected = sum(weights[k] * terms[k] for k in weights)
    assert terms["total"] == pytest.approx(expected)
    # no air-time reward while told to stand still
    still = locomotion.reward_terms(
        cfg, lin, ang, gravity, np.zeros((n, 4)), torques, thrusts, change, touchdown, landed, height, knees
    )
    assert still["feet_air_time"] == pytest.approx([0.0, 0.0])


def test_air_time_reward_is_capped():
    cfg = LocomotionConfig()
    one = np.zeros((1, 4))
    touchdown = np.array([[True, False, False, False]])
    landed = np.array([[5.0, 0.0, 0.0, 0.0]])  # a foot held up for 5 s earns no more than the cap
    terms = locomotion.reward_terms(
        cfg,
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.array([[0, 0, -1.0]]),
        np.array([[0.5, 0, 0, 0]]),
        np.zeros((1, 12)),
        one,
        np.zeros((1, 16)),
        touchdown,
        landed,
        np.array([0.45]),
        one.astype(bool),
    )
    assert terms["feet_air_time"] == pytest.approx([locomotion.AIR_TIME_REWARD_CAP_S])


def test_config_validation_and_json_round_trip():
    with pytest.raises(ValueError, match="unknown terms"):
        LocomotionConfig(weights={"jumping": 1.0}).validate()
    with pytest.raises(ValueError, match="min_trunk_height_m"):
        LocomotionConfig(min_trunk_height_m=0.0).validate()
    cfg = make_env_config(WALK_ENV_OVERRIDES)  # dicts (as in a manifest) become the dataclasses
    cfg.validate()
    assert isinstance(cfg.locomotion, LocomotionConfig) and isinstance(cfg.water, WaterConfig)
    assert not cfg.water.enabled and cfg.floor_contact and cfg.shore is None  # flat dry ground
    assert cfg.commands.vz_mps == (0.0, 0.0)
    assert make_env_config(dataclasses.asdict(cfg)) == cfg


def test_standing_robot_has_four_feet_down_and_lifted_feet_none(make_env):
    env = make_env(2, land_cfg(termination_angle_rad=3.0))
    env.state[1, env._qpos][2] = 1.5  # the second robot high in the air
    for _ in range(5):
        env.step(zeros_action(env))
    assert env.foot_contact[0].all()
    assert not env.foot_contact[1].any()
    for _ in range(int(1.5 / DT)):
        env.step(zeros_action(env))
    assert env.foot_contact.all()  # both standing now
    assert env.trunk_height_m == pytest.approx(env.qpos[:, 2])  # flat ground at z = 0
    assert 0.3 < env.trunk_height_m.min() and env.trunk_height_m.max() < 0.5


def test_knees_on_the_ground_are_seen_and_feet_are_not_knees(make_env):
    """At the nominal pose the rear legs carry most of the weight and fold onto their knees (the thighs
    slope back); with the knees opened further the robot sits low on its four feet alone."""
    env = make_env(2, land_cfg(termination_angle_rad=3.0))
    actions = zeros_action(env)
    actions[1, 6::3] = 1.2  # robot 1: calves 0.6 rad more open
    for _ in range(int(2.0 / DT)):
        env.step(actions)
    assert env.foot_contact.all()
    np.testing.assert_array_equal(env.legs_touching[0], [False, False, True, True])  # the rear knees
    assert not env.legs_touching[1].any()


def test_a_low_trunk_is_a_fall(make_env):
    standing = make_env(1, land_cfg())
    for _ in range(50):
        _, _, terminated, _, _ = standing.step(zeros_action(standing))
        assert not terminated.any()
    strict = make_env(1, land_cfg(locomotion=LocomotionConfig(min_trunk_height_m=0.5)))
    for _ in range(50):  # the robot settles to about 0.40 m: below 0.5 m it counts as fallen
        _, _, terminated, _, _ = strict.step(zeros_action(strict))
        if terminated.any():
            break
    assert terminated.all()


def test_thrusters_push_nothing_in_air_but_report_their_rotors(make_env):
    env = make_env(2, land_cfg(termination_angle_rad=3.0))
    actions = zeros_action(env)
    actions[0, :4] = 1.0  # full forward thrust on robot 0 only
    for _ in range(50):
        env.step(actions)
    assert np.array_equal(env.qpos[0], env.qpos[1])  # identical motion
    assert env.thrusters.feedback_n[0] == pytest.approx(np.full(4, spec.THRUST_MAX_N), rel=0.01)
    # in water the same command moves the robot
    wet = make_env(2, quiet_cfg())
    for _ in range(50):
        wet.step(actions)
    assert np.linalg.norm(wet.qpos[0, :3] - wet.qpos[1, :3]) > 0.1
