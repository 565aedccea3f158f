#!/usr/bin/env python3
"""Does recorder_node lose messages when its process stalls? The fault-campaign bar, measured.

  source scripts/env.sh && python scripts/benchmarks/recorder_stall.py \
      [--runs 3] [--sim-s 60] [--stall-s 1.0] [--policy policies/apc32] [--compression zstd|none]

Per run: recorder_node, apc_node and sim_node (lockstep) over Fast DDS, started with ``ros2 run``, plus
this process as a reference subscriber (reliable, deep queue) and a /cmd_vel publisher (STREAM_QOS,
50 Hz of wall time). The simulator holds tick 0 until /odom has 3 subscriptions (apc_node, recorder,
reference); the reference joins once the recorder has subscribed to every per-tick topic. Half-way
through ``--sim-s`` of **sim time** the recorder's process group gets SIGSTOP, ``--stall-s`` of wall
time later SIGCONT. At the end the simulator and apc_node are stopped first, then the recorder gets
SIGINT (a clean stop), and its bag is compared with what was published, counted from the first
recorded message of each publisher ("from tick"; "before" counts what came earlier, while the
recorder was still discovering that publisher: start-up, not the stall):

  - sim topics (/imu /odom /thrust_feedback /joint_states /sim/ground_truth): the simulator publishes
    each of them once per tick, so "published" is every tick from there to the last one seen (tick 0
    is republished while held, an unknown number of times, and left out);
  - apc topics and /diagnostics (two publishers, told apart by their status name): "published" is
    what the reference or the bag received (stamps > 0);
  - /cmd_vel: what this process published once the recorder and apc_node had matched it.

Prints per topic published / recorded / lost, and the total lost over all runs (the bar: 0), and per
run the recorder's CPU and the bag's size and chunks (``--compression``: the recorder's parameter).
Exit code 0 when nothing was lost, 1 otherwise.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TICK_NS = 20_000_000
SIM_TOPICS = ("/imu", "/odom", "/thrust_feedback", "/joint_states", "/sim/ground_truth")
APC_TOPICS = ("/apc/actuator_cmd", "/apc/disturbance_estimate")
STAMPED = {
    "/imu": "sensor_msgs/msg/Imu",
    "/odom": "nav_msgs/msg/Odometry",
    "/thrust_feedback": "apc_msgs/msg/ThrustFeedback",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/sim/ground_truth": "apc_msgs/msg/SimGroundTruth",
    "/apc/actuator_cmd": "apc_msgs/msg/ActuatorCommand",
    "/apc/disturbance_estimate": "apc_msgs/msg/DisturbanceEstimate",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}
CMD_VEL_PERIOD_S = 0.02


def header_stamp_ns(cdr: bytes) -> int:
    """header.stamp [ns] of a CDR message whose first field is a std_msgs/Header (little endian)."""
    return int.from_bytes(cdr[4:8], "little", signed=True) * 1_000_000_000 + int.from_bytes(cdr[8:12], "little")


def message_key(topic: str, cdr: bytes) -> tuple[str, int]:
    """(source, header stamp [ns]) of a stamped message. The source is "" except on /diagnostics, where
    several nodes publish (each on its own clock): the first status's name, e.g. "sim_node: simulation"."""
    source = ""
    if topic == "/diagnostics":
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(cdr, DiagnosticArray)
        source = msg.status[0].name if msg.status else ""
    return source, header_stamp_ns(cdr)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s] (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class LoggedProcess:
    """``ros2 run`` as its own process group (so all of it can be stopped), output kept in a thread."""

    def __init__(self, name: str, package: str, executable: str, params: dict) -> None:
        args = ["ros2", "run", package, executable, "--ros-args"]
        for key, value in params.items():
            args += ["-p", f"{key}:={value}"]
        self.name = name
        self.lines: list[str] = []
        self.proc = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True, cwd=REPO
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def wait_for(self, pattern: str, timeout_s: float = 60.0) -> str:
        """Wait until a line matches ``pattern``; raise if the process exits or time runs out first."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if rx.search(line):
                    return line
            if self.proc.poll() is not None:
                raise RuntimeError(f"{self.name} exited ({self.proc.returncode}):\n" + "\n".join(self.lines[-30:]))
            time.sleep(0.05)
        raise TimeoutError(f"{self.name} did not print {pattern!r} in {timeout_s} s:\n" + "\n".join(self.lines[-30:]))

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to the process group (``ros2 run`` and the node)."""
        os.killpg(self.proc.pid, sig)

    def stop(self, timeout_s: float = 30.0) -> int:
        """SIGINT, wait (kill after ``timeout_s``); returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.signal_group(signal.SIGKILL)
                self.proc.wait()
        self._reader.join(2.0)
        return self.proc.returncode


class Reference:
    """This process's participant: reliable deep-queue raw subscriptions (header stamps), /clock, and
    a /cmd_vel publisher whose sends are counted."""

    def __init__(self) -> None:
        import rclpy
        from geometry_msgs.msg import Twist
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from apc_common.node_runtime import STREAM_QOS
        from apc_controller.recorder_node import get_message

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("apc_recorder_stall_reference", context=self.ctx)
        deep = QoSProfile(history=QoSHistoryPolicy.KEEP_LAST, depth=5000, reliability=QoSReliabilityPolicy.RELIABLE)
        self.keys: dict[str, list[tuple[str, int]]] = collections.defaultdict(list)  # topic -> message_key()s
        self.arrival_s: dict[tuple[str, int], float] = {}  # key -> when it first arrived here (monotonic) [s]
        self.sim_time_s = -1.0
        for topic, msgtype in STAMPED.items():
            self.node.create_subscription(get_message(msgtype), topic, self._on(topic), deep, raw=True)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 100)
        self.cmd_pub = self.node.create_publisher(Twist, "/cmd_vel", STREAM_QOS)
        self.cmd_msg = Twist()
        self.cmd_msg.linear.x = 0.3
        self.cmd_sent = 0
        self.cmd_on = False
        self.node.create_timer(CMD_VEL_PERIOD_S, self._send_cmd)  # wall clock: no use_sim_time here
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _on(self, topic: str):
        def take(data: bytes) -> None:
            key = message_key(topic, data)
            self.keys[topic].append(key)
            self.arrival_s.setdefault(key, time.monotonic())

        return take

    def _on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _send_cmd(self) -> None:
        if self.cmd_on:
            self.cmd_pub.publish(self.cmd_msg)
            self.cmd_sent += 1

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def wait_sim_time(self, t_s: float, proc: list[LoggedProcess], timeout_s: float) -> None:
        """Wait until /clock reaches ``t_s`` [s]; raise when a node exits or time runs out."""
        deadline = time.monotonic() + timeout_s
        while self.sim_time_s < t_s:
            for p in proc:
                if p.proc.poll() is not None:
                    raise RuntimeError(f"{p.name} exited ({p.proc.returncode}):\n" + "\n".join(p.lines[-30:]))
            if time.monotonic() > deadline:
                raise TimeoutError(f"sim time {self.sim_time_s:.2f} s after {timeout_s} s, waiting for {t_s} s")
            time.sleep(0.02)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        import rclpy

        self._stop.set()
        self._thread.join(2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def bag_keys(bag: Path) -> tuple[dict[str, list[tuple[str, int]]], int, dict]:
    """Per topic the message_key()s in the bag (for /cmd_vel, ("", 0)s); its message count; MCAP stats."""
    from mcap.reader import make_reader

    mcap_file = next(bag.glob("*.mcap"))
    stamps: dict[str, list[tuple[str, int]]] = collections.defaultdict(list)
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        for _, channel, message in reader.iter_messages():
            topic = channel.topic
            stamps[topic].append(message_key(topic, message.data) if topic in STAMPED else ("", 0))
    stats = {
        "bytes": mcap_file.stat().st_size,
        "chunks": summary.statistics.chunk_count if summary else -1,
        "compression": ",".join(sorted({c.compression or "none" for c in summary.chunk_indexes})) if summary else "?",
        "raw_bytes": sum(c.uncompressed_size for c in summary.chunk_indexes) if summary else 0,
    }
    return stamps, sum(len(v) for v in stamps.values()), stats


def compare(
    ref: Reference, bag: dict[str, list[tuple[str, int]]], sim_start_s: float, sim_stop_s: float
) -> tuple[dict[str, tuple], dict[str, list[str]]]:
    """topic -> (first recorded, published before it, published, recorded, lost) and topic -> what the
    lost messages were (a tick, or a stamp and when the reference got it relative to the start and the
    stop of sim_node, monotonic ``sim_start_s`` / ``sim_stop_s``).

    Counted from the first recorded message of each publisher: before it, the recorder was still
    discovering that publisher (reported as "before"). The module docstring says what "published" is.
    """
    rows, missing = {}, {}
    last_tick = max((s // TICK_NS for t in SIM_TOPICS for _, s in ref.keys[t] + bag.get(t, [])), default=0)
    for topic in SIM_TOPICS:
        recorded = collections.Counter(s // TICK_NS for _, s in bag.get(topic, []) if s > 0)
        first = min(recorded, default=last_tick + 1)
        gone = [f"tick {k}" for k in range(first, last_tick + 1) if recorded[k] == 0]
        rows[topic] = (str(first), first - 1, last_tick - first + 1, sum(recorded.values()), len(gone))
        missing[topic] = gone
    for topic in (*APC_TOPICS, "/diagnostics"):
        recorded = collections.Counter(k for k in bag.get(topic, []) if k[1] > 0)
        first = {}  # source -> its first recorded stamp
        for source, stamp in recorded:
            first[source] = min(stamp, first.get(source, stamp))
        seen = collections.Counter(k for k in ref.keys[topic] if k[1] > 0)
        before = sum(n for k, n in seen.items() if k[1] < first.get(k[0], 2**63))
        published = collections.Counter({k: n for k, n in seen.items() if k[1] >= first.get(k[0], 2**63)}) | recorded
        gone = sorted((published - recorded).elements())
        label = str(round(first[""] / TICK_NS)) if list(first) == [""] else f"{len(first)} nodes"
        rows[topic] = (label, before, sum(published.values()), sum(recorded.values()), len(gone))
        missing[topic] = [
            f"{source or topic} stamp {stamp * 1e-9:.2f} s, got at sim_node start"
            f"{ref.arrival_s.get((source, stamp), math.nan) - sim_start_s:+.2f} s"
            for source, stamp in gone
        ]
    sent, recorded = ref.cmd_sent, len(bag.get("/cmd_vel", []))
    rows["/cmd_vel"] = ("all", 0, sent, recorded, max(0, sent - recorded))
    return rows, missing


def run_once(
    index: int, policy: Path, sim_s: float, stall_s: float, workdir: Path, compression: str = "zstd"
) -> dict[str, tuple[int, int, int]]:
    """One run (see the module docstring) with the recorder's ``compression``; returns the per-topic comparison."""
    bag = workdir / f"bag{index}"
    procs: list[LoggedProcess] = []
    ref = None
    try:
        recorder = LoggedProcess(
            "recorder_node",
            "apc_controller",
            "recorder_node",
            {"output": bag, "use_sim_time": "true", "compression": compression},
        )
        procs.append(recorder)
        recorder.wait_for("recorder_node started")
        apc = LoggedProcess("apc_node", "apc_controller", "apc_node", {"policy_path": policy, "use_sim_time": "true"})
        procs.append(apc)
        apc.wait_for("apc_node started", timeout_s=90)
        # The simulator holds tick 0 until /odom has 3 subscriptions; the reference's is the third and
        # comes once the recorder has subscribed to every per-tick topic, so it can have every tick.
        sim = LoggedProcess(
            "sim_node", "apc_sim", "sim_node", {"mode": "lockstep", "lockstep_wait_for_subscribers": 3, "seed": index}
        )
        procs.append(sim)
        sim.wait_for("sim_node started")
        sim_start_s = time.monotonic()
        for topic in (*SIM_TOPICS, *APC_TOPICS, "/diagnostics"):
            recorder.wait_for(rf"subscribed to {re.escape(topic)} ")
        time.sleep(0.5)  # and matched (discovery runs on both sides)
        ref = Reference()
        recorder.wait_for(r"subscribed to /cmd_vel ")
        deadline = time.monotonic() + 30
        while ref.cmd_pub.get_subscription_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.02)  # /cmd_vel is counted once apc_node and the recorder hear it
        ref.cmd_on = True
        ref.wait_sim_time(0.1, procs, timeout_s=60)
        wall0, cpu0 = time.monotonic(), cpu_seconds(recorder.proc.pid)
        ref.wait_sim_time(sim_s / 2, procs, timeout_s=10 * sim_s)
        stall_from_s = ref.sim_time_s
        recorder.signal_group(signal.SIGSTOP)
        time.sleep(stall_s)
        stall_to_s = ref.sim_time_s
        recorder.signal_group(signal.SIGCONT)
        ref.wait_sim_time(sim_s, procs, timeout_s=10 * sim_s)
        wall_s = time.monotonic() - wall0
        recorder_cores = (cpu_seconds(recorder.proc.pid) - cpu0) / wall_s
        ref.cmd_on = False
        sim_stop_s = time.monotonic()
        sim.stop()
        apc.stop()
        time.sleep(0.5)  # the reference takes the last messages
        rc = recorder.stop()
        if rc != 0:
            raise RuntimeError(f"recorder_node exited {rc}:\n" + "\n".join(recorder.lines[-30:]))
        drained = next((ln for ln in recorder.lines if "drained" in ln), "drained nothing")
        stamps, total, stats = bag_keys(bag)
        rows, missing = compare(ref, stamps, sim_start_s, sim_stop_s)
        print(
            f"\n[run {index + 1}] {sim_s:.0f} s of sim time in {wall_s:.1f} s wall ({sim_s / wall_s:.1f}x real time); "
            f"SIGSTOP for {stall_s:.1f} s wall at sim {stall_from_s:.2f}-{stall_to_s:.2f} s "
            f"({(stall_to_s - stall_from_s) / 0.02:.0f} ticks published meanwhile)",
            flush=True,
        )
        print(
            f"  recorder: {recorder_cores:.2f} CPU cores; {drained.split(']')[-1].strip()}; bag {total} messages, "
            f"{stats['bytes']} bytes, {stats['chunks']} chunks ({stats['compression']}; "
            f"{stats['raw_bytes']} bytes of chunk data uncompressed)"
        )
        print(f"  {'topic':28s} {'from tick':>9s} {'before':>6s} {'published':>9s} {'recorded':>9s} {'lost':>5s}")
        for topic, (first, before, pub, recd, lost) in rows.items():
            gone = "; ".join(missing.get(topic, [])[:6])
            print(
                f"  {topic:28s} {first:>9s} {before:6d} {pub:9d} {recd:9d} {lost:5d}"
                + (f"   lost: {gone}" if gone else "")
            )
        return rows
    finally:
        if ref is not None:
            ref.close()
        for p in procs:
            if p.proc.poll() is None:
                p.signal_group(signal.SIGCONT)
                p.signal_group(signal.SIGKILL)
                p.proc.wait()


def main() -> int:
    """Run the bar and print the figures; exit 0 when no message was lost."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--sim-s", type=float, default=60.0, help="sim time per run [s]")
    parser.add_argument("--stall-s", type=float, default=1.0, help="SIGSTOP of the recorder, wall time [s]")
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "apc32")
    parser.add_argument("--compression", choices=("zstd", "none"), default="zstd", help="the recorder's chunks")
    args = parser.parse_args()
    if not (args.policy / "manifest.json").is_file():
        print(f"[recorder_stall] ERROR: no policy bundle at {args.policy}", file=sys.stderr)
        return 1
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(
        f"[recorder_stall] {args.runs} runs x {args.sim_s:.0f} s sim time, {args.stall_s:.1f} s SIGSTOP each; "
        f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    totals: dict[str, list[int]] = collections.defaultdict(lambda: [0, 0, 0, 0])
    with tempfile.TemporaryDirectory(prefix="recorder_stall_") as tmp:
        for index in range(args.runs):
            rows = run_once(index, args.policy, args.sim_s, args.stall_s, Path(tmp), args.compression)
            for topic, row in rows.items():
                totals[topic] = [a + b for a, b in zip(totals[topic], row[1:])]
    print(f"\n[recorder_stall] all {args.runs} runs:")
    print(f"  {'topic':28s} {'before':>6s} {'published':>9s} {'recorded':>9s} {'lost':>5s}")
    for topic, (before, pub, recd, lost) in totals.items():
        print(f"  {topic:28s} {before:6d} {pub:9d} {recd:9d} {lost:5d}")
    before = sum(row[0] for row in totals.values())
    published = sum(row[1] for row in totals.values())
    lost = sum(row[3] for row in totals.values())
    print(
        f"[recorder_stall] lost {lost} of {published} messages (bar: 0); {before} published before the recorder "
        "had discovered their publisher (start-up, not counted)"
    )
    return 0 if lost == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
