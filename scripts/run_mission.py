#!/usr/bin/env python3
"""The main job: simulator + APC controller over ROS 2 in lockstep, recorded to MCAP, then a report.

  python scripts/run_mission.py [--policy policies/apc32] [--mission scripts/missions/default.json]
                                [--namespace /robot1]
  python scripts/run_mission.py --mission scripts/missions/shore.json   # land -> water -> back

A mission file's ``controller`` picks apc_node's controller (``--controller`` overrides it) and its
``sim_parameters`` go to sim_node (the shore mission: the shore world, starting on the dry land).

Starts ``sim_node`` (lockstep, sim time), ``apc_node`` (the shipped policy) and ``recorder_node`` with
``ros2 run``; once the recorder receives every topic of the report and apc_node follows this process's
/cmd_vel, resets the simulator and the controller and drives the mission from that reset (cmd_vel and
the simulator's services at scheduled sim times); then stops everything and writes
runs/mission/<time>/ {bag/, report.md, metrics.json, plot.png}, the report covering the mission from
the reset on. With ``--namespace`` every node (and this driver) runs in that ROS namespace: the
stack's topics and services move under it (apc_common.names), ``/clock`` and ``/diagnostics`` stay.
Then it renders the mission from the bag to video.mp4 (scripts/render_bag.py, 320 x 240) where offscreen
rendering is available, and says in one line why not where it is not; ``--no-video`` skips it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist, Vector3
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from std_srvs.srv import Trigger

from apc_common import names
from apc_common import robot_spec as spec
from apc_common.node_runtime import STREAM_QOS
from apc_controller.evaluation.report import write_report
from apc_controller.guidance import heading_hold_yaw_rate
from apc_controller.path_follower_node import PATH_QOS
from apc_controller.service_calls import call_with_resend
from apc_msgs.srv import InjectFault, SetDisturbance

REPO = Path(__file__).resolve().parents[1]


def start(package: str, executable: str, params: dict, log: Path, namespace: str = "/") -> subprocess.Popen:
    """``ros2 run`` an executable with ROS parameters in ``namespace`` as its own process group, output to ``log``."""
    args = ["ros2", "run", package, executable, "--ros-args", "-r", f"__ns:={namespace}"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    return subprocess.Popen(args, stdout=open(log, "w"), stderr=subprocess.STDOUT, start_new_session=True)


def wait_for_line(log: Path, text: str, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Wait until ``log`` contains ``text``; raise if ``proc`` exits or ``timeout_s`` passes first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in log.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{log.stem} exited with {proc.returncode}:\n{log.read_text()[-2000:]}")
        time.sleep(0.1)
    raise TimeoutError(f"{log.stem} did not print {text!r} within {timeout_s} s")


def stop(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """SIGINT ``proc`` if running, kill it after ``timeout_s``; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def path_from_robot(waypoints_m: list, pose, stamp) -> PathMsg:
    """The mission's waypoints (x forward, y left of the robot, [m]) as a nav_msgs/Path in odom, placed
    at ``pose`` (the robot's geometry_msgs/Pose in odom) at its depth."""
    q = pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    path = PathMsg()
    path.header.stamp, path.header.frame_id = stamp, spec.ODOM_FRAME
    for x, y in waypoints_m:
        waypoint = PoseStamped()
        waypoint.header = path.header
        waypoint.pose.position.x = pose.position.x + x * math.cos(yaw) - y * math.sin(yaw)
        waypoint.pose.position.y = pose.position.y + x * math.sin(yaw) + y * math.cos(yaw)
        waypoint.pose.position.z = pose.position.z
        waypoint.pose.orientation.w = 1.0
        path.poses.append(waypoint)
    return path


class MissionDriver(Node):
    """Publishes the mission's cmd_vel and calls the simulator's services at their sim times, counted
    from :meth:`begin` (a zero command before it). While the mission's ``headings`` set one, the yaw
    rate comes from the heading hold on odom's orientation (guidance.heading_hold_yaw_rate, as in the
    batched shore mission). A mission with a ``path`` phase stops publishing
    cmd_vel at its ``start_s`` and sends path_follower its waypoints, placed at the robot's pose then."""

    def __init__(self, mission: dict, namespace: str = "/") -> None:
        super().__init__(
            "mission_driver", namespace=namespace, parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        self.mission = mission
        self.cmd_pub = self.create_publisher(Twist, names.CMD_VEL, STREAM_QOS)
        self.disturbance = self.create_client(SetDisturbance, names.SIM_SET_DISTURBANCE)
        self.fault = self.create_client(InjectFault, names.SIM_INJECT_FAULT)
        self.sim_reset = self.create_client(Trigger, names.SIM_RESET)
        self.controller_reset = self.create_client(Trigger, names.APC_RESET)
        # The status of this namespace's apc_node (both stacks of a graph publish on /diagnostics).
        self.controller_status = names.diagnostic_name(names.qualify("apc_node", namespace), names.CONTROL_COMPONENT)
        self.pending = sorted(
            [(t, "disturbance", f) for t, f in mission.get("disturbances", [])]
            + [(t, "fault", (i, h)) for t, i, h in mission.get("faults", [])]
        )
        self.commands = sorted(mission["commands"])
        self.headings = sorted(mission.get("headings", []), key=lambda event: event[0])
        self.path = mission.get("path")
        self.path_sent = False
        self.pose = None  # the latest odom pose: where the path phase places its waypoints, the heading hold
        if self.path is not None:
            self.path_pub = self.create_publisher(PathMsg, names.PATH_FOLLOWER_PATH, PATH_QOS)
        self.create_subscription(Odometry, names.ODOM, self._on_odom, qos_profile_sensor_data)
        self.diagnostics: dict[str, str] = {}
        self.create_subscription(DiagnosticArray, names.DIAGNOSTICS, self._on_diagnostics, 10)
        self.create_timer(0.05, self.tick)  # sim-time timer
        self.sim_time_s = 0.0
        self.start_time_s: float | None = None  # sim time of the reset the mission counts from

    @property
    def mission_time_s(self) -> float:
        """Sim time [s] since :meth:`begin` (0.0 before it)."""
        return self.sim_time_s - self.start_time_s if self.start_time_s is not None else 0.0

    def _on_odom(self, msg: Odometry) -> None:
        self.pose = msg.pose.pose

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == self.controller_status:
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def call(self, client, request, what: str, timeout_s: float = 30.0, resend_s: float = 5.0):
        """Call a service, spinning until it answers; an unanswered request is sent again every
        ``resend_s`` (Fast DDS's discovery race, apc_controller.service_calls; the resets called here are
        idempotent). Raise with ``what`` if it does not answer or reports failure."""
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f"{what}: service not available after {timeout_s} s")
        response = call_with_resend(
            client,
            request,
            lambda future, seconds: rclpy.spin_until_future_complete(self, future, timeout_sec=seconds),
            timeout_s,
            resend_s,
            on_resend=lambda: self.get_logger().warning(f"{what}: no answer after {resend_s} s, sending it again"),
        )
        if response is None or not response.success:
            raise RuntimeError(f"{what} failed: {response if response is not None else 'no answer'}")
        return response

    def begin(self) -> None:
        """Reset the simulator and then the controller; the mission clock starts at the reset."""
        self.call(self.sim_reset, Trigger.Request(), self.resolve_service_name(names.SIM_RESET))
        self.sim_time_s = self.get_clock().now().nanoseconds * 1e-9
        self.start_time_s = self.sim_time_s
        self.call(self.controller_reset, Trigger.Request(), self.resolve_service_name(names.APC_RESET))
        self.get_logger().info(f"mission starts at sim time {self.start_time_s:.2f} s")

    def tick(self) -> None:
        """Publish the current mission command and send the disturbance/fault events now due."""
        self.sim_time_s = self.get_clock().now().nanoseconds * 1e-9
        started = self.start_time_s is not None
        if started and self.path is not None and self.mission_time_s >= self.path["start_s"]:
            if not self.path_sent and self.pose is not None:  # from now on path_follower commands
                self.path_pub.publish(
                    path_from_robot(self.path["waypoints_m"], self.pose, self.get_clock().now().to_msg())
                )
                self.path_sent = True
                self.get_logger().info(
                    f"t={self.mission_time_s:.2f} s: path {self.path['waypoints_m']} to path_follower"
                )
        else:
            current = [c for t, c in self.commands if started and t <= self.mission_time_s]
            vx, vy, vz, yaw_rate = current[-1] if current else (0.0, 0.0, 0.0, 0.0)
            heading = [h for t, h in self.headings if started and t <= self.mission_time_s]
            if heading and heading[-1] is not None and self.pose is not None:
                q = self.pose.orientation
                yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
                yaw_rate = float(heading_hold_yaw_rate(yaw, heading[-1]))
            self.cmd_pub.publish(Twist(linear=Vector3(x=vx, y=vy, z=vz), angular=Vector3(z=yaw_rate)))
        while started and self.pending and self.pending[0][0] <= self.mission_time_s:
            _, kind, value = self.pending.pop(0)
            if kind == "disturbance":
                request = SetDisturbance.Request(
                    use_random_process=False, force_n=Vector3(x=value[0], y=value[1], z=value[2])
                )
                self.disturbance.call_async(request)
            else:
                self.fault.call_async(InjectFault.Request(thruster_index=int(value[0]), health=float(value[1])))
            self.get_logger().info(f"t={self.mission_time_s:.2f} s: {kind} {value}")


# Recording has begun once the recorder logged a first message on each of these (run_mission waits
# for them before it resets the stack, so the bag holds the whole mission even when discovery is slow).
REPORT_TOPICS = (names.ODOM, names.CMD_VEL, names.GROUND_TRUTH, names.ACTUATOR_CMD, names.DISTURBANCE_ESTIMATE)


def recorder_has_all(log: Path, namespace: str = "/") -> bool:
    """Whether recorder_node's log shows a first message on every topic of the report (in ``namespace``)."""
    text = log.read_text(errors="replace")
    return all(f"first message on {names.qualify(topic, namespace)}\n" in text for topic in REPORT_TOPICS)


def spin_until(driver: MissionDriver, condition, what: str, procs: dict, timeout_s: float = 60.0) -> None:
    """Spin the driver until ``condition()`` holds; raise if it does not in time or a node died."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"waited {timeout_s:.0f} s for {what}")
        for name, proc in procs.items():
            if proc.poll() is not None:
                raise RuntimeError(f"{name} exited with {proc.returncode} while waiting for {what}")
        rclpy.spin_once(driver, timeout_sec=0.1)


#: The mission video's frame size [px]: small, so that rendering stays a small part of the demo.
VIDEO_WIDTH_PX, VIDEO_HEIGHT_PX = 320, 240


def render_mission_video(bag: Path, video: Path, start_time_s: float, namespace: str) -> Path | None:
    """Render the run from the mission's start to ``video`` with scripts/render_bag.py; the path, or
    None (and one line saying why) when rendering is unavailable or fails. The mission's result does
    not depend on it. A separate process: it picks the OpenGL backend before it imports MuJoCo."""
    command = [
        sys.executable,
        str(REPO / "scripts" / "render_bag.py"),
        str(bag),
        *("-o", str(video), "--start-time-s", repr(start_time_s), "--namespace", namespace),
        *("--width", str(VIDEO_WIDTH_PX), "--height", str(VIDEO_HEIGHT_PX)),
    ]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=1800)
    except subprocess.TimeoutExpired:
        print("[mission] no video.mp4: rendering took longer than 30 min")
        return None
    if done.returncode != 0:
        reason = (done.stderr.strip() or f"render_bag.py exited with {done.returncode}").splitlines()[-1]
        print(f"[mission] no video.mp4: {reason.removeprefix('[render_bag] ERROR: ')}")
        return None
    print(done.stdout.strip().splitlines()[-1].replace("[render_bag]", "[mission] video:", 1))
    return video


def main() -> int:
    """Run the mission and write its report; returns 0 when the report has samples, else 1."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "apc32")
    parser.add_argument(
        "--controller",
        choices=("policy", "allocation", "amphibious"),
        default=None,
        help="apc_node's controller: the policy of --policy, the allocation controller fed by --estimator, or "
        "the amphibious one (--walk-policy on land, --policy in the water); default: the mission's "
        "'controller', else policy",
    )
    parser.add_argument("--walk-policy", type=Path, default=REPO / "policies" / "walk_slope")
    parser.add_argument("--estimator", type=Path, default=REPO / "policies" / "apc32_allocation")
    parser.add_argument("--mission", type=Path, default=REPO / "scripts" / "missions" / "default.json")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--namespace",
        default="/",
        help="ROS namespace of the whole stack (e.g. /robot1): its topics and services move under it",
    )
    parser.add_argument("--no-video", action="store_true", help="do not render video.mp4 from the bag")
    args = parser.parse_args()
    namespace = names.normalize_namespace(args.namespace)
    mission = json.loads(args.mission.read_text())
    controller = args.controller or mission.get("controller", "policy")
    out = args.out or REPO / "runs" / "mission" / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    print(f"[mission] {mission.get('description', args.mission.name)}")
    print(f"[mission] policy {args.policy}, {mission['duration_s']} s of sim time, output {out}")
    if namespace != "/":
        print(f"[mission] namespace {namespace}")

    procs = {}
    try:
        procs["recorder"] = start(
            "apc_controller",
            "recorder_node",
            {"output": str(bag), "use_sim_time": "true"},
            out / "recorder.log",
            namespace,
        )
        procs["apc"] = start(
            "apc_controller",
            "apc_node",
            {
                "policy_path": str(args.policy),
                "controller": controller,
                "estimator_path": str(args.estimator),
                "walk_policy_path": str(args.walk_policy),
                "use_sim_time": "true",
            },
            out / "apc_node.log",
            namespace,
        )
        if "path" in mission:
            procs["path_follower"] = start(
                "apc_controller",
                "path_follower",
                {"use_sim_time": "true", "path_speed_mps": mission["path"].get("speed_mps", 0.3)},
                out / "path_follower.log",
                namespace,
            )
            wait_for_line(out / "path_follower.log", "path_follower started", procs["path_follower"])
        wait_for_line(out / "recorder.log", "recorder_node started", procs["recorder"])
        wait_for_line(out / "apc_node.log", "apc_node started", procs["apc"])
        rclpy.init()
        driver = MissionDriver(mission, namespace)
        procs["sim"] = start(
            "apc_sim",
            "sim_node",
            {"mode": "lockstep", "seed": args.seed, **mission.get("sim_parameters", {})},
            out / "sim_node.log",
            namespace,
        )
        wait_for_line(out / "sim_node.log", "sim_node started", procs["sim"])
        spin_until(
            driver,
            lambda: recorder_has_all(out / "recorder.log", namespace),
            f"the recorder to receive {', '.join(names.qualify(t, namespace) for t in REPORT_TOPICS)}",
            procs,
        )
        spin_until(
            driver,
            lambda: driver.diagnostics.get("cmd_vel_timed_out") == "false",
            f"apc_node to follow the mission's {names.qualify(names.CMD_VEL, namespace)} (its /diagnostics)",
            procs,
        )
        if "path" in mission:
            spin_until(
                driver,
                lambda: driver.path_pub.get_subscription_count() > 0,
                f"path_follower to subscribe to {names.qualify(names.PATH_FOLLOWER_PATH, namespace)}",
                procs,
            )
        driver.begin()
        wall_start = time.monotonic()
        while driver.mission_time_s < mission["duration_s"]:
            rclpy.spin_once(driver, timeout_sec=0.1)
            for name, proc in procs.items():
                if proc.poll() is not None:
                    raise RuntimeError(f"{name} died (exit {proc.returncode}); see {out / (name + '.log')}")
            if time.monotonic() - wall_start > 10 * mission["duration_s"] + 60:
                raise TimeoutError("the mission ran far slower than real time; is the simulator advancing?")
        wall_s = time.monotonic() - wall_start
        start_time_s = driver.start_time_s
        driver.destroy_node()
        rclpy.shutdown()
    finally:
        for name in ("path_follower", "sim", "apc", "recorder"):
            if name in procs:
                stop(procs[name])
    print(
        f"[mission] {mission['duration_s']:.0f} s of sim time in {wall_s:.1f} s wall "
        f"({mission['duration_s'] / wall_s:.1f}x real time)"
    )
    controlled_by = {
        "policy": args.policy.name,
        "allocation": f"the allocation controller ({args.estimator.name})",
        "amphibious": f"the amphibious controller ({args.walk_policy.name} + {args.policy.name})",
    }[controller]
    result = write_report(
        bag,
        out,
        title=f"APC mission: {args.mission.stem} with {controlled_by}"
        + (f" in {namespace}" if namespace != "/" else ""),
        start_time_s=start_time_s,
        namespace=namespace,
    )
    print((out / "report.md").read_text())
    video = None if args.no_video else render_mission_video(bag, out / "video.mp4", start_time_s, namespace)
    print(
        f"[mission] report: {out / 'report.md'}  plot: {out / 'plot.png'}  bag: {bag}"
        + (f"  video: {video}" if video else "")
    )
    return 0 if result["samples"] > 0 else 1


if __name__ == "__main__":
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    sys.exit(main())
