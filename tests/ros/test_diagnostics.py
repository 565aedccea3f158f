"""/diagnostics as the ROS diagnostics conventions (REP-107) have it: each node's status named
"<node's fully qualified name>: <component>", its hardware_id set by a parameter, and OK / WARN /
ERROR by what the node does (real processes over Fast DDS)."""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import threading

import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from apc_common import names

from ._probe import TickAnswerer

SIM_STATUS = names.diagnostic_name("/sim_node", names.SIM_COMPONENT)
APC_STATUS = names.diagnostic_name("/apc_node", names.CONTROL_COMPONENT)


def _statuses(probe, name: str, since: int = 0) -> list[DiagnosticStatus]:
    """The statuses named ``name`` in the /diagnostics received after the first ``since`` messages."""
    return [s for m in probe.messages(names.DIAGNOSTICS)[since:] for s in m.status if s.name == name]


def _values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


@pytest.mark.probe_topics(names.CLOCK, names.JOINT_STATES, names.DIAGNOSTICS)
def test_sim_node_levels_follow_its_commands_and_watchdog(stack, probe):
    stack.sim(hardware_id="test_robot", lockstep_timeout_s=0.05)

    # No controller yet: WARN (the robot is held at the nominal pose with zero thrust).
    waiting = wait_for(lambda: _statuses(probe, SIM_STATUS), timeout=60, what="sim_node's diagnostics")[-1]
    assert waiting.level == DiagnosticStatus.WARN and "no valid actuator command" in waiting.message
    assert waiting.hardware_id == "test_robot"
    for key in ("watchdog_trips_total", "commands_rejected_total", "commands_rejected_in_window", "watchdog_tripped"):
        assert key in _values(waiting), key

    # Valid commands every tick: OK.
    answerer = TickAnswerer(probe, 10**9, lambda _: 5.0)
    try:
        wait_for(lambda: len(answerer.answered) >= 20, timeout=60, what="answered ticks")
        since = probe.count(names.DIAGNOSTICS)
        wait_for(
            lambda: any(s.level == DiagnosticStatus.OK for s in _statuses(probe, SIM_STATUS, since)),
            timeout=30,
            what="an OK status while commands arrive",
        )
    finally:
        answerer.close()

    # The controller gone: the watchdog holds the robot, ERROR, with the trip counted.
    def tripped():
        found = [s for s in _statuses(probe, SIM_STATUS) if s.level == DiagnosticStatus.ERROR]
        return found[-1] if found else None

    error = wait_for(tripped, timeout=30, what="an ERROR status after the watchdog tripped")
    assert "watchdog" in error.message and error.hardware_id == "test_robot"
    values = _values(error)
    assert values["watchdog_tripped"] == "true" and int(values["watchdog_trips_total"]) >= 1, values


def test_apc_node_reports_a_non_finite_policy_output_as_error(stack, probe, bundle_path):
    """No simulator: the test publishes sensors whose joint velocities (1e300, finite) overflow the
    observation, so the policy's output is non-finite: safe output, ERROR."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Imu, JointState

    from apc_common import robot_spec as spec
    from apc_msgs.msg import ThrustFeedback

    node = probe.node
    pubs = {
        "js": node.create_publisher(JointState, names.JOINT_STATES, 10),
        "imu": node.create_publisher(Imu, names.IMU, 10),
        "odom": node.create_publisher(Odometry, names.ODOM, 10),
        "thrust": node.create_publisher(ThrustFeedback, names.THRUST_FEEDBACK, 10),
    }
    stop = threading.Event()

    def publish_sensors() -> None:
        while not stop.is_set():
            stamp = node.get_clock().now().to_msg()
            imu = Imu()
            imu.header.stamp, imu.orientation.w = stamp, 1.0
            odom = Odometry()
            odom.header.stamp, odom.pose.pose.orientation.w = stamp, 1.0
            thrust = ThrustFeedback(thrusts_n=[0.0] * 4)
            thrust.header.stamp = stamp
            js = JointState(name=list(spec.JOINT_NAMES), position=spec.NOMINAL_JOINT_POS_RAD.tolist())
            js.velocity = [1e300] * 12
            js.header.stamp = stamp
            for key, msg in (("imu", imu), ("odom", odom), ("thrust", thrust), ("js", js)):
                pubs[key].publish(msg)
            stop.wait(0.02)

    publisher = threading.Thread(target=publish_sensors, daemon=True)
    publisher.start()
    try:
        apc = stack.apc(bundle_path, use_sim_time=False, hardware_id="test_robot")
        apc.wait_for_line(r"policy produced non-finite actions", timeout=60)

        def nonfinite_error():
            found = [
                s
                for s in _statuses(probe, APC_STATUS)
                if s.level == DiagnosticStatus.ERROR and "non-finite" in s.message
            ]
            return found[-1] if found else None

        error = wait_for(nonfinite_error, timeout=30, what="apc_node's ERROR for the non-finite output")
        assert error.hardware_id == "test_robot"
        assert int(_values(error)["nonfinite_actions_total"]) >= 1
        wait_for(lambda: probe.count(names.ACTUATOR_CMD) >= 5, timeout=30, what="the safe commands")
        cmd = probe.latest(names.ACTUATOR_CMD)
        assert list(cmd.thrusts_n) == [0.0] * 4
        assert apc.proc.poll() is None
    finally:
        stop.set()
        publisher.join(2.0)
