"""Absurd values: forces beyond the physical limit, MuJoCo instability, stale and foreign stamps,
thruster indices that would wrap. Each is refused or detected, counted and reported."""

from __future__ import annotations

from ros._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below


import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Vector3
from ros._probe import TickAnswerer

from apc_common import robot_spec as spec
from apc_common import ros_conversions as conv
from apc_msgs.srv import InjectFault, SetDisturbance
from apc_sim.simulator import Simulator
from apc_sim.world_processes import DISTURBANCE_LIMIT_N

TICK = spec.POLICY_DT_S
THRUST_N = 30.0


# ----------------------------------------------------------------------------------------------
# The simulator core
def test_the_limit_force_on_every_axis_integrates_stably():
    sim = Simulator(seed=0)
    try:
        sim.set_disturbance([DISTURBANCE_LIMIT_N] * 3)
        stable = [sim.apply_command(spec.NOMINAL_JOINT_POS_RAD, np.zeros(4)) for _ in range(500)]  # 10 s
        assert all(stable) and np.all(np.isfinite(sim.sensors().base_lin_vel_mps))
    finally:
        sim.close()


@pytest.mark.parametrize("force", [[1e9, 0.0, 0.0], [0.0, 0.0, -1001.0], [np.nan, 0.0, 0.0], [1.0, 2.0]])
def test_a_force_beyond_the_limit_or_malformed_is_refused(force):
    sim = Simulator(seed=0)
    try:
        with pytest.raises(ValueError, match="disturbance force"):
            sim.set_disturbance(force)
        assert np.all(sim.ground_truth().disturbance_force_world_n == 0.0)  # nothing changed
    finally:
        sim.close()


def test_mujoco_instability_is_detected_counted_and_reset():
    """A force MuJoCo cannot integrate (set past the interface's check) makes it reset its state in
    the middle of a tick; the env detects it, counts it, and the simulator goes back to its seeded
    initial state instead of carrying on from MuJoCo's reset."""
    sim = Simulator(seed=0)
    try:
        initial = sim.sensors().position_m
        for _ in range(50):
            sim.apply_command(spec.NOMINAL_JOINT_POS_RAD, np.full(4, THRUST_N))
        sim._env.set_disturbance(np.array([1e9, 0.0, 0.0]))
        assert sim.apply_command(spec.NOMINAL_JOINT_POS_RAD, np.zeros(4)) is False
        assert sim._env.instability_count == 1
        np.testing.assert_allclose(sim.sensors().position_m, initial)  # the seeded initial state
        assert np.all(sim.ground_truth().disturbance_force_world_n == 0.0)
    finally:
        sim.close()


# ----------------------------------------------------------------------------------------------
# Over DDS
def test_services_refuse_absurd_requests(stack, probe):
    stack.sim()
    far = probe.call(
        SetDisturbance,
        "/sim/set_disturbance",
        SetDisturbance.Request(use_random_process=False, force_n=Vector3(x=1e9, y=0.0, z=0.0)),
    )
    assert not far.success and "limit" in far.message, far.message
    edge = probe.call(
        SetDisturbance,
        "/sim/set_disturbance",
        SetDisturbance.Request(use_random_process=False, force_n=Vector3(x=0.0, y=-1000.0, z=0.0)),
    )
    assert edge.success, edge.message
    wrapped = probe.call(InjectFault, "/sim/inject_fault", InjectFault.Request(thruster_index=256, health=0.0))
    assert not wrapped.success and "thruster_index" in wrapped.message, wrapped.message
    negative = probe.call(InjectFault, "/sim/inject_fault", InjectFault.Request(thruster_index=-1, health=0.0))
    assert not negative.success


def _feedback_by_tick(probe) -> dict[int, float]:
    return {
        round(conv.time_to_ns(m.header.stamp) / conv.NANOSECONDS_PER_TICK): float(np.mean(m.thrusts_n))
        for m in probe.messages("/thrust_feedback")
    }


@pytest.mark.probe_topics("/clock", "/joint_states", "/thrust_feedback", "/diagnostics")
def test_the_watchdog_zeroes_thrust_after_exactly_its_timeout(stack, probe):
    """The last command answers tick c; the held command is applied for 0.2 s (ticks c .. c+9) and the
    watchdog zeroes the thrust from tick c+10, so the ESC feedback first falls at stamp c+11."""
    answerer = TickAnswerer(probe, 60, lambda _: THRUST_N)
    sim = stack.sim(lockstep_timeout_s=0.05, noise_enabled=False)
    try:
        wait_for(lambda: len(answerer.answered) >= 60, timeout=120, what="60 answered ticks")
        last = answerer.answered[-1]
        probe.wait_sim_time((last + 20) * TICK, timeout=60)
    finally:
        answerer.close()
    feedback = _feedback_by_tick(probe)
    assert feedback[last + 10] > 0.95 * THRUST_N, f"thrust before the timeout: {feedback[last + 10]:.1f} N"
    first_drop = next(k for k in range(last, last + 20) if feedback[k + 1] < feedback[k] - 1e-6)
    assert first_drop + 1 == last + 11, f"thrust fell first at tick {first_drop + 1}, the last command was {last}"
    sim.wait_for_line(r"watchdog: no valid /apc/actuator_cmd for 0\.20 s", timeout=10)


@pytest.mark.probe_topics("/clock", "/joint_states", "/thrust_feedback", "/diagnostics")
@pytest.mark.parametrize("stamp", ["stale", "negative", "ahead"])
def test_commands_with_a_wrong_stamp_are_rejected_and_do_not_feed_the_watchdog(stamp, stack, probe):
    """Valid commands for 50 ticks, then commands whose stamp is 0.4 s old (beyond the 0.2 s watchdog),
    negative, or ahead of the simulator: rejected, counted, the watchdog zeroes the thrust."""
    good = 50

    def stamp_of(tick: int) -> Time:
        if len(answerer.answered) < good:
            return conv.tick_to_time(tick)
        return {
            "stale": conv.tick_to_time(max(tick - 20, 1)),
            "negative": Time(sec=-5, nanosec=0),
            "ahead": conv.tick_to_time(tick + 5),
        }[stamp]

    answerer = TickAnswerer(probe, good + 60, lambda _: THRUST_N, stamp_of)
    sim = stack.sim(lockstep_timeout_s=0.05, noise_enabled=False)
    try:
        wait_for(lambda: len(answerer.answered) >= good + 60, timeout=120, what="the answered ticks")
    finally:
        answerer.close()
    last_good = answerer.answered[good - 1]
    feedback = _feedback_by_tick(probe)
    late = [feedback[k] for k in range(last_good + 30, answerer.answered[-1]) if k in feedback]
    assert late and max(late) < 1.0, f"thrust went on under {stamp} stamps: up to {max(late):.1f} N"
    wait_for(
        lambda: any(
            m.status[0].name.startswith("sim_node")
            and {kv.key: kv.value for kv in m.status[0].values}.get("commands_rejected_total", "0") != "0"
            for m in probe.messages("/diagnostics")
        ),
        timeout=10,
        what="sim_node counting rejections",
    )
    sim.wait_for_line(r"rejected \d+ /apc/actuator_cmd messages in the last second", timeout=10)


def test_a_scripted_force_beyond_the_limit_is_refused():
    from apc_sim.world_processes import Scenario

    with pytest.raises(ValueError, match=r"disturbances\[0\].*exceeds the limit"):
        Scenario.from_dict({"disturbances": [[1.0, [0.0, 1e9, 0.0]]]})
    assert Scenario.from_dict({"disturbances": [[1.0, [0.0, -DISTURBANCE_LIMIT_N, 0.0]]]}).disturbances
