#!/usr/bin/env python3
"""Paired differences between two evaluations of the same seeded episodes (A minus B).

  python scripts/analysis/compare_results.py policies/apc32 policies/ppo      # two bundles' evaluation.json
  python scripts/analysis/compare_results.py new_teacher.json policies/apc32  # evaluate.py --teacher ... --json

Each argument is a bundle directory (its evaluation.json, written by scripts/evaluate.py) or a JSON file
of the same shape (``evaluate.py --teacher CHECKPOINT --json FILE``). For every disturbance level both
ran, prints A minus B in tracking (higher is better) and steady velocity RMSE (lower is better) with
the 95 % half-width of evaluate.compare: paired episode by episode when both ran the same seeded
episodes, Welch's interval otherwise (the "method" column says which). The paired CI holds the episodes'
noise, not the training seed's: two seeds of one recipe differ by more (docs/findings.md), so compare
recipes over seeds.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from apc_controller.evaluation.evaluate import compare

REQUIRED_KEYS = ("tracking", "terminated_episodes", "per_episode_tracking", "per_episode_rmse")


def load_results(path: Path) -> dict:
    """The ``tracking`` results by level of an evaluation.json (or a bundle directory holding one)."""
    file = path / "evaluation.json" if path.is_dir() else path
    try:
        data = json.loads(file.read_text())
        tracking = data["tracking"]
        missing = {key for result in tracking.values() for key in REQUIRED_KEYS if key not in result}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        raise ValueError(f"{file}: not an evaluation with per-episode tracking results ({error!r})") from None
    if missing:
        raise ValueError(f"{file}: tracking results without {sorted(missing)} (made by an older evaluate.py?)")
    return tracking


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("a", type=Path, help="bundle directory or evaluation JSON (A)")
    parser.add_argument("b", type=Path, help="bundle directory or evaluation JSON (B)")
    args = parser.parse_args(argv)
    try:
        a, b = load_results(args.a), load_results(args.b)
    except ValueError as error:
        print(f"[compare_results] {error}", file=sys.stderr)
        return 2
    levels = [level for level in a if level in b]
    if not levels:
        print(f"[compare_results] no disturbance level in common ({sorted(a)} vs {sorted(b)})", file=sys.stderr)
        return 2
    print(f"# {args.a} minus {args.b}\n")
    print("| F [N] | tracking A | tracking B | tracking A - B | RMSE A - B [m/s] | terminated A / B | method |")
    print("|---|---|---|---|---|---|---|")
    for level in levels:
        diff = compare(a[level], b[level])
        (d_track, h_track), (d_rmse, h_rmse) = diff["tracking_diff"], diff["rmse_diff"]
        print(
            f"| {level} | {a[level]['tracking'][0]:.3f} | {b[level]['tracking'][0]:.3f} | "
            f"{d_track:+.3f} ± {h_track:.3f} | {d_rmse:+.3f} ± {h_rmse:.3f} | "
            f"{a[level]['terminated_episodes']} / {b[level]['terminated_episodes']} | {diff['method']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
