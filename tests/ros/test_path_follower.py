"""path_follower over Fast DDS between real processes.

- With sim_node and apc_node (lockstep, sim time, the trained apc32 bundle): the robot starts 1 m to
  the right of a straight line (``path_shape:=line``, ``path_start:=[0, 1]``) and converges onto it;
  the published cross-track error falls below a bound within a stated sim time and stays there.
- Against a test-side robot (the probe publishes /odom, and /clock where sim time is tested): a Path
  with a NaN pose is rejected with a log line and the previous path is kept; stale odom gives one
  zero cmd_vel and then silence; ``path_follower/stop`` does the same.
"""

from __future__ import annotations

from ._util import require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import bisect
import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from apc_common import names
from apc_common import ros_conversions as conv

from ._probe import Probe

PROBE_TOPICS = (names.CLOCK, names.ODOM, names.CMD_VEL, names.PATH_FOLLOWER_CROSS_TRACK, names.DIAGNOSTICS)

# (a) Convergence. Measured on the loaded 2-core machine (lockstep, apc32, 0.3 m/s, Delta 0.7 m) from
# 1 m off: |e| below 0.3 m for good after 3.9-4.6 s of sim time, at most 0.15 m (RMS 0.10 m) from 10 s
# to 20 s (3 runs, 15-17 s of wall time for the 20 s). The bars leave margin for the machine's load.
START_OFFSET_M = 1.0
CONVERGED_BAR_M = 0.3
CONVERGED_BY_S = 10.0
RUN_S = 20.0
# apc_node follows the last cmd_vel for this long (sim time): long, so that a probe or follower starved
# of CPU on this shared machine does not make the policy follow a zero command (as test_behaviour).
APC_PARAMS = {"cmd_vel_timeout_s": 5.0}


@pytest.fixture
def pf_probe():
    p = Probe(topics=PROBE_TOPICS, path_follower=True)
    yield p
    p.close()


def _diagnostics(probe) -> dict[str, str]:
    """The key/values (and level, message) of path_follower's latest /diagnostics (empty before the first)."""
    ours = [m for m in probe.messages(names.DIAGNOSTICS) if m.status[0].name.startswith("path_follower")]
    if not ours:
        return {}
    status = ours[-1].status[0]
    return {"level": int.from_bytes(status.level, "little"), "message": status.message} | {
        kv.key: kv.value for kv in status.values
    }


def _cross_track_in_sim_time(probe) -> list[tuple[float, float]]:
    """(sim time [s], cross-track error [m]) of each message: sim time of the latest /clock that had
    arrived at the probe before it (Float64 has no stamp; the error is a tick or two of sim time)."""
    clock = probe.timed(names.CLOCK)
    arrivals = [t for t, _ in clock]
    out = []
    for t, msg in probe.timed(names.PATH_FOLLOWER_CROSS_TRACK):
        k = bisect.bisect_right(arrivals, t) - 1
        if k >= 0:
            c = clock[k][1].clock
            out.append((c.sec + c.nanosec * 1e-9, msg.data))
    return out


def test_converges_to_a_line_from_an_offset(stack, pf_probe, trained_bundle):
    probe = pf_probe
    stack.apc(trained_bundle, **APC_PARAMS)
    follower = stack.path_follower(
        use_sim_time=True, path_shape="line", path_start=[0.0, START_OFFSET_M], path_speed_mps=0.3
    )
    stack.sim()
    probe.wait_sim_time(0.5, timeout=120)
    wait_for(lambda: probe.count(names.PATH_FOLLOWER_CROSS_TRACK) > 0, timeout=60, what="a cross-track error")
    wait_for(
        lambda: probe.latest(names.CMD_VEL) is not None and probe.latest(names.ODOM) is not None,
        timeout=60,
        what="the probe receiving path_follower's cmd_vel and the simulator's odom",
    )
    # The follower started its line at the first odom, seconds of sim time ago: start again from the
    # seeded initial state, the controller reset, the line placed at the robot's pose after the reset.
    assert probe.call(Trigger, names.SIM_RESET, Trigger.Request()).success
    assert probe.call(Trigger, names.APC_RESET, Trigger.Request()).success
    reply = probe.call(Trigger, names.PATH_FOLLOWER_FOLLOW, Trigger.Request())
    assert reply.success, reply.message
    t0 = probe.sim_time()
    probe.clear(names.PATH_FOLLOWER_CROSS_TRACK)
    wall0 = time.monotonic()
    probe.wait_sim_time(t0 + RUN_S, timeout=240)
    wall = time.monotonic() - wall0

    trace = [(t - t0, e) for t, e in _cross_track_in_sim_time(probe) if t >= t0]
    assert len(trace) > 20 * RUN_S, f"only {len(trace)} cross-track errors in {RUN_S} s of sim time"
    times, errors = np.array(trace).T
    first = errors[times < 0.5]
    # The line is 1 m to the robot's left: e (+ = robot left of the path) starts near -1 m.
    assert first.size and abs(first[0] + START_OFFSET_M) < 0.25, f"first cross-track errors {first[:5]}"
    above = times[np.abs(errors) >= CONVERGED_BAR_M]
    converged_at = float(above.max()) if above.size else 0.0
    late = np.abs(errors[times >= CONVERGED_BY_S])
    print(
        f"cross-track error from {errors[0]:.3f} m: below {CONVERGED_BAR_M} m for good after {converged_at:.2f} s of "
        f"sim time; largest |e| after {CONVERGED_BY_S} s {late.max():.3f} m, RMS {np.sqrt(np.mean(late**2)):.3f} m "
        f"({RUN_S} s of sim time in {wall:.1f} s of wall time); diagnostics {_diagnostics(probe).get('message')}"
    )
    assert converged_at <= CONVERGED_BY_S, (
        f"|e| still {CONVERGED_BAR_M} m or more at {converged_at:.2f} s (bar {CONVERGED_BY_S} s); follower:\n"
        f"{follower.output[-2000:]}"
    )
    diag = wait_for(lambda: _diagnostics(probe) or None, timeout=10, what="path_follower's /diagnostics")
    assert diag["mode"] == "line" and diag["source"] == "parameters", diag


class FakeRobot:
    """The probe as the robot: /odom at ``pose`` (x, y, yaw) at 50 Hz of wall time, and with ``clock``
    a /clock of its own (sim time = wall time since start) that the odom is stamped with."""

    def __init__(self, probe, clock: bool = False) -> None:
        self.node = probe.node
        self.pub_odom = self.node.create_publisher(Odometry, names.ODOM, 10)
        self.pub_clock = self.node.create_publisher(Clock, names.CLOCK, 10) if clock else None
        self.pose = (0.0, 0.0, 0.0)
        self.odom_on = threading.Event()
        self.odom_on.set()
        self.clock_on = threading.Event()
        self.clock_on.set()
        self._stop = threading.Event()
        self._start = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            stamp = conv.ns_to_time(int((time.monotonic() - self._start) * 1e9) + 1_000_000_000)
            try:
                if self.pub_clock is not None and self.clock_on.is_set():
                    self.pub_clock.publish(Clock(clock=stamp))
                if self.odom_on.is_set():
                    msg = Odometry()
                    msg.header.frame_id = "odom"
                    msg.child_frame_id = "base_link"
                    msg.header.stamp = stamp if self.pub_clock is not None else self.node.get_clock().now().to_msg()
                    x, y, yaw = self.pose
                    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
                    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
                    self.pub_odom.publish(msg)
            except Exception:  # the probe's context is shut down first at teardown
                if self._stop.is_set():
                    return
                raise
            time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


def _path(*points, frame="odom") -> PathMsg:
    msg = PathMsg()
    msg.header.frame_id = frame
    for x, y in points:
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def _latest_cross_track(probe) -> float:
    msg = probe.latest(names.PATH_FOLLOWER_CROSS_TRACK)
    return msg.data if msg is not None else math.nan


def test_nan_path_is_rejected_and_the_previous_path_kept(stack, pf_probe):
    probe = pf_probe
    robot = FakeRobot(probe)
    try:
        follower = stack.path_follower(follow_depth=False)
        pub = probe.node.create_publisher(PathMsg, names.PATH_FOLLOWER_PATH, 10)
        wait_for(lambda: pub.get_subscription_count() > 0, timeout=30, what="path_follower subscribing to the path")
        # Waypoints along +x at y = 1: the robot at the origin is 1 m to the right, e = -1 m. Sent until
        # heard (discovery goes one direction at a time).
        line = _path((0.0, 1.0), (10.0, 1.0))

        def following():
            pub.publish(line)
            return abs(_latest_cross_track(probe) + 1.0) < 1e-6

        wait_for(following, timeout=30, interval=0.5, what="path_follower following the waypoint path")
        cmd = probe.latest(names.CMD_VEL)
        assert cmd.linear.x > 0.0 and cmd.angular.z > 0.0, f"not turning left onto the path: {cmd}"

        bad = _path((0.0, -3.0), (5.0, -3.0), (10.0, -3.0))
        bad.poses[1].pose.position.y = math.nan
        pub.publish(bad)
        line_seen = follower.wait_for_line(r"rejected path on /path_follower/path: pose 1: .* not finite", timeout=15)
        assert "keeping the polyline path" in line_seen, line_seen
        probe.clear(names.PATH_FOLLOWER_CROSS_TRACK)
        wait_for(lambda: probe.count(names.PATH_FOLLOWER_CROSS_TRACK) >= 25, timeout=15, what="cross-track errors")
        kept = [m.data for m in probe.messages(names.PATH_FOLLOWER_CROSS_TRACK)]
        assert np.allclose(kept, -1.0), f"cross-track errors after the NaN path: {kept[:10]} (the old path's is -1)"
        diag = wait_for(
            lambda: (d := _diagnostics(probe)).get("paths_rejected_total") == "1" and d,
            timeout=10,
            what="path_follower's /diagnostics counting the rejected path",
        )
        assert diag["mode"] == "polyline" and "not finite" in diag["last_rejection"], diag

        # A valid path is taken after a rejected one: a single pose is held (station keeping); the
        # published error is then the distance to it.
        pub.publish(_path((2.0, 0.0)))
        wait_for(lambda: abs(_latest_cross_track(probe) - 2.0) < 1e-6, timeout=15, what="station keeping at 2 m")
    finally:
        robot.close()


def _zero(cmd) -> bool:
    return cmd.linear.x == cmd.linear.y == cmd.linear.z == cmd.angular.z == 0.0


def _after(probe, t: float) -> list:
    return [m for arrival, m in probe.timed(names.CMD_VEL) if arrival >= t]


def test_stale_odom_gives_one_zero_command_then_silence(stack, pf_probe):
    probe = pf_probe
    robot = FakeRobot(probe, clock=True)  # sim time from the probe, as a simulator would give it
    try:
        follower = stack.path_follower(use_sim_time=True, path_shape="circle", odom_timeout_s=0.5)
        wait_for(
            lambda: (m := probe.latest(names.CMD_VEL)) is not None and not _zero(m),
            timeout=30,
            what="path_follower commanding the circle",
        )
        # Odom stops while sim time goes on: after 0.5 s of sim time one zero command, then nothing.
        robot.odom_on.clear()
        stopped = time.monotonic()
        follower.wait_for_line(r"odom stale \(last odom .* s ago\): zero cmd_vel sent", timeout=15)
        time.sleep(1.5)
        after = _after(probe, stopped)
        zeros = [m for m in after if _zero(m)]
        assert len(zeros) == 1 and _zero(after[-1]), f"{len(zeros)} zero commands of {len(after)} after odom stopped"
        assert len(after) <= 0.5 * 50 * 1.6 + 1, f"{len(after)} commands after odom stopped"
        diag = wait_for(
            lambda: (d := _diagnostics(probe)).get("odom_stale") == "true" and d,
            timeout=10,
            what="path_follower's /diagnostics reporting stale odom",
        )
        assert diag["commanding"] == "false" and diag["message"] == "odom stale: not commanding", diag

        # Odom back: guidance resumes. Then the clock stops too (a stopped simulator): the wall-clock
        # check sends the zero command instead.
        robot.odom_on.set()
        follower.wait_for_line(r"odom back: guidance resumed", timeout=15)
        resumed = time.monotonic()
        wait_for(lambda: any(not _zero(m) for m in _after(probe, resumed)), timeout=10, what="commands again")
        robot.odom_on.clear()
        robot.clock_on.clear()
        stopped = time.monotonic()
        follower.wait_for_line(r"odom stale \(no odom for .* s of wall time\)", timeout=15)
        time.sleep(0.5)
        after = _after(probe, stopped)
        assert sum(_zero(m) for m in after) == 1 and _zero(after[-1]), f"commands after the clock stopped: {after}"

        # The stop service: one zero command, the path dropped.
        robot.odom_on.set()
        robot.clock_on.set()
        resumed = time.monotonic()
        wait_for(lambda: any(not _zero(m) for m in _after(probe, resumed)), timeout=15, what="commands again")
        reply = probe.call(Trigger, names.PATH_FOLLOWER_STOP, Trigger.Request())
        assert reply.success, reply.message
        quiet_from = time.monotonic() + 0.3  # what was in flight when the stop was served has arrived
        time.sleep(1.3)
        assert not _after(probe, quiet_from), f"commands after the stop: {_after(probe, quiet_from)}"
        assert _zero(probe.latest(names.CMD_VEL)), probe.latest(names.CMD_VEL)
        wait_for(lambda: _diagnostics(probe).get("mode") == "idle", timeout=10, what="mode idle after the stop")
    finally:
        robot.close()


def test_a_mission_hands_the_robot_to_path_follower_for_its_path_phase(trained_bundle, tmp_path):
    """scripts/run_mission.py with a ``path`` phase: path_follower starts with the stack, the driver
    stops its cmd_vel at start_s and sends the waypoints placed at the robot's pose; the report scores
    the phase's cross-track error from the bag."""
    import json

    from apc_controller.bags import read_bag

    from ._runs import run_short_mission

    mission = {
        "description": "forward, then a straight line by path_follower",
        "duration_s": 14.0,
        "commands": [[0.0, [0.3, 0.0, 0.0, 0.0]]],
        "path": {"start_s": 2.0, "waypoints_m": [[0.0, 0.0], [4.0, 0.0], [4.0, 2.0]], "speed_mps": 0.3},
    }
    done, out = run_short_mission(tmp_path, trained_bundle, "--no-video", mission=mission)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "path [[0.0, 0.0], [4.0, 0.0], [4.0, 2.0]] to path_follower" in done.stdout + done.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    errors = [msg.data for topic, _, msg in read_bag(out / "bag", ["/path_follower/cross_track_error"])]
    assert len(errors) > 100, f"{len(errors)} cross-track errors recorded"  # 50 Hz over the phase
    assert all(math.isfinite(e) for e in errors)
    # Placed at the robot, the path starts under it; 2 s later the robot is on it (batched: 0.05 m RMS).
    assert metrics["path_cross_track_rms_m"] < 0.3, metrics
    assert metrics["path_cross_track_max_m"] < 0.6, metrics
    assert "path phase (path_follower)" in (out / "report.md").read_text()
