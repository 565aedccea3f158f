"""Land mode: no water, floor contact on; dropped from 0.6 m the robot lands and rests on its feet."""

import numpy as np

from apc_common import robot_spec as spec
from apc_sim import model_builder
from apc_sim.water import WaterConfig

from ._simutil import mjdata, quiet_cfg, zeros_action


def test_robot_falls_and_rests_on_the_floor(make_env):
    cfg = quiet_cfg(water=WaterConfig(enabled=False), floor_contact=True, spawn_height_m=0.6, termination_angle_rad=3.0)
    env = make_env(1, cfg)
    assert env.buoyancy_n == 0.0 and env.model.opt.density == 0.0
    assert env._control[0, 0, model_builder.BUOYANCY_ACTUATOR_INDEX] == 0.0  # buoyancy actuator idle
    heights = []
    for _ in range(int(3.0 / spec.POLICY_DT_S)):
        _, _, terminated, _, _ = env.step(zeros_action(env))
        assert not terminated.any()
        heights.append(env.state[0, env._qpos][2])
    heights = np.array(heights)
    assert heights.min() > 0.1  # never through the floor
    assert heights[10] < 0.55  # it fell (no buoyancy)
    data = mjdata(env, 0)
    floor = env.model.geom("floor").id
    touching = {env.model.geom(int(g)).name for pair in data.contact.geom[: data.ncon] for g in pair if g != floor}
    assert {f"{leg}_foot" for leg in spec.LEG_NAMES} <= touching, touching
    assert np.linalg.norm(env.state[0, env._qvel][:3]) < 0.05  # at rest
    assert np.ptp(heights[-50:]) < 0.01
    assert np.all(data.qfrc_fluid == 0.0)


def test_the_simulators_land_spawns_the_robot_standing_not_dropped():
    from apc_sim.shore import SPAWN_CLEARANCE_M
    from apc_sim.simulator import make_sim_env_config

    land = make_sim_env_config(water_enabled=False)
    assert land.floor_contact and not land.water.enabled
    assert SPAWN_CLEARANCE_M <= land.spawn_height_m <= SPAWN_CLEARANCE_M + 0.1  # the feet just above the floor
    assert make_sim_env_config().spawn_height_m == 2.0  # open water: far above the pool floor
