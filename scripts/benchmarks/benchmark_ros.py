#!/usr/bin/env python3
"""Benchmark of the ROS 2 stack (sim_node + apc_node over Fast DDS).

  source scripts/env.sh && python scripts/benchmarks/benchmark_ros.py \
      [--policy DIR] [--lockstep-sim-s 20] [--realtime-s 10]

Prints, with the targets:
  1. apc_node compute per tick, p50 / p99: in-process timing (this process) of what one controller
     step does (ControllerStep.step: observation build, policy, action mapping), for the policy and for
     controller:=allocation (estimator, velocity loop, allocation), and the policy's figure measured
     inside the running apc_node and reported on /diagnostics;
  2. lockstep sim + controller speed as a multiple of real time (sim seconds / wall seconds);
  3. realtime mode (real_time_factor 1): p99 of |period - 20 ms| of the /clock and /joint_states
     arrival times in a subscriber.
The policy is policies/apc32 when it exists, else a smoke bundle trained on the spot (~20 s).
Figures depend on the machine and its load (printed): compare runs on the same machine.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
TARGETS = {"compute_p99_ms": 2.0, "lockstep_rtf": 3.0, "jitter_p99_ms": 2.0}


def smoke_bundle(tmp: Path) -> Path:
    """Train and export an apc32 smoke bundle under ``tmp`` (~20 s); returns the bundle directory."""
    print("[bench] no policies/apc32: training a smoke bundle (~20 s)", flush=True)
    subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "train.py"),
            "--config",
            "apc32",
            "--smoke",
            "--quiet",
            "--threads",
            "1",
            "--runs",
            str(tmp / "runs"),
            "--export",
            str(tmp / "bundle"),
        ],
        check=True,
        cwd=REPO,
        stdout=subprocess.DEVNULL,
    )
    return tmp / "bundle"


def sleep_lateness(seconds: float) -> np.ndarray:
    """How late a plain Python 50 Hz sleep loop wakes up [s]: the floor the machine sets on any jitter."""
    late, deadline = [], time.monotonic()
    for _ in range(int(seconds / 0.02)):
        deadline += 0.02
        while (now := time.monotonic()) < deadline:
            time.sleep(min(deadline - now, 0.1))
        late.append(time.monotonic() - deadline)
    return np.array(late)


def in_process_compute(policy: Path, ticks: int, controller_kind: str = "policy") -> np.ndarray:
    """Seconds per controller step (ControllerStep.step: observation, policy or allocation, action
    mapping), timed in this process on states of the simulator. ``controller_kind`` as apc_node's
    ``controller`` parameter; for "allocation" ``policy`` is the estimator bundle."""
    import torch

    from apc_controller.allocation.controller import AllocationPolicy
    from apc_controller.controller_step import ControllerStep
    from apc_controller.learning.bundle import PolicyBundle
    from apc_sim.simulator import Simulator

    torch.set_num_threads(1)
    sim = Simulator(seed=0)
    bundle = PolicyBundle(policy)
    controller = ControllerStep(AllocationPolicy(bundle) if controller_kind == "allocation" else bundle, 1)
    cmd, times = np.array([0.5, 0.0, 0.0, 0.0]), []
    try:
        for k in range(ticks + 50):
            sensors = sim.sensors()
            t0 = time.perf_counter()
            out = controller.step(sensors, cmd)
            if k >= 50:  # warm-up excluded
                times.append(time.perf_counter() - t0)
            sim.apply_command(out.joint_targets_rad[0], out.thrusts_n[0])
    finally:
        sim.close()
    return np.array(times)


class Listener:
    """Arrival times (monotonic) of /clock and /joint_states, sim time, apc_node's /diagnostics."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, QoSReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("apc_benchmark_listener", context=self.ctx)
        self.lock = threading.Lock()
        self.clock, self.joints, self.diag = [], [], []
        self.node.create_subscription(Clock, "/clock", self._on_clock, 100)
        best_effort = QoSProfile(depth=100, reliability=QoSReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(JointState, "/joint_states", self._on_joints, best_effort)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.stop.is_set():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self.stop.is_set():
                    return
                raise

    def _on_clock(self, msg):
        with self.lock:
            self.clock.append((time.monotonic(), msg.clock.sec + msg.clock.nanosec * 1e-9))

    def _on_joints(self, msg):
        with self.lock:
            self.joints.append(time.monotonic())

    def _on_diag(self, msg):
        values = {kv.key: kv.value for kv in msg.status[0].values}
        with self.lock:
            self.diag.append(values)

    def sim_time(self) -> float:
        """The latest /clock time [s], or -1.0 before the first /clock message."""
        with self.lock:
            return self.clock[-1][1] if self.clock else -1.0

    def reset(self):
        """Forget the recorded /clock, /joint_states and /diagnostics samples."""
        with self.lock:
            self.clock.clear()
            self.joints.clear()
            self.diag.clear()

    def close(self):
        """Stop the spin thread, destroy the node and shut down its rclpy context."""
        import rclpy

        self.stop.set()
        self.thread.join(2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def start(cmd: list[str]) -> subprocess.Popen:
    """Start ``cmd`` in the repository root as its own process group, output discarded."""
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def stop(procs) -> None:
    """SIGINT the running processes, then SIGKILL the process group of any still alive after 15 s."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def wait(predicate, timeout, what):
    """Poll ``predicate`` every 20 ms; exit with a message naming ``what`` after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise SystemExit(f"[bench] timed out waiting for {what}")
        time.sleep(0.02)


def run_stack(listener: Listener, policy: Path, sim_params: list[str], warmup_sim_s: float, measure):
    """Run sim_node + apc_node, wait for ``warmup_sim_s`` of sim time, return ``measure()``; then stop both."""
    sim = start(["ros2", "run", "apc_sim", "sim_node", "--ros-args", *sim_params])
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
            f"policy_path:={policy}",
        ]
    )
    try:
        wait(lambda: listener.sim_time() >= warmup_sim_s, 180, f"sim time {warmup_sim_s} s")
        return measure()
    finally:
        stop([apc, sim])


def main() -> int:
    """Run the three benchmarks and print each figure beside its target; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=None)
    parser.add_argument(
        "--estimator",
        type=Path,
        default=REPO / "policies" / "apc32_allocation",
        help="the allocation controller's estimator bundle (the policy's bundle where it does not exist)",
    )
    parser.add_argument("--ticks", type=int, default=2000, help="in-process compute samples")
    parser.add_argument("--lockstep-sim-s", type=float, default=20.0)
    parser.add_argument("--realtime-s", type=float, default=10.0)
    args = parser.parse_args()

    tmp = tempfile.TemporaryDirectory(prefix="apc_bench_")
    policy = args.policy or (REPO / "policies" / "apc32")
    if not (policy / "manifest.json").is_file():
        policy = smoke_bundle(Path(tmp.name))
    load = os.getloadavg()
    print(
        f"[bench] policy {policy}; machine: {os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} "
        f"{load[2]:.2f} (other processes compete for the CPUs: figures are lower bounds of an idle machine)"
    )

    estimator = args.estimator if (args.estimator / "manifest.json").is_file() else policy
    for kind, bundle in (("policy", policy), ("allocation", estimator)):
        times = in_process_compute(bundle, args.ticks, kind) * 1e3
        c50, c99 = np.percentile(times, [50, 99])
        print(
            f"[bench] 1. controller compute per tick, controller:={kind} (in-process, {times.size} ticks): p50 "
            f"{c50:.3f} ms, p99 {c99:.3f} ms, max {times.max():.3f} ms   (target p99 <= "
            f"{TARGETS['compute_p99_ms']} ms)"
        )

    listener = Listener()
    try:

        def lockstep():
            t0_wall, t0_sim = time.monotonic(), listener.sim_time()
            wait(
                lambda: listener.sim_time() >= t0_sim + args.lockstep_sim_s,
                60 + 20 * args.lockstep_sim_s,
                "the lockstep run",
            )
            rtf = (listener.sim_time() - t0_sim) / (time.monotonic() - t0_wall)
            wait(lambda: any(int(d.get("steps_in_window", 0)) > 0 for d in listener.diag), 10, "/diagnostics")
            return rtf, [d for d in listener.diag if int(d.get("steps_in_window", 0)) > 0]

        rtf, diags = run_stack(listener, policy, [], 1.0, lockstep)
        print(
            f"[bench] 2. lockstep sim + controller: {rtf:.2f} x real time over {args.lockstep_sim_s:.0f} s of sim "
            f"time   (target >= {TARGETS['lockstep_rtf']} x)"
        )
        p50 = np.median([float(d["compute_p50_ms"]) for d in diags])
        p99 = max(float(d["compute_p99_ms"]) for d in diags)
        print(
            f"[bench]    inside apc_node (/diagnostics, {len(diags)} windows): compute p50 {p50:.3f} ms, "
            f"worst-window p99 {p99:.3f} ms, deadline misses {diags[-1]['deadline_misses_total']}, "
            f"missed ticks {diags[-1]['missed_ticks_total']}"
        )

        listener.reset()

        def realtime():
            # Measure once the controller runs (its start-up, torch import, competes for the CPUs).
            wait(lambda: any(int(d.get("steps_in_window", 0)) > 0 for d in listener.diag), 120, "the controller")
            time.sleep(1.0)
            listener.reset()
            time.sleep(args.realtime_s)
            with listener.lock:
                clock = np.array([t for t, _ in listener.clock])
                joints = np.array(listener.joints)
            return clock, joints

        clock, joints = run_stack(
            listener, policy, ["-p", "mode:=realtime", "-p", "real_time_factor:=1.0"], 0.5, realtime
        )
        for name, arrivals in (("/clock", clock), ("/joint_states", joints)):
            periods = np.diff(arrivals) * 1e3
            jitter = np.abs(periods - 20.0)
            print(
                f"[bench] 3. realtime 50 Hz, {name} arrivals ({periods.size} periods): mean period "
                f"{periods.mean():.3f} ms, jitter p50 {np.percentile(jitter, 50):.3f} ms, p99 "
                f"{np.percentile(jitter, 99):.3f} ms, max {jitter.max():.3f} ms   "
                f"(target p99 <= {TARGETS['jitter_p99_ms']} ms)"
            )
        late = sleep_lateness(4.0) * 1e3
        print(
            f"[bench]    machine floor: a plain Python 50 Hz sleep loop here wakes late by p50 "
            f"{np.percentile(late, 50):.3f} ms, p99 {np.percentile(late, 99):.3f} ms, max {late.max():.3f} ms"
        )
    finally:
        listener.close()
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
