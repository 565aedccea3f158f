"""The ROS-free ControllerStep gives the same actuator commands as apc_node for a recorded tick sequence.

sim_node (lockstep, noise on) republishes tick 0 until a controller answers; the probe waits until it
receives that tick on every sensor topic, then apc_node starts, so the probe records every tick
from 0 with the command apc_node answered it with. The recorded sensor messages, converted with the
same ros_conversions functions apc_node uses, are then fed to a fresh ControllerStep of the same
bundle with the zero velocity command apc_node used (no /cmd_vel is published).
"""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import numpy as np
import pytest

from ._probe import stamp_s

SENSOR_TOPICS = ("/joint_states", "/imu", "/odom", "/thrust_feedback")
TICK = 0.02
MIN_TICKS = 100


def _by_tick(messages) -> dict:
    out = {}
    for msg in messages:
        out.setdefault(int(round(stamp_s(msg) / TICK)), msg)  # a republished tick: the first copy
    return out


@pytest.mark.probe_topics("/clock", *SENSOR_TOPICS, "/apc/actuator_cmd")
def test_controller_step_reproduces_apc_node_on_a_recorded_sequence(stack, probe, bundle_path):
    import torch

    from apc_common import ros_conversions as conv
    from apc_common.observation import Proprioception
    from apc_controller.controller_step import ControllerStep
    from apc_controller.learning.bundle import PolicyBundle

    stack.sim(seed=4, lockstep_timeout_s=2.0)
    wait_for(
        lambda: all(probe.count(topic) for topic in SENSOR_TOPICS), timeout=60, what="tick 0 on every sensor topic"
    )
    stack.apc(bundle_path)
    probe.wait_sim_time(3.0, timeout=300)

    sensors = {topic: _by_tick(probe.messages(topic)) for topic in SENSOR_TOPICS}
    commands = _by_tick(probe.messages("/apc/actuator_cmd"))
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # apc_node's torch_threads default
    try:
        step = ControllerStep(PolicyBundle(bundle_path), 1)
        compared, stepped = 0, []
        # Every tick from 0 is fed (the controller's history starts there); the comparison runs where
        # the probe also has apc_node's command (its subscription to apc_node may match a tick late).
        for tick in range(max(sensors["/joint_states"]) + 1):
            if any(tick not in sensors[topic] for topic in SENSOR_TOPICS):
                break  # a best-effort drop: the history beyond it cannot be replayed
            quat, ang_vel = conv.imu_arrays(sensors["/imu"][tick])
            lin_vel, _ = conv.odom_arrays(sensors["/odom"][tick])
            joint_pos, joint_vel = conv.joint_state_arrays(sensors["/joint_states"][tick])
            thrust = conv.thrust_feedback_array(sensors["/thrust_feedback"][tick])
            out = step.step(Proprioception(lin_vel, ang_vel, quat, joint_pos, joint_vel, thrust), np.zeros(4))
            if tick not in commands:
                continue
            recorded = commands[tick]
            np.testing.assert_allclose(
                out.joint_targets_rad[0],
                recorded.joint_position_targets_rad,
                atol=1e-5,
                err_msg=f"joint targets at tick {tick}",
            )
            np.testing.assert_allclose(
                out.thrusts_n[0], recorded.thrusts_n, atol=1e-4, err_msg=f"thrusts at tick {tick}"
            )
            compared += 1
            stepped.append(tick)
    finally:
        torch.set_num_threads(threads)
    assert compared >= MIN_TICKS, f"only {compared} ticks compared (contiguous sensors from tick 0 needed)"
    # The commands must move: a controller that published a constant would pass the comparison trivially.
    thrusts = np.array([commands[k].thrusts_n for k in stepped])
    assert np.ptp(thrusts, axis=0).max() > 1.0
