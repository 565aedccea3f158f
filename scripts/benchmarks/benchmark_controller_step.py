#!/usr/bin/env python3
"""One controller step on torch vs onnxruntime, timed side by side (printed, not a test).

    source scripts/env.sh && python scripts/benchmarks/benchmark_controller_step.py \
        [--policy policies/apc32] [--ticks 2000] [--block 50] [--threads 1]

Records ``--ticks`` sensor readings of the simulator driven by the policy (swimming forward at 0.5 m/s),
then steps two fresh ControllerStep instances through the same readings, one over the bundle's torch
modules (apc_node ``backend:=torch``) and one over its controller.onnx (``backend:=onnxruntime``).
Each step is what apc_node computes per tick: observation, history, student -> policy -> predictor,
action mapping. The two are timed interleaved (alternating blocks of ``--block`` ticks), so that
machine load affects both alike, with ``--threads`` intra-op threads each. Prints p50 / p99 / mean per
backend, the ratio torch / onnxruntime, and the largest difference of their commands.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch

from apc_controller.controller_step import ControllerStep
from apc_controller.deploy.onnx_policy import OnnxPolicy
from apc_controller.learning.bundle import PolicyBundle
from apc_sim.simulator import Simulator

REPO = Path(__file__).resolve().parents[2]
WARM_UP_TICKS = 50
COMMAND = np.array([0.5, 0.0, 0.0, 0.0])


def record_sensors(bundle: PolicyBundle, ticks: int) -> list:
    """``ticks`` sensor readings of the simulator in closed loop with ``bundle`` (torch)."""
    sim, controller, readings = Simulator(seed=0), ControllerStep(bundle, 1), []
    try:
        for _ in range(ticks):
            readings.append(sim.sensors())
            out = controller.step(readings[-1], COMMAND)
            sim.apply_command(out.joint_targets_rad[0], out.thrusts_n[0])
    finally:
        sim.close()
    return readings


def time_block(controller: ControllerStep, readings: list, times: list, thrusts: list) -> None:
    """Step ``controller`` through ``readings``, appending each step's seconds and thrusts [N]."""
    for sensors in readings:
        t0 = time.perf_counter()
        out = controller.step(sensors, COMMAND)
        times.append(time.perf_counter() - t0)
        thrusts.append(out.thrusts_n[0])


def main(argv=None) -> int:
    """Time both backends on the same readings and print the figures; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "apc32")
    parser.add_argument("--ticks", type=int, default=2000, help="recorded sensor ticks")
    parser.add_argument("--block", type=int, default=50, help="ticks per interleaved block")
    parser.add_argument("--threads", type=int, default=1, help="intra-op threads of torch and onnxruntime")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    bundle = PolicyBundle(args.policy)
    readings = record_sensors(bundle, args.ticks + WARM_UP_TICKS)
    backends = {
        "torch": ControllerStep(bundle, 1),
        "onnxruntime": ControllerStep(OnnxPolicy(args.policy, intra_op_threads=args.threads), 1),
    }
    times = {name: [] for name in backends}
    thrusts = {name: [] for name in backends}
    for start in range(0, len(readings), args.block):
        block = readings[start : start + args.block]
        for name, controller in backends.items():  # same ticks, one after the other: same history
            time_block(controller, block, times[name], thrusts[name])
    load = os.getloadavg()
    print(
        f"policy={args.policy} ticks={args.ticks} (+{WARM_UP_TICKS} warm-up) block={args.block} "
        f"threads={args.threads} torch={torch.__version__} cpus={os.cpu_count()} "
        f"loadavg={load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    medians = {}
    for name in backends:
        ms = np.array(times[name][WARM_UP_TICKS:]) * 1e3
        medians[name] = float(np.median(ms))
        p50, p99 = np.percentile(ms, [50, 99])
        print(f"  {name:12s} step p50 {p50:.3f} ms   p99 {p99:.3f} ms   mean {ms.mean():.3f} ms")
    print(f"  ratio torch / onnxruntime (p50): {medians['torch'] / medians['onnxruntime']:.2f}x")
    difference = np.max(np.abs(np.array(thrusts["torch"]) - np.array(thrusts["onnxruntime"])))
    print(f"  largest thrust difference between the backends: {difference:.2e} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
