#!/usr/bin/env python3
"""Throughput of the batched env in the shore world vs the open-water world (printed, not a test).

    python scripts/benchmarks/benchmark_shore.py [--envs 64] [--steps 300] [--repeats 3] [--threads N]

Envs of the default EnvConfig (disturbances, faults and observation noise on) step the same random
actions in five worlds: open water (the default world); land mode (the pool with the water off and
floor contact on: what contacts alone cost); the shore world with its deep part 10 m deep and the
robots spawned 3 m under the surface there (per-body drag and buoyancy, the ground out of reach: the
water model's own cost); the default shore (2 m deep) with the robots spawned 1 m under the surface
over the deep floor (the random pushes take some down to the floor and up to the surface); and the
default shore with the robots spawned on its dry land (contacts; random actions topple them, so
they fall and reset). They are timed interleaved (alternating blocks of --block steps) so that
machine load affects all alike. Target: the shore world >= 60 % of open water's policy steps/s
(on dry land also given against land mode, which has the same contacts and no water forces).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

from apc_common import robot_spec as spec
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig
from apc_sim.shore import ShoreConfig
from apc_sim.water import WaterConfig

TARGET_RATIO = 0.60


def time_env(env: BatchedAmphibiousEnv, actions: np.ndarray) -> float:
    """Wall time [s] of stepping ``env`` once per row of ``actions`` (steps, envs, 16)."""
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return time.perf_counter() - t0


def make_envs(num_envs: int, seed: int, threads: int | None) -> dict[str, BatchedAmphibiousEnv]:
    """The worlds' envs, by name."""
    very_deep = ShoreConfig(deep_depth_m=10.0)
    very_deep.spawn_x_m = very_deep.slope_end_x_m + 5.0
    deep = ShoreConfig(spawn_x_m=ShoreConfig().slope_end_x_m + 5.0)
    configs = {
        "open water": EnvConfig(),
        "land mode": EnvConfig(water=WaterConfig(enabled=False), floor_contact=True, spawn_height_m=0.6),
        "shore, 10 m": EnvConfig(shore=very_deep, spawn_height_m=very_deep.surface_height_m - 3.0),
        "shore, 2 m": EnvConfig(shore=deep, spawn_height_m=deep.surface_height_m - 1.0),
        "shore, land": EnvConfig(shore=ShoreConfig(), spawn_height_m=0.6),
    }
    return {name: BatchedAmphibiousEnv(num_envs, cfg, seed=seed, nthread=threads) for name, cfg in configs.items()}


def main(argv=None) -> int:
    """Time the worlds, print their rates and ratios to open water (and land mode); returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--steps", type=int, default=300, help="policy steps per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="rollout threads (default: env default)")
    parser.add_argument("--block", type=int, default=20, help="steps per interleaved block")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    envs = make_envs(args.envs, args.seed, args.threads)
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1.0, 1.0, (args.steps, args.envs, spec.NUM_ACTIONS))
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    threads = next(iter(envs.values())).nthread
    print(
        f"envs={args.envs} steps/repeat={args.steps} repeats={args.repeats} block={args.block} "
        f"substeps={spec.POLICY_SUBSTEPS} threads={threads} cpus={os.cpu_count()} "
        f"loadavg={load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    for env in envs.values():
        time_env(env, actions[:10])  # warm-up
    rates: dict[str, list[float]] = {name: [] for name in envs}
    for r in range(args.repeats):
        elapsed = dict.fromkeys(envs, 0.0)
        for start in range(0, args.steps, args.block):
            block = actions[start : start + args.block]
            for name, env in envs.items():
                elapsed[name] += time_env(env, block)
        for name in envs:
            rates[name].append(args.envs * args.steps / elapsed[name])
        print(f"  repeat {r}: " + "   ".join(f"{name} {rates[name][-1]:9,.0f}" for name in envs) + "  policy steps/s")

    def ratio(name: str, reference: str) -> float:
        return statistics.median(s / o for s, o in zip(rates[name], rates[reference]))

    for name in envs:
        median = statistics.median(rates[name])
        line = f"{name:12s} median {median:9,.0f} policy steps/s  (all: {', '.join(f'{x:,.0f}' for x in rates[name])})"
        if name.startswith("shore"):
            met = ratio(name, "open water") >= TARGET_RATIO
            line += f"   {ratio(name, 'open water'):6.1%} of open water (target >= {TARGET_RATIO:.0%}: "
            line += "met)" if met else "NOT met)"
        if name == "shore, land":
            line += f", {ratio(name, 'land mode'):6.1%} of land mode"
        print(line)
    for env in envs.values():
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
