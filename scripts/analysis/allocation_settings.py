#!/usr/bin/env python3
"""The allocation controller under one set of its settings: the figures of docs/findings.md's table.

  python scripts/analysis/allocation_settings.py                                  # the shipped defaults
  python scripts/analysis/allocation_settings.py --controller allocation_oracle \\
      --set velocity_loop.force_limit_n=100,60,60 --set velocity_loop.velocity_integral_limit_n=60

Three measurements (seeded, so a run repeats exactly):
- tracking: the evaluation protocol at 0 and 50 N (``--episodes`` episodes, seed 1000), with the
  episodes terminated (roll or pitch past the bound);
- held pushes from the reset: 50 N along the body's -y, +y, +x and world -z, zero command, the drift
  over 5-10 s (``evaluate.evaluate_body_push``, ``--push-episodes`` episodes, seed 3000);
- a late sideways push: the robot first holds still for 1.0-1.18 s (staggered over the episodes), then
  50 N along its body +y is held; the drift over 3-8 s after the push (the ROS test
  tests/ros/test_allocation_node.py in ``--late-episodes`` batched episodes): its mean, its largest
  value and how many episodes drift faster than 0.25 m/s or terminate.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec
from apc_controller.controller_step import ControllerStep
from apc_controller.evaluation.evaluate import (
    PUSH_DIRECTIONS,
    evaluate_body_push,
    evaluate_tracking,
    policy_step,
    push_force_world_n,
)
from apc_controller.evaluation.policies import load_policy
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig

REPO = Path(__file__).resolve().parents[2]
PUSH_COLUMNS = ("push_-y", "push", "push_+x", "push_-z")  # -y, +y, +x, -z


def apply_settings(policy, settings: list[str]) -> None:
    """``SECTION.FIELD=VALUE`` (or ``FIELD=VALUE``) overrides of the controller's AllocationConfig; a
    comma-separated value is a tuple."""
    for item in settings:
        name, _, text = item.partition("=")
        values = tuple(float(v) for v in text.split(","))
        target, field = policy.cfg, name
        if "." in name:
            section, field = name.split(".", 1)
            target = getattr(policy.cfg, section)
        if not hasattr(target, field):
            raise SystemExit(f"unknown setting {name!r}")
        setattr(target, field, values if len(values) > 1 else values[0])


def late_push(policy, episodes: int, seed: int) -> dict:
    """Hold still, then a held 50 N push along body +y from 1.0-1.18 s: the drift over 3-8 s after it."""
    cfg = dataclasses.replace(
        EnvConfig(), disturbance_max_n=0.0, fault_probability=0.0, command_resample_s=1000.0, episode_length_s=12.0
    )
    env = BatchedAmphibiousEnv(episodes, cfg, seed=seed)
    controller = ControllerStep(policy, episodes)
    env.set_commands(np.zeros((episodes, 4)))
    push_step = 50 + np.arange(episodes) % 10
    alive, velocity, samples = np.ones(episodes, bool), np.zeros((episodes, 3)), np.zeros(episodes)
    obs = env.obs
    try:
        for t in range(int(push_step.max()) + int(8.0 / spec.POLICY_DT_S) + 1):
            starts = np.flatnonzero(push_step == t)
            if starts.size:
                env.set_disturbance(push_force_world_n(env, 1, 1.0)[starts], starts)
            obs, _, terminated, _, info = env.step(policy_step(controller, obs, env).action)
            alive &= ~terminated
            since_push_s = (t - push_step) * spec.POLICY_DT_S
            window = (since_push_s >= 3.0) & (since_push_s < 8.0)
            velocity[window] += info["base_lin_vel_mps"][window]
            samples[window] += 1
    finally:
        env.close()
    drift = np.linalg.norm(velocity / samples[:, None], axis=1)[alive]
    return {
        "episodes": episodes,
        "terminated": int((~alive).sum()),
        "drift_mean_mps": float(drift.mean()),
        "drift_max_mps": float(drift.max()),
        "faster_than_0.25_mps": int((drift > 0.25).sum()),
    }


def main() -> None:
    """Parse the arguments, measure, print the figures (and write them with ``--json``)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--controller", default="allocation", choices=("allocation", "allocation_oracle"))
    parser.add_argument("--root", type=Path, default=REPO / "policies", help="where the estimator bundle is")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--push-episodes", type=int, default=4)
    parser.add_argument("--late-episodes", type=int, default=96)
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()

    def policy():
        made = load_policy(args.root, args.controller)
        apply_settings(made, args.set)
        return made

    result = {"controller": args.controller, "settings": args.set, "tracking": {}, "held_push": {}}
    for level in (0.0, 50.0):
        row = evaluate_tracking(policy(), level, episodes=args.episodes, seed=1000)
        result["tracking"][f"{level:g}"] = {"tracking": row["tracking"][0], "terminated": row["terminated_episodes"]}
    for name in PUSH_COLUMNS:
        row = evaluate_body_push(policy(), *PUSH_DIRECTIONS[name], episodes=args.push_episodes, seed=3000)
        result["held_push"][name] = {"drift_mps": row["drift_mps"], "terminated": row["terminated"]}
    result["late_push"] = late_push(policy(), args.late_episodes, seed=5)

    track = " / ".join(f"{r['tracking']:.3f}" for r in result["tracking"].values())
    ended = " / ".join(str(r["terminated"]) for r in result["tracking"].values())
    pushes = " / ".join(f"{r['drift_mps']:.3f}" for r in result["held_push"].values())
    pushes_ended = sum(r["terminated"] for r in result["held_push"].values())
    late = result["late_push"]
    print(f"{args.controller} {' '.join(args.set) or '(shipped defaults)'}")
    print(f"tracking 0 / 50 N: {track} ({ended} of {args.episodes} terminated)")
    held = 4 * args.push_episodes
    print(f"held 50 N push drift -y / +y / +x / -z: {pushes} m/s ({pushes_ended} of {held} terminated)")
    print(
        f"late sideways push: drift mean {late['drift_mean_mps']:.3f}, largest {late['drift_max_mps']:.3f} m/s, "
        f"{late['faster_than_0.25_mps']} faster than 0.25 m/s, {late['terminated']} of {late['episodes']} terminated"
    )
    if args.json:
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
