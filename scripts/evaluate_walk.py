#!/usr/bin/env python3
"""Evaluate a land-gait bundle (``train.py --config walk``) and write its results next to it.

  python scripts/evaluate_walk.py                        # policies/walk: walking.json and policies/WALKING.md
  python scripts/evaluate_walk.py --policy runs/x/bundle --held-episodes 5 --changes-episodes 20
  python scripts/evaluate_walk.py --report-only          # rebuild WALKING.md from the stored walking.json

The protocols are apc_controller.evaluation.walking's: commands held for 20 s (0.5 m/s forward is the
issue's bar, gain >= 0.8) and the task's random commands changing every 10 s (bar: >= 95 % of 20 s
episodes without a fall) on flat dry ground, and 0.5 m/s down and up the dry 17 deg slope.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

from apc_controller.evaluation.walking import HELD_COMMANDS, WalkingProtocol, evaluate_walking
from apc_controller.learning.bundle import BundleError, PolicyBundle, is_land_gait

REPO = Path(__file__).resolve().parents[1]
RESULTS_FILE = "walking.json"
REPORT = REPO / "policies" / "WALKING.md"


def _pm(pair, digits: int = 3) -> str:
    mean, half = pair
    return f"{mean:.{digits}f} ± {half:.{digits}f}"


def _upright(entry: dict) -> str:
    low, high = entry["upright_ci95"]
    return f"{entry['episodes'] - entry['falls']} / {entry['episodes']} ({low:.2f}-{high:.2f})"


def report(name: str, results: dict) -> str:
    """WALKING.md: the tables of one bundle's walking.json."""
    protocol = results["protocol"]
    lines = [
        "# The land gait: evaluation",
        "",
        f"Bundle `policies/{name}`, made by `python scripts/evaluate_walk.py` ({results['wall_time_s'] / 60:.1f} min"
        f" on {results['machine']}). Deterministic actions through the deployed control step, the bundle's "
        f"training task (its commands, observation noise and fall test); seed {protocol['seed']}. Gains are mean "
        f"achieved / commanded velocity after the first {protocol['settle_s']:g} s, per episode, ± the 95 % "
        "interval; upright = episodes without a fall (trunk below its fall height or roll / pitch beyond "
        "0.4 rad), with the Wilson 95 % interval.",
        "",
        f"## Flat ground: held commands ({protocol['held_episodes']} episodes of {protocol['episode_length_s']:g} s)",
        "",
        "| command (vx, vy, vz, yaw rate) | gain | mean vx, vy [m/s], yaw rate [rad/s] | upright |",
        "|---|---|---|---|",
    ]
    for key in HELD_COMMANDS:
        entry = results["held"][key]
        gain = _pm(entry["gain"]) if "gain" in entry else "(standing)"
        vx, vy, _, wz = entry["mean_velocity"]
        command = ", ".join(f"{c:g}" for c in entry["command"])
        lines.append(f"| {key} ({command}) | {gain} | {vx:.3f}, {vy:.3f}, {wz:.3f} | {_upright(entry)} |")
    changes = results["command_changes"]
    lines += [
        "",
        f"## Flat ground: command changes ({changes['episodes']} episodes of {protocol['episode_length_s']:g} s, "
        f"a new random command every {changes['command_resample_s']:g} s)",
        "",
        "| tracking (paper's normalised, steps alive) | upright |",
        "|---|---|",
        f"| {_pm(changes['tracking'])} | {_upright(changes)} |",
        "",
        f"## The dry slope (17 deg; {protocol['slope_episodes']} episodes of {protocol['slope_episode_length_s']:g} s "
        "from 2 m down it, 0.5 m/s forward)",
        "",
        "| facing | gain | upright |",
        "|---|---|---|",
    ]
    for key, entry in results["slope"].items():
        gain = _pm(entry["gain"]) if "gain" in entry else "(all fell)"
        lines.append(f"| {key} | {gain} | {_upright(entry)} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    """Evaluate (or only report) and write the results; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "walk", help="the bundle directory")
    parser.add_argument("--held-episodes", type=int, default=WalkingProtocol.held_episodes)
    parser.add_argument("--changes-episodes", type=int, default=WalkingProtocol.changes_episodes)
    parser.add_argument("--slope-episodes", type=int, default=WalkingProtocol.slope_episodes)
    parser.add_argument("--seed", type=int, default=WalkingProtocol.seed)
    parser.add_argument("--report-only", action="store_true", help="rebuild WALKING.md from walking.json")
    parser.add_argument("--report", type=Path, default=REPORT, help="where the Markdown goes")
    args = parser.parse_args()
    results_path = args.policy / RESULTS_FILE
    if args.report_only:
        if not results_path.is_file():
            parser.error(f"{results_path} does not exist: run without --report-only first")
        results = json.loads(results_path.read_text())
    else:
        if min(args.held_episodes, args.changes_episodes, args.slope_episodes) < 2:
            parser.error("every episode count must be at least 2 (an interval needs two episodes)")
        try:
            bundle = PolicyBundle(args.policy)
        except BundleError as error:
            print(f"[evaluate_walk] {error}", file=sys.stderr)
            return 2
        if not is_land_gait(bundle.manifest):
            print(f"[evaluate_walk] {args.policy} is not a land-gait bundle (no locomotion task)", file=sys.stderr)
            return 2
        protocol = WalkingProtocol(
            held_episodes=args.held_episodes,
            changes_episodes=args.changes_episodes,
            slope_episodes=args.slope_episodes,
            seed=args.seed,
        )
        start = time.monotonic()
        results = evaluate_walking(bundle, bundle.manifest, protocol)
        results["wall_time_s"] = time.monotonic() - start
        results["machine"] = f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}"
        results_path.write_text(json.dumps(results, indent=1))
    text = report(args.policy.name, results)
    args.report.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
