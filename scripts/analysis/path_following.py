#!/usr/bin/env python3
"""Path following and station keeping of shipped policies, with the guidance law in the loop.

  python scripts/analysis/path_following.py                          # apc32 and ppo, 4 episodes each
  python scripts/analysis/path_following.py --policies apc32 --episodes 8 --json pf.json
  python scripts/analysis/path_following.py --set lookahead_m=2.0 --set integral_gain=0.5
  python scripts/analysis/path_following.py --policies allocation --set station.max_heading_offset_rad=0

Runs apc_controller.evaluation.path_following.evaluate_path_following (a 3 m circle and a straight
line at 0.3 m/s, each without and with a 50 N push held 5 s across the path, and 20 s of station
keeping; noise and lag on, no random disturbances) and prints one table per policy and the paired
APC - PPO difference of the push runs' largest cross-track error. docs/guidance.md has the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from apc_controller.evaluation.path_following import RUNS, PathFollowingProtocol, evaluate_path_following
from apc_controller.evaluation.policies import load_policy
from apc_controller.guidance import LosConfig, StationKeepingConfig
from apc_controller.learning.bundle import BundleError

REPO = Path(__file__).resolve().parents[2]


def _overrides(pairs: list[str]) -> tuple[LosConfig, StationKeepingConfig]:
    """``name=value`` pairs onto LosConfig's fields, or StationKeepingConfig's as ``station.name=value``."""
    los, station = {}, {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        target, field = (station, name[len("station.") :]) if name.startswith("station.") else (los, name)
        known = StationKeepingConfig if target is station else LosConfig
        if field not in {f.name for f in dataclasses.fields(known)}:
            raise SystemExit(f"unknown gain {name!r} (fields of {known.__name__})")
        target[field] = float(value)
    los_config, station_config = LosConfig(**los), StationKeepingConfig(**station)
    los_config.validate()
    station_config.validate()
    return los_config, station_config


def _fmt(summary: dict, key: str) -> str:
    entry = summary.get(key)
    return "-" if entry is None else f"{entry['mean']:.3f} (max {entry['max']:.3f})"


def table(name: str, result: dict) -> str:
    """A markdown table of one policy's runs (means over episodes, worst episode in brackets)."""
    lines = [
        f"### {name}",
        "",
        "| run | steady RMS e [m] | max \\|e\\| [m] | \\|e\\| 5 s after push [m] | recovered | height RMS [m] "
        "| term. |",
        "|---|---|---|---|---|---|---|",
    ]
    for run in RUNS:
        s = result["runs"][run]["summary"]
        if run == "station":
            continue
        recovered = f"{s['recovered']}/{s['episodes'] - s['terminated']}" if "recovered" in s else "-"
        lines.append(
            f"| {run} | {_fmt(s, 'steady_rms_m')} | {_fmt(s, 'max_distance_m')} | "
            f"{_fmt(s, 'distance_after_recovery_m')} | {recovered} | {_fmt(s, 'height_rms_m')} | {s['terminated']} |"
        )
    s = result["runs"]["station"]["summary"]
    lines += [
        "",
        "| station keeping, 20 s | max distance [m] | max distance from 5 s [m] | final [m] | max yaw error [rad] "
        "| max height error [m] | term. |",
        "|---|---|---|---|---|---|---|",
        f"| hold the start pose | {_fmt(s, 'max_distance_m')} | {_fmt(s, 'max_distance_after_settle_m')} | "
        f"{_fmt(s, 'final_distance_m')} | {_fmt(s, 'max_yaw_error_rad')} | {_fmt(s, 'max_height_error_m')} "
        f"| {s['terminated']} |",
    ]
    return "\n".join(lines)


def paired_push(results: dict, a: str, b: str) -> str:
    """A - B of the push runs' largest |e| per episode (the same seeded episodes), mean and extremes."""
    lines = []
    for run in ("line_push", "circle_push"):
        ea = [row["max_distance_m"] for row in results[a]["runs"][run]["episodes"]]
        eb = [row["max_distance_m"] for row in results[b]["runs"][run]["episodes"]]
        diff = np.asarray(ea) - np.asarray(eb)
        lines.append(
            f"{run}: max |e| {a} - {b} = {diff.mean():+.3f} m (per episode {', '.join(f'{d:+.2f}' for d in diff)})"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--policies", nargs="+", default=["apc32", "ppo"], help="bundle names under --root, or 'allocation'"
    )
    parser.add_argument("--root", type=Path, default=REPO / "policies")
    parser.add_argument("--episodes", type=int, default=4, help="seeded episodes per run")
    parser.add_argument("--seed", type=int, default=5000)
    parser.add_argument("--threads", type=int, default=1, help="MuJoCo threads")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a guidance gain")
    parser.add_argument("--json", type=Path, help="write the per-episode results here")
    args = parser.parse_args(argv)
    los_config, station_config = _overrides(args.set)
    protocol = PathFollowingProtocol(episodes=args.episodes, seed=args.seed)
    results = {}
    for name in args.policies:
        try:
            bundle = load_policy(args.root, name)
        except BundleError as error:
            print(f"{name}: {error}", file=sys.stderr)
            return 1
        results[name] = evaluate_path_following(bundle, protocol, los_config, station_config, nthread=args.threads)
        print(table(name, results[name]), flush=True)
        print()
    print(f"guidance: {los_config}\nstation keeping: {station_config}")
    if len(results) >= 2:
        a, b = list(results)[:2]
        print(paired_push(results, a, b))
    if args.json:
        payload = {"los": dataclasses.asdict(los_config), "station": dataclasses.asdict(station_config), **results}
        args.json.write_text(json.dumps(payload, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
