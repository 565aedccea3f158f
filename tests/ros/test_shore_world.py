"""sim_node's shore world over real DDS (no controller: the watchdog holds the legs at the nominal pose
with zero thrust): dropped on the dry land the robot comes to rest standing on it; started over the
deep water it floats below the surface, as in open water."""

from __future__ import annotations

from ._util import require_sourced_env

require_sourced_env()  # before the ROS imports below

import numpy as np

from apc_sim.shore import ShoreConfig, ground_height_m


def _settled_pose(stack, probe, **params):
    stack.sim(mode="realtime", real_time_factor=2.0, world="shore", noise_enabled=False, **params)
    t0 = probe.wait_sim_time(0.1, timeout=120)
    probe.wait_sim_time(t0 + 3.1, timeout=120)
    truth = probe.window("/sim/ground_truth", t0 + 2.5, t0 + 3.0)
    assert len(truth) >= 5, f"only {len(truth)} ground-truth messages"
    position = np.array([[m.base_position_m.x, m.base_position_m.y, m.base_position_m.z] for m in truth])
    tilt = max(2.0 * np.hypot(m.base_orientation.x, m.base_orientation.y) for m in truth)  # roll-pitch angle
    return position, tilt


def test_robot_dropped_on_the_dry_land_stands_on_it(stack, probe):
    position, tilt = _settled_pose(stack, probe, shore_spawn_x_m=-1.0)
    ground = float(ground_height_m(ShoreConfig(), np.array([-1.0]))[0])
    height = position[:, 2] - ground
    print(f"trunk {height.mean():.3f} m above the land, tilt {tilt:.3f} rad")
    # The nominal legs reach about 0.53 m down: standing, not lying on the trunk (its half-height 0.09 m).
    assert 0.3 < height.min() and height.max() < 0.6
    assert np.ptp(position[:, 2]) < 0.01  # at rest
    assert tilt < 0.2


def test_robot_started_over_deep_water_floats(stack, probe):
    shore = ShoreConfig()
    position, tilt = _settled_pose(stack, probe, shore_spawn_x_m=12.0)
    print(f"trunk at z {position[:, 2].mean():.3f} m (surface {shore.surface_height_m} m), tilt {tilt:.3f} rad")
    assert position[:, 2].max() < shore.surface_height_m  # under the surface
    # not resting on the floor: standing there, the trunk is about 0.40 m above it (the land test)
    assert position[:, 2].min() > shore.deep_floor_z_m + 0.45
    assert np.ptp(position[:, 2]) < 0.05  # neutrally buoyant: hardly moves
    assert tilt < 0.2
