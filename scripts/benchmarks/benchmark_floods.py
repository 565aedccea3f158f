#!/usr/bin/env python3
"""The lockstep loop under a flood of invalid commands (printed, not a test).

    source scripts/env.sh && python scripts/benchmarks/benchmark_floods.py [--policy DIR] [--rate 15000]

Starts sim_node (lockstep) and apc_node (the shipped policy), measures the loop's speed (sim seconds
per wall second, from /clock) for --seconds clean, then while scripts/benchmarks/flood.py floods
/apc/actuator_cmd with NaN commands at --rate, then clean again, then while it floods /cmd_vel.
Prints each rate, its ratio to the clean rate before it, and the watchdog trips and rejection
counts the nodes report on /diagnostics. Target: >= 50 % of the clean rate, no watchdog trip.
The flooder takes about one core itself: on a 2-core machine the stack has the other.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TARGET_RATIO = 0.5


class Listener:
    """The latest /clock and every /diagnostics status of the stack, in a background thread."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("apc_flood_benchmark", context=self.ctx)
        self.sim_time_s, self.diagnostics = -1.0, {}
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_clock(self, msg) -> None:
        self.sim_time_s = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            self.diagnostics[status.name.split(":")[0]] = {kv.key: kv.value for kv in status.values}

    def rate(self, seconds: float) -> float:
        """Sim seconds per wall second over ``seconds`` of wall time."""
        t0_wall, t0_sim = time.monotonic(), self.sim_time_s
        time.sleep(seconds)
        return (self.sim_time_s - t0_sim) / (time.monotonic() - t0_wall)

    def close(self) -> None:
        """Stop the spin thread and shut the context down."""
        import rclpy

        self.stop.set()
        self.thread.join(2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def start(cmd: list[str]) -> subprocess.Popen:
    """Start ``cmd`` in the repository root, output discarded."""
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "apc32")
    parser.add_argument("--rate", type=float, default=15000.0, help="flood messages per second")
    parser.add_argument("--seconds", type=float, default=5.0, help="wall seconds measured per phase")
    args = parser.parse_args()
    load = os.getloadavg()
    print(f"[floods] {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}", flush=True)
    listener = Listener()
    apc = start(
        [
            "ros2",
            "run",
            "apc_controller",
            "apc_node",
            "--ros-args",
            "-p",
            "use_sim_time:=true",
            "-p",
            f"policy_path:={args.policy}",
            "-p",
            "cmd_vel_timeout_s:=1000.0",
        ]
    )
    time.sleep(10.0)  # torch and the bundle load before the simulator starts
    sim = start(["ros2", "run", "apc_sim", "sim_node", "--ros-args", "-p", "lockstep_timeout_s:=1.0"])
    try:
        while listener.sim_time_s < 2.0:
            time.sleep(0.1)
        for topic in ("/apc/actuator_cmd", "/cmd_vel"):
            clean = listener.rate(args.seconds)
            flood = start(
                [
                    sys.executable,
                    str(REPO / "scripts" / "benchmarks" / "flood.py"),
                    "--topic",
                    topic,
                    "--rate",
                    str(args.rate),
                    "--seconds",
                    str(args.seconds + 2.0),
                ]
            )
            time.sleep(1.5)  # the flooder's start-up
            flooded = listener.rate(args.seconds)
            flood.wait(60)
            time.sleep(2.0)
            ratio = flooded / clean if clean > 0 else float("nan")
            print(
                f"[floods] {topic} at {args.rate:.0f} msg/s: clean {clean:.2f}x real time, flooded {flooded:.2f}x "
                f"= {100 * ratio:.0f} % (target >= {100 * TARGET_RATIO:.0f} %)",
                flush=True,
            )
        sim_diag, apc_diag = listener.diagnostics.get("sim_node", {}), listener.diagnostics.get("apc_node", {})
        print(
            f"[floods] sim_node: {sim_diag.get('commands_rejected_total')} commands rejected, "
            f"{sim_diag.get('watchdog_trips_total')} watchdog trips; apc_node: "
            f"{apc_diag.get('cmd_vel_rejected_total')} /cmd_vel rejected, "
            f"{apc_diag.get('missed_ticks_total')} ticks missed",
            flush=True,
        )
    finally:
        for proc in (apc, sim):
            proc.terminate()
            proc.wait(15)
        listener.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
