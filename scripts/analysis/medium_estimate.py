#!/usr/bin/env python3
"""The medium estimate (apc_controller.amphibious.MediumEstimator: the legs' support, the thrusters'
lift and the accelerometer over a window) against the shore world's truth, while the land gait walks
from the dry land down the slope into the water (walking all the way: no switch to swimming).

  python scripts/analysis/medium_estimate.py                      # policies/walk, 8 robots, 16 s
  python scripts/analysis/medium_estimate.py --episodes 20 --window-s 0.5

Each robot starts on the land 2 m before the slope's crest facing the water and is told 0.5 m/s
forward. Per step: the true submerged fraction (volume-weighted over the bodies) and the estimate
from the readings the controller gets (Table I's noise), over the last ``--window-s``. Prints the
error by true-fraction band (steps with the robot upright, after the first window) and where each
robot got to.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec
from apc_controller.amphibious import MediumConfig, MediumEstimator
from apc_controller.controller_step import ControllerStep
from apc_controller.evaluation.walking import heading_on_ground, training_env_config
from apc_controller.learning.bundle import PolicyBundle
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.shore import ShoreConfig
from apc_sim.water import WaterConfig

REPO = Path(__file__).resolve().parents[2]


def main() -> None:
    """Run the walk into the water and print the estimate's errors."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "walk")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--duration-s", type=float, default=16.0)
    parser.add_argument("--window-s", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=7000)
    args = parser.parse_args()
    bundle = PolicyBundle(args.policy)
    shore = ShoreConfig(spawn_x_m=-1.0)
    cfg = dataclasses.replace(
        training_env_config(bundle.manifest),
        water=WaterConfig(),  # the shore world's water
        shore=shore,
        spawn_height_m=0.56,
        episode_length_s=args.duration_s + 1.0,  # never truncated (and reset) within the run
        command_resample_s=1e9,
    )
    env = BatchedAmphibiousEnv(args.episodes, cfg, seed=args.seed)
    controller = ControllerStep(bundle, args.episodes)
    estimator = MediumEstimator(args.episodes, MediumConfig(window_s=args.window_s))
    env.qpos[:, 3:7] = heading_on_ground(cfg, 0.0)
    env.set_commands(np.array([0.5, 0.0, 0.0, 0.0]))
    window = estimator.config.window_steps
    steps = round(args.duration_s / spec.POLICY_DT_S)
    truth, estimate, alive_rec, x = (np.zeros((steps, args.episodes)) for _ in range(4))
    alive = np.ones(args.episodes, dtype=bool)
    obs = env.obs
    for t in range(steps):
        out = controller.act(obs)
        obs, _, terminated, _, _ = env.step(out.action)
        r = env.readings
        estimate[t] = estimator.update(
            r.joint_pos_rad, r.joint_torque_nm, r.quat_wxyz, r.thrust_feedback_n, r.linear_accel_mps2
        )
        truth[t] = env.submerged_fraction
        x[t] = env.qpos[:, 0]
        alive &= ~terminated
        alive_rec[t] = alive
    env.close()
    used = alive_rec.astype(bool)
    used[:window] = False
    error = np.abs(estimate - truth)
    print(
        f"{args.episodes} robots, {args.duration_s:g} s, window {args.window_s:g} s; "
        f"upright at the end: {int(alive.sum())}"
    )
    for low, high in ((0.0, 0.05), (0.05, 0.3), (0.3, 0.6), (0.6, 0.9), (0.9, 1.01)):
        band = used & (truth >= low) & (truth < high)
        if band.any():
            print(
                f"  true fraction {low:.2f}-{min(high, 1.0):.2f}: {int(band.sum()):5d} steps, error mean "
                f"{error[band].mean():.3f}, p95 {np.percentile(error[band], 95):.3f}, max {error[band].max():.3f}"
            )
    print(f"  furthest x reached: {x.max(0).round(2).tolist()} m (the waterline near x = 1.33 m)")
    print(f"  largest true fraction reached: {truth.max(0).round(2).tolist()}")


if __name__ == "__main__":
    main()
