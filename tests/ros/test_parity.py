"""Sim-to-sim parity: the two nodes in lockstep over DDS vs the batched env driven directly.

One seeded run (sensor noise on, no random processes, a fixed command schedule) with the same
bundle: the velocity-tracking errors must agree within 5 %. In lockstep every policy step sees
exactly one simulator tick, the simulator publishes the env's noisy readings (drawn from the seeded
generator in the same order as in the direct run) and the float64 messages carry them exactly, so
the runs are expected to be identical (observed: bit-identical, noise on or off). The one
asynchronous input, the /cmd_vel switch, can reach the controller a tick or two late; the nodes' run
is compared with the direct run of the same delay (the closest of 0, 1, 2 ticks), within 5 %.
"""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import threading
import time

import numpy as np
from geometry_msgs.msg import Twist

from ._direct import command_at, direct_rollout, tracking_error
from ._probe import stamp_s

SEED = 3
NOISE = True
SECONDS = 8.0
SCHEDULE = [(0.0, (0.3, 0.0, 0.0, 0.0)), (4.0, (0.0, 0.2, 0.0, 0.3))]
TICK = 0.02


def test_lockstep_nodes_match_the_direct_env(stack, probe, bundle_path):
    # Long lockstep timeout: a slow reply on a loaded machine must not let the sim step without it.
    stop = threading.Event()

    def follow_schedule():  # /cmd_vel on sim time: the next tick's command, once per tick (and 100 Hz)
        last, last_wall = None, 0.0
        while not stop.is_set():
            now, wall = probe.sim_time(), time.monotonic()
            if now != last or wall - last_wall > 0.01:
                cmd = command_at(SCHEDULE, max(now, 0.0) + TICK)
                msg = Twist()
                msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.z = (float(c) for c in cmd)
                probe.cmd_vel_pub.publish(msg)
                last, last_wall = now, wall
            stop.wait(0.001)

    switcher = threading.Thread(target=follow_schedule, daemon=True)
    switcher.start()
    try:
        # A harness publisher on a loaded machine may pause for longer than the 0.5 s (sim time)
        # /cmd_vel timeout while the lockstep runs faster than real time: a long timeout here.
        stack.apc(bundle_path, cmd_vel_timeout_s=5.0)
        # The controller first, receiving /cmd_vel, then the simulator: the first tick already sees
        # the command (the lockstep sim holds tick 0 until the controller answers it).
        wait_for(
            lambda: probe.cmd_vel_pub.get_subscription_count() > 0,
            timeout=60,
            what="apc_node subscribed to the probe's /cmd_vel",
        )
        time.sleep(0.5)
        # ... and tick 0 is held until both /odom readers (apc_node, the probe) are matched, however
        # slow DDS discovery is.
        stack.sim(seed=SEED, noise_enabled=NOISE, lockstep_timeout_s=2.0, lockstep_wait_for_subscribers=2)
        probe.wait_sim_time(SECONDS + 0.1, timeout=300)
    finally:
        stop.set()
        switcher.join(2.0)

    steps = int(round(SECONDS / TICK))
    by_tick = {}
    for m in probe.messages("/odom"):
        k = int(round(stamp_s(m) / TICK))
        if k < steps:
            v = m.twist.twist.linear
            by_tick[k] = (v.x, v.y, v.z)
    ticks = np.array(sorted(by_tick))
    # The probe's subscription can match the simulator a second or two after the lockstep has started
    # (DDS discovery on a loaded machine can miss the first ~85 ticks); compare from its first tick on,
    # which must come well before the command switch at 4 s.
    switch_tick = int(round(SCHEDULE[1][0] / TICK))
    assert ticks.size and ticks[0] < 0.75 * switch_tick, f"the probe's first tick is {ticks[:1]}"
    assert len(ticks) >= 0.95 * (steps - ticks[0]), f"the probe saw only {len(ticks)} of ticks {ticks[0]}-{steps - 1}"
    ros_vel = np.array([by_tick[k] for k in ticks])

    # The one asynchronous input, the /cmd_vel switch, may reach the controller 0, 1 or 2 ticks late;
    # compare with the direct run of the delay the nodes' run actually had (the closest trace).
    runs = [
        direct_rollout(
            bundle_path,
            [SCHEDULE[0], (SCHEDULE[1][0] + delay * TICK, SCHEDULE[1][1])],
            SECONDS,
            seed=SEED,
            noise_enabled=NOISE,
        )
        for delay in (0, 1, 2)
    ]
    commands = runs[0]["commands"][ticks]  # the schedule as intended (on time)
    delay = int(np.argmin([np.abs(ros_vel - run["lin_vel"][ticks]).max() for run in runs]))
    direct_vel = runs[delay]["lin_vel"][ticks]
    e_ros, e_direct = tracking_error(ros_vel, commands), tracking_error(direct_vel, commands)
    dev = np.abs(ros_vel - direct_vel).max(axis=1)
    print(
        f"switch {delay} tick(s) late; tracking error: nodes {e_ros:.4f} m/s, direct {e_direct:.4f} m/s "
        f"({100 * abs(e_ros - e_direct) / e_direct:.2f} %); max |v_nodes - v_direct| {dev.max():.2e} m/s, "
        f"first tick differing by > 1e-6: {int(ticks[np.argmax(dev > 1e-6)]) if (dev > 1e-6).any() else None}"
    )
    assert abs(ros_vel[0] - direct_vel[0]).max() < 1e-9, "tick 0 (the seeded initial state) differs"
    assert abs(e_ros - e_direct) <= 0.05 * e_direct
