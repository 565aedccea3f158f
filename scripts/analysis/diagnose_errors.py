#!/usr/bin/env python3
"""Where a bundle loses tracking and force estimate (a diagnostic beside evaluate.py's tables).

  python scripts/analysis/diagnose_errors.py --bundle policies/apc32 --episodes 50 --seed 1000

Same protocol as evaluate.py's tracking runs (student in the loop, noise and lag on, random Table I
commands, no faults). Prints, at 0 N and at --force N:
- the lateral (body y) and forward velocity errors of steady samples, split by how much centripetal
  acceleration the commands ask for (|yaw rate x vx| [m/s^2]): lateral error that is there without
  turning is the ignored vy command, not a skid in turns;
- at --force N, the force-estimate MAE split by the time since the disturbance last changed: the
  first few tenths of a second after a jump against the settled error.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec
from apc_controller.evaluation import metrics
from apc_controller.evaluation.evaluate import rollout
from apc_controller.learning.bundle import PolicyBundle
from apc_sim.env_config import EnvConfig

CENTRIPETAL_BINS_MPS2 = ((0.0, 0.25), (0.25, 0.75), (0.75, 1.5), (1.5, np.inf))
SINCE_CHANGE_BINS_S = ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0))


def main() -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bundle", type=Path, default=Path(__file__).resolve().parents[2] / "policies" / "apc32")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--force", type=float, default=50.0, help="disturbance level F [N] of the second run")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    bundle = PolicyBundle(args.bundle)
    for level in (0.0, args.force):
        cfg = dataclasses.replace(EnvConfig(), disturbance_max_n=level, fault_probability=0.0)
        rec = rollout(bundle, cfg, args.episodes, args.seed, args.threads)
        alive = rec["alive"].astype(bool)
        commands = rec["commands"]
        steady = metrics.steady_state_mask(commands, rec["disturbance_world"], spec.POLICY_DT_S) & alive
        centripetal = np.abs(commands[..., 3] * commands[..., 0])
        error = rec["lin_vel"] - commands[..., :3]
        tracking = metrics.normalised_tracking(rec["r_vel"], rec["r_ang"])
        print(
            f"\n## F = {level:g} N ({args.episodes} episodes, seed {args.seed}): steady samples by commanded "
            f"|yaw rate x vx|\n\n| |w vx| [m/s^2] | share | RMSE vy [m/s] | RMSE vx [m/s] | tracking |\n"
            "|---|---|---|---|---|"
        )
        for low, high in CENTRIPETAL_BINS_MPS2:
            mask = steady & (centripetal >= low) & (centripetal < high)
            print(
                f"| {low:g}-{high:g} | {mask.sum() / steady.sum():.2f} "
                f"| {np.sqrt((error[..., 1][mask] ** 2).mean()):.3f} "
                f"| {np.sqrt((error[..., 0][mask] ** 2).mean()):.3f} | {tracking[mask].mean():.3f} |"
            )
        if level > 0 and bundle.predictor is not None:
            since_s = metrics.steps_since_change(np.zeros_like(commands), rec["disturbance_world"]) * spec.POLICY_DT_S
            abs_error = np.abs(rec["force_estimate"] - rec["disturbance_body"]).mean(-1)
            print(
                f"\nForce-estimate MAE per axis by time since the disturbance changed (F = {level:g} N)\n\n"
                "| since change [s] | share of samples | MAE [N] | share of the total MAE |\n|---|---|---|---|"
            )
            total = abs_error[alive].mean()
            for low, high in SINCE_CHANGE_BINS_S:
                mask = alive & (since_s >= low - 1e-9) & (since_s < high - 1e-9)
                share = mask.sum() / alive.sum()
                print(
                    f"| {low:g}-{high:g} | {share:.3f} | {abs_error[mask].mean():.2f} | "
                    f"{share * abs_error[mask].mean() / total:.2f} |"
                )
            print(f"\nall samples: {total:.2f} N")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
