#!/usr/bin/env python3
"""Throughput of the batched env vs a bare ``mujoco.rollout`` of the same model (printed, not a test).

    python scripts/benchmarks/benchmark_env.py [--envs 256] [--steps 200] [--repeats 5] [--threads N] [--profile]

The env runs the default EnvConfig (disturbances, faults and observation noise on) with random
actions; "bare" is ``mujoco.rollout.Rollout.rollout`` of the env's own model (water applied) over the
same number of envs, 4 physics substeps per call, the same controls/state layout and threads, with
the final state fed back, i.e. the physics alone. The two are timed interleaved (alternating blocks of
--block steps) so that machine load affects both alike. Targets: >= 15,000 policy steps/s and >= 70 % of bare.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import statistics
import sys
import time

import numpy as np

from apc_common import robot_spec as spec
from apc_sim import batched_env
from apc_sim.batched_env import BatchedAmphibiousEnv

TARGET_STEPS_PER_S = 15_000
TARGET_RATIO = 0.70


def time_env(env: BatchedAmphibiousEnv, actions: np.ndarray) -> float:
    """Wall time [s] of stepping ``env`` once per row of ``actions`` (steps, envs, 16)."""
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return time.perf_counter() - t0


class BareRollout:
    """The env's rollout call alone: same model, datas, thread pool size, arrays and substeps."""

    def __init__(self, env: BatchedAmphibiousEnv) -> None:
        import mujoco.rollout

        self.models, self.datas = env._models, [type(d)(env.model) for d in env._datas]
        self.rollout = mujoco.rollout.Rollout(nthread=env.nthread)
        self.state = env.state.copy()
        self.control = env._control.copy()
        self.state_out = np.zeros_like(env._state_out)
        self.sensor_out = np.zeros_like(env._sensor_out)

    def run(self, steps: int) -> float:
        """Wall time [s] of ``steps`` rollout calls (4 substeps each), feeding the final state back."""
        t0 = time.perf_counter()
        for _ in range(steps):
            self.rollout.rollout(
                self.models,
                self.datas,
                self.state,
                self.control,
                control_spec=batched_env._CONTROL_SPEC,
                skip_checks=True,
                nstep=spec.POLICY_SUBSTEPS,
                state=self.state_out,
                sensordata=self.sensor_out,
            )
            self.state[:] = self.state_out[:, -1]
        return time.perf_counter() - t0

    def close(self) -> None:
        """Stop the rollout thread pool."""
        self.rollout.close()


def main(argv=None) -> int:
    """Time the env against the bare rollout, print rates and whether the targets are met; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=200, help="policy steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None, help="rollout threads (default: env default)")
    parser.add_argument("--block", type=int, default=20, help="steps per interleaved env/bare block")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--profile", action="store_true", help="cProfile env.step and print the top lines")
    args = parser.parse_args(argv)

    env = BatchedAmphibiousEnv(args.envs, seed=args.seed, nthread=args.threads)
    bare = BareRollout(env)
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1.0, 1.0, (args.steps, args.envs, spec.NUM_ACTIONS))
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    print(
        f"envs={args.envs} steps/repeat={args.steps} repeats={args.repeats} block={args.block} "
        f"substeps={spec.POLICY_SUBSTEPS} "
        f"threads={env.nthread} cpus={os.cpu_count()} loadavg={load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )

    time_env(env, actions[:10])  # warm-up
    bare.run(10)
    env_rates, bare_rates = [], []
    for r in range(args.repeats):
        # alternate short blocks of env and bare steps so that load bursts hit both alike
        t_env = t_bare = 0.0
        for start in range(0, args.steps, args.block):
            block = actions[start : start + args.block]
            t_env += time_env(env, block)
            t_bare += bare.run(len(block))
        env_rates.append(args.envs * args.steps / t_env)
        bare_rates.append(args.envs * args.steps / t_bare)
        print(
            f"  repeat {r}: env {env_rates[-1]:10,.0f} policy steps/s   bare rollout {bare_rates[-1]:10,.0f}   "
            f"ratio {env_rates[-1] / bare_rates[-1]:6.1%}"
        )
    env_med, bare_med = statistics.median(env_rates), statistics.median(bare_rates)
    ratio = statistics.median(e / b for e, b in zip(env_rates, bare_rates))
    print(
        f"env   median {env_med:10,.0f} policy steps/s  (all: {', '.join(f'{x:,.0f}' for x in env_rates)})"
        f"   target >= {TARGET_STEPS_PER_S:,}: {'met' if env_med >= TARGET_STEPS_PER_S else 'NOT met'}"
    )
    print(
        f"bare  median {bare_med:10,.0f} policy steps/s  (all: {', '.join(f'{x:,.0f}' for x in bare_rates)})"
        f"   = {bare_med * spec.POLICY_SUBSTEPS:,.0f} physics steps/s"
    )
    print(
        f"ratio median {ratio:6.1%} of bare   target >= {TARGET_RATIO:.0%}: "
        f"{'met' if ratio >= TARGET_RATIO else 'NOT met'}"
    )

    if args.profile:
        profiler = cProfile.Profile()
        profiler.enable()
        time_env(env, actions)
        profiler.disable()
        stream = io.StringIO()
        pstats.Stats(profiler, stream=stream).sort_stats("tottime").print_stats(15)
        print(stream.getvalue())
    bare.close()
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
