"""Invalid configuration and input raise ValueError naming the problem; non-finite actions never
reach MuJoCo."""

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.thrusters import ThrusterBank
from apc_sim.water import WaterConfig
from apc_sim.world_processes import Scenario

from ._simutil import new_env, quiet_cfg


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"water": WaterConfig(density_kg_m3=-1.0)}, "density"),
        ({"water": WaterConfig(density_kg_m3=float("nan"))}, "density"),
        ({"water": WaterConfig(viscosity_pa_s=-1e-3)}, "viscosity"),
        ({"water": WaterConfig(buoyancy_ratio=-0.5)}, "buoyancy"),
        ({"water": WaterConfig(current_mps=(0.0, float("inf"), 0.0))}, "current"),
        ({"water": WaterConfig(current_mps=(0.0, 0.0))}, "current"),
        ({"episode_length_s": 0.0}, "episode_length_s"),
        ({"world_period_s": -4.0}, "world_period_s"),
        ({"disturbance_max_n": -1.0}, "disturbance_max_n"),
        ({"disturbance_application": "edge"}, "disturbance_application"),
        ({"fault_probability": 1.5}, "fault_probability"),
        ({"failed_health": -0.1}, "failed_health"),
        ({"termination_angle_rad": 0.0}, "termination_angle_rad"),
        ({"thruster_time_constant_s": -0.05}, "thruster_time_constant_s"),
    ],
)
def test_invalid_config_raises(overrides, match):
    with pytest.raises(ValueError, match=match):
        BatchedAmphibiousEnv(1, quiet_cfg(**overrides))


def test_invalid_noise_and_command_range_raise():
    cfg = quiet_cfg()
    cfg.noise.joint_vel_radps = -1.0
    with pytest.raises(ValueError, match="noise.joint_vel_radps"):
        BatchedAmphibiousEnv(1, cfg)
    cfg = quiet_cfg()
    cfg.commands.vx_mps = (1.0, -1.0)
    with pytest.raises(ValueError, match="vx"):
        BatchedAmphibiousEnv(1, cfg)
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="num_envs"):
            BatchedAmphibiousEnv(bad)


@pytest.mark.parametrize("index", [-1, 4, 1.5])
def test_thruster_index_out_of_range_raises(index):
    with pytest.raises(ValueError, match="thruster index"):
        ThrusterBank(2).set_health(slice(None), index, 0.0)


def test_thruster_health_out_of_range_raises():
    with pytest.raises(ValueError, match="health"):
        ThrusterBank(2).set_health(slice(None), 0, 1.5)
    with pytest.raises(ValueError, match="time constant"):
        ThrusterBank(2, time_constant_s=-1.0)


@pytest.mark.parametrize(
    "scenario, match",
    [
        (Scenario(faults=[(1.0, 4, 0.0)]), "thruster index"),
        (Scenario(faults=[(1.0, -1, 0.0)]), "thruster index"),
        (Scenario(faults=[(1.0, 1.5, 0.0)]), "thruster index"),
        (Scenario(faults=[(1.0, 0, 2.0)]), "health"),
        (Scenario(faults=[(float("nan"), 0, 0.0)]), "time"),
        (Scenario(disturbances=[(1.0, (10.0, 0.0))]), "disturbance"),
        (Scenario(disturbances=[(1.0, (10.0, float("nan"), 0.0))]), "disturbance"),
        (Scenario(commands=[(0.0, (0.5, 0.0, 0.0))]), "command"),
        (Scenario(commands=[(float("inf"), (0.5, 0.0, 0.0, 0.0))]), "command"),
    ],
)
def test_bad_scenario_raises(scenario, match):
    with pytest.raises(ValueError, match=match):
        BatchedAmphibiousEnv(1, quiet_cfg(), scenario=scenario)


def test_bad_scenario_dict_raises():
    with pytest.raises(ValueError, match="thruster index"):
        Scenario.from_dict({"faults": [[2.0, 9, 0.0]]})
    ok = Scenario.from_dict({"faults": [[2.0, 3, 0.0]], "disturbances": [[0.0, [1, 2, 3]]]})
    assert ok.faults == [(2.0, 3, 0.0)] and ok.disturbances == [(0.0, (1.0, 2.0, 3.0))]


def test_wrong_shapes_and_nonfinite_commands_raise(make_env):
    env = make_env(2)
    for bad in (np.zeros((2, 15)), np.zeros(16), np.zeros((3, 16)), np.zeros((2, 16, 1))):
        with pytest.raises(ValueError, match="shape"):
            env.step(bad)
    with pytest.raises(ValueError, match="finite"):
        env.step_commands(spec.NOMINAL_JOINT_POS_RAD, [0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        env.set_disturbance([np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="commands"):
        env.set_commands([0.1, 0.2, 0.3])
    assert env.nonfinite_action_count == 0


def test_nonfinite_actions_replaced_by_zero_and_counted():
    """NaN/inf entries act exactly like 0 (bit-identical to a twin env given the zeros) and are counted."""
    bad_env, twin = new_env(2, seed=3), new_env(2, seed=3)
    try:
        rng = np.random.default_rng(0)
        total = 0
        for step in range(5):
            actions = rng.uniform(-1, 1, (2, spec.NUM_ACTIONS))
            clean = actions.copy()
            actions[0, [0, 5]] = [np.nan, np.inf]
            actions[1, 9] = -np.inf
            if step == 2:
                actions[1, :] = np.nan
            clean[~np.isfinite(actions)] = 0.0
            total += int((~np.isfinite(actions)).sum())
            obs_bad, r_bad, *_ = bad_env.step(actions)
            obs_ok, r_ok, *_ = twin.step(clean)
            assert np.array_equal(obs_bad, obs_ok) and np.array_equal(r_bad, r_ok)
            assert np.all(np.isfinite(bad_env.state)) and np.all(np.isfinite(obs_bad))
            assert np.all(np.isfinite(bad_env._control))  # what was handed to MuJoCo
        assert bad_env.nonfinite_action_count == total == 5 * 3 + 16 - 1
        assert twin.nonfinite_action_count == 0
    finally:
        bad_env.close()
        twin.close()
