#!/usr/bin/env python3
"""Does knowing the disturbance buy tracking? A stage-1 teacher on the TRUE privileged vector against a bundle.

  python scripts/analysis/diagnose_adaptation.py --teacher runs/apc32/stage1/checkpoint.pt --against policies/ppo
  python scripts/analysis/diagnose_adaptation.py --teacher ... --against policies/ppo \
      --application centre --levels 50 80

APC can only beat PPO if its policy turns knowledge of the force into better tracking. This script runs the
evaluation protocol (evaluate_tracking, seeded episodes) for the teacher (the best any student could give the
policy) and for another bundle (e.g. ppo), prints their paired difference (evaluate.compare), optionally
with the forces at the trunk centre (no torque: p then describes the push completely), and how strongly the
teacher's thrust commands react to p: 64 observations 3 s into rollouts held fixed, p set to +-50 N along
each body axis, the mean change of the summed thrust command [N] (before clipping).

What it gives for the shipped actor: docs/findings.md (why APC ties PPO).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from apc_common import observation
from apc_common import robot_spec as spec
from apc_controller.evaluation.evaluate import TeacherPolicy, compare, evaluate_tracking
from apc_controller.learning.bundle import PolicyBundle
from apc_controller.learning.config import KNOWN_CONFIGS, apply_override, make_config
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig

SENSITIVITY_ENVS = 64
SENSITIVITY_WARMUP_STEPS = 150  # 3 s of the teacher's own rollout, 0 N, random commands
SENSITIVITY_FORCE_N = 50.0


def thrust_sensitivity(teacher: TeacherPolicy, seed: int = 3) -> dict[str, tuple[float, float]]:
    """Mean change of the summed thrust command [N] when p says -F / +F along each body axis (health 1)."""
    env = BatchedAmphibiousEnv(
        SENSITIVITY_ENVS, EnvConfig(disturbance_max_n=0.0, fault_probability=0.0), seed=seed, nthread=1
    )
    try:
        env.reset()
        controller = teacher.controller(SENSITIVITY_ENVS)
        for _ in range(SENSITIVITY_WARMUP_STEPS):
            env.step(controller.step(env.obs, env.privileged).actions)
        obs, privileged = env.obs.copy(), env.privileged.copy()
    finally:
        env.close()

    def summed_thrust_n(p: np.ndarray) -> np.ndarray:
        actions = controller.step(obs, p).actions  # the evaluation's own teacher step, p swapped
        return spec.THRUST_ACTION_SCALE_N * actions[:, : spec.NUM_THRUSTERS].sum(1)

    base = summed_thrust_n(privileged)
    result = {}
    for axis, name in enumerate("xyz"):
        changes = []
        for sign in (-1.0, 1.0):
            force = np.zeros((SENSITIVITY_ENVS, 3))
            force[:, axis] = sign * SENSITIVITY_FORCE_N
            p = observation.build_privileged(force, np.ones((SENSITIVITY_ENVS, spec.NUM_THRUSTERS)))
            changes.append(float((summed_thrust_n(p) - base).mean()))
        result[name] = (changes[0], changes[1])
    return result


def main() -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--teacher", type=Path, required=True, metavar="CHECKPOINT", help="a stage-1 checkpoint")
    parser.add_argument("--config", default="apc32", help=f"the run's config ({', '.join(KNOWN_CONFIGS)})")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="STAGE.FIELD=VALUE",
        help="the run's train.py --set overrides (repeatable)",
    )
    parser.add_argument("--against", type=Path, required=True, help="a bundle directory, e.g. policies/ppo")
    parser.add_argument(
        "--application",
        choices=("random_point", "centre"),
        default="random_point",
        help="where the evaluation's forces act (random_point = the protocol's)",
    )
    parser.add_argument("--levels", type=float, nargs="*", default=[0.0, 50.0, 80.0])
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    try:
        cfg = make_config(args.config)
        for assignment in args.set:
            apply_override(cfg, assignment)
        teacher = TeacherPolicy(cfg, args.teacher)
        other = PolicyBundle(args.against)
    except (ValueError, FileNotFoundError) as error:
        parser.error(str(error))

    print(
        f"# teacher {args.teacher} (true p) minus {args.against}, forces at {args.application}, "
        f"{args.episodes} episodes, seed {args.seed}\n"
    )
    print(
        "| F [N] | teacher tracking | other tracking | paired diff | teacher RMSE | other RMSE | paired diff [m/s] "
        "| terminated (teacher / other) |\n|---|---|---|---|---|---|---|---|"
    )
    for level in args.levels:
        a, b = (
            evaluate_tracking(policy, level, args.episodes, args.seed, args.threads, args.application)
            for policy in (teacher, other)
        )
        c = compare(a, b)
        print(
            f"| {level:g} | {a['tracking'][0]:.3f} | {b['tracking'][0]:.3f} | "
            f"{c['tracking_diff'][0]:+.3f} ± {c['tracking_diff'][1]:.3f} | {a['velocity_rmse_steady_mps'][0]:.3f} | "
            f"{b['velocity_rmse_steady_mps'][0]:.3f} | {c['rmse_diff'][0]:+.3f} ± {c['rmse_diff'][1]:.3f} | "
            f"{a['terminated_episodes']} / {b['terminated_episodes']} |",
            flush=True,
        )
    if cfg.latent_dim:  # a PPO checkpoint (latent 0) has no p to react to
        print(
            f"\nSummed thrust command change [N] when p says -{SENSITIVITY_FORCE_N:g} / +{SENSITIVITY_FORCE_N:g} N "
            "along each body axis (observations held fixed; full compensation would be +50 / -50 along x):"
        )
        for axis, (minus, plus) in thrust_sensitivity(teacher).items():
            print(f"  {axis}: {minus:+.1f} / {plus:+.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
