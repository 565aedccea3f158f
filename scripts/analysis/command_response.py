#!/usr/bin/env python3
"""The steady response of policies to held single-axis commands (and to "hold still").

  python scripts/analysis/command_response.py policies/apc32 policies/ppo
  python scripts/analysis/command_response.py --teacher runs/apc32/stage1/checkpoint.pt --config apc32
  python scripts/analysis/command_response.py policies/apc32 --json response.json --episodes 16
  python scripts/analysis/command_response.py policies/apc32 policies/ppo --push-n 50 0 0   # against a held 50 N force

The tracking score averages over random 4-D commands, so a policy that drifts when told to hold still,
has a dead zone around zero or ignores an axis can still score 0.9. This holds each command of
COMMANDS from the reset for 10 s in seeded episodes (noise and thruster lag on, no disturbance unless
--push-n) and
prints the mean body velocity / yaw rate from 5 s on (evaluate.evaluate_command_response).

What the shipped policies give: docs/findings.md (command response).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from apc_controller.evaluation.evaluate import TeacherPolicy, evaluate_command_response
from apc_controller.learning.bundle import BundleError, PolicyBundle
from apc_controller.learning.config import KNOWN_CONFIGS, make_config

# (vx, vy, vz, yaw rate): hold still, then each axis alone inside Table I's ranges.
COMMANDS = [(0.0, 0.0, 0.0, 0.0)] + [
    tuple(value if i == axis else 0.0 for i in range(4))
    for axis, values in (
        (0, (-1.0, -0.5, -0.25, 0.25, 0.5, 1.0)),
        (1, (-0.5, -0.25, 0.25, 0.5)),
        (2, (-0.5, -0.25, 0.25, 0.5)),
        (3, (-2.0, -1.0, 1.0, 2.0)),
    )
    for value in values
]


def table(name: str, rows: list[dict]) -> str:
    """A markdown table of one policy's rows (command, response, error, linear error)."""
    lines = [
        f"### {name}",
        "",
        "| command (vx, vy, vz, yaw rate) | response | error | linear error [m/s] |",
        "|---|---|---|---|",
    ]
    for row in rows:
        fmt = lambda v: "(" + ", ".join(f"{x:+.2f}" for x in v) + ")"  # noqa: E731
        dead = f" ({row['terminated']} of {row['episodes']} terminated)" if row["terminated"] else ""
        lines.append(
            f"| {fmt(row['command'])} | {fmt(row['response'])} | {fmt(row['error'])} | "
            f"{row['linear_error_mps']:.3f} ± {row['linear_error_ci95_mps']:.3f}{dead} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bundles", nargs="*", type=Path, help="policy bundle directories")
    parser.add_argument(
        "--teacher",
        type=Path,
        action="append",
        default=[],
        help="a stage-1 checkpoint, its teacher on the true privileged vector (needs --config)",
    )
    parser.add_argument("--config", default="apc32", choices=KNOWN_CONFIGS, help="configuration of --teacher")
    parser.add_argument("--episodes", type=int, default=8, help="seeded episodes per command")
    parser.add_argument("--seed", type=int, default=3000)
    parser.add_argument("--threads", type=int, default=1, help="MuJoCo threads")
    parser.add_argument(
        "--push-n",
        type=float,
        nargs=3,
        default=None,
        metavar=("FX", "FY", "FZ"),
        help="a world-frame force [N] held at the trunk centre from the reset (a current)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    if not args.bundles and not args.teacher:
        parser.error("give at least one bundle directory or --teacher checkpoint")
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    policies = []
    try:
        policies += [(str(path), PolicyBundle(path)) for path in args.bundles]
        policies += [
            (f"{path} (teacher, true p)", TeacherPolicy(make_config(args.config), path)) for path in args.teacher
        ]
    except (BundleError, ValueError, FileNotFoundError, RuntimeError) as error:
        print(f"[command_response] {error}", file=sys.stderr)
        return 2
    commands = np.array(COMMANDS)
    results = {}
    for name, policy in policies:
        rows = evaluate_command_response(
            policy, commands, episodes=args.episodes, seed=args.seed, push_world_n=args.push_n, nthread=args.threads
        )
        results[name] = rows
        title = name if args.push_n is None else f"{name}, held push {args.push_n} N (world)"
        print(table(title, rows), end="\n\n", flush=True)
    if args.json:
        args.json.write_text(
            json.dumps(
                {"episodes": args.episodes, "seed": args.seed, "push_world_n": args.push_n, "results": results},
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
