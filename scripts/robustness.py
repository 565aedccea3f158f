#!/usr/bin/env python3
"""The robustness table: every shipped policy on plants that differ from the nominal robot.

  python scripts/robustness.py                          # every bundle in policies/, 30 episodes, 0 and 50 N
  python scripts/robustness.py --policies apc32 ppo --episodes 30 --levels 0 50
  python scripts/robustness.py --controllers allocation # the allocation controller as a row as well
  python scripts/robustness.py --report-only            # rebuild ROBUSTNESS.md from the stored results

Each perturbation (actuation latency, mass with the hull's volume kept, thrust gain, drag, and all of
them together) runs the tracking protocol of scripts/evaluate.py on the same seed as the nominal plant,
so episodes pair: the table gives each policy's tracking and its paired drop from nominal with a 95 %
interval, and the episodes that overturned. Writes policies/<name>/robustness.json (the allocation
controller's: policies/controllers/allocation_robustness.json) and rebuilds policies/ROBUSTNESS.md from
every stored result, so policies can be evaluated one at a time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from apc_controller.evaluation.policies import load_policy
from apc_controller.evaluation.robustness import evaluate_robustness, nominal_weight_n, perturbations
from apc_controller.learning.bundle import MANIFEST_FILE, swimming_policies

REPO = Path(__file__).resolve().parents[1]
RESULTS_FILE = "robustness.json"
REPORT_FILE = "ROBUSTNESS.md"
CONTROLLERS = ("allocation",)
CONTROLLERS_DIR = "controllers"


def _pair(value) -> str:
    mean, half = value
    return f"{mean:.3f} ± {half:.3f}"


def report(results: dict[str, dict]) -> list[str]:
    """ROBUSTNESS.md's lines from the policies' robustness.json contents (name -> content)."""
    first = next(iter(results.values()))
    settings = {(r["episodes"], r["seed"], tuple(r["levels_n"]), tuple(r["rows"])) for r in results.values()}
    if len(settings) != 1:
        raise ValueError(f"the robustness.json files were made with different settings: {sorted(settings, key=str)}")
    levels = [f"{level:g}" for level in first["levels_n"]]
    lines = [
        "# Robustness to the plant",
        "",
        f"Tracking (normalised, eq. 10's velocity terms) on plants that differ from the nominal robot: "
        f"{first['episodes']} episodes per cell, seed {first['seed']}, random commands and disturbances "
        f"of {' and '.join(levels)} N as in EVALUATION.md, each perturbation on the same seed as nominal so "
        f"that episodes pair. Δ is the paired drop from the same policy's nominal (mean ± 95 % paired t "
        f"interval); 'over' counts the episodes that overturned (|roll| or |pitch| > 0.4 rad). "
        f"W = the nominal weight, {first['nominal_weight_n']:.0f} N; a mass change keeps the hull's "
        f"volume, so mass x0.9 is 10 % of W buoyant.",
        "",
        f"Reproduce: `python scripts/robustness.py --episodes {first['episodes']} --levels "
        f"{' '.join(levels)} --seed {first['seed']}` (per policy, about "
        f"{sum(r['wall_time_s'] for r in results.values()) / len(results) / 60:.0f} min on this project's "
        f"2-core machine).",
        "",
    ]
    for level in levels:
        lines += [
            f"## {level} N",
            "",
            "| perturbation | " + " | ".join(results) + " |",
            "|---|" + "---|" * len(results),
        ]
        for row in first["rows"]:
            cells = []
            for result in results.values():
                cell = result["rows"][row][level]
                text = f"{cell['tracking'][0]:.3f}"
                if row != "nominal":
                    diff, half = cell["difference_from_nominal"]
                    text += f" (Δ {diff:+.3f} ± {half:.3f})"
                if cell["terminated_episodes"]:
                    text += f", over {cell['terminated_episodes']}"
                cells.append(text)
            lines.append(f"| {row} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _results_path(root: Path, name: str) -> Path:
    folder = root / CONTROLLERS_DIR if name in CONTROLLERS else root / name
    return folder / (f"{name}_{RESULTS_FILE}" if name in CONTROLLERS else RESULTS_FILE)


def main() -> int:
    """Command line: evaluate, write each policy's robustness.json and rebuild ROBUSTNESS.md."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=REPO / "policies")
    parser.add_argument("--policies", nargs="*", default=None, help="bundle names (default: every policy bundle)")
    parser.add_argument(
        "--controllers", nargs="*", default=[], choices=CONTROLLERS, help="model-based controllers as rows"
    )
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--levels", type=float, nargs="+", default=[0.0, 50.0])
    parser.add_argument("--seed", type=int, default=4000)
    parser.add_argument(
        "--rows", nargs="+", default=None, metavar="NAME", help="only these perturbations (nominal always runs)"
    )
    parser.add_argument("--threads", type=int, default=None, help="MuJoCo threads")
    parser.add_argument(
        "--report-only", action="store_true", help="rebuild ROBUSTNESS.md from the stored files, evaluating nothing"
    )
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error("--episodes must be at least 2 (an interval needs two episodes)")
    bundles = swimming_policies(args.root)
    if not args.report_only:
        names = args.policies if args.policies is not None else bundles
        for name in names:
            if not (args.root / name / MANIFEST_FILE).is_file():
                parser.error(f"no policy bundle {args.root / name}")
        policies = {name: load_policy(args.root, name) for name in [*names, *args.controllers]}
        weight = nominal_weight_n()
        rows = perturbations(weight)
        if args.rows is not None:
            unknown = sorted(set(args.rows) - set(rows))
            if unknown:
                parser.error(f"unknown rows {unknown}; known: {list(rows)}")
            rows = {name: fields for name, fields in rows.items() if name == "nominal" or name in args.rows}
        for name, policy in policies.items():
            start = time.monotonic()
            result = evaluate_robustness(policy, tuple(args.levels), args.episodes, args.seed, rows, args.threads)
            result["nominal_weight_n"] = weight
            result["wall_time_s"] = time.monotonic() - start
            path = _results_path(args.root, name)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(result, indent=1))
            print(f"[robustness] {name}: done in {result['wall_time_s']:.0f} s -> {path}", flush=True)
    stored = {name: _results_path(args.root, name) for name in [*bundles, *CONTROLLERS]}
    results = {name: json.loads(path.read_text()) for name, path in stored.items() if path.is_file()}
    if not results:
        parser.error(f"no robustness results under {args.root}: run without --report-only first")
    try:
        lines = report(results)
    except ValueError as error:
        parser.error(str(error))
    (args.root / REPORT_FILE).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
