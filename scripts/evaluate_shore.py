#!/usr/bin/env python3
"""Evaluate the amphibious controller (land gait + swimming policy + medium switch) and write
policies/amphibious.json and policies/AMPHIBIOUS.md.

  python scripts/evaluate_shore.py                                   # policies/walk_slope + policies/apc32
  python scripts/evaluate_shore.py --episodes 20 --open-water-episodes 50
  python scripts/evaluate_shore.py --report-only                     # rebuild AMPHIBIOUS.md from the JSON

Two protocols:
- the shore mission (scripts/missions/shore.json, apc_controller.evaluation.shore_mission): one seeded
  robot per episode in sim_node's shore world; bars: the point 10 m past the waterline within 60 s in
  >= 90 % of 20 episodes, no roll or pitch beyond 0.4 rad; the medium estimate within 0.15 of the truth;
- open water: the evaluation protocol's tracking (evaluate_tracking, random commands and pushes) of the
  amphibious controller (start_mode auto) against the swimming policy alone, paired by seed at 0 and
  50 N; bar: within 0.02.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from apc_controller.amphibious import AmphibiousPolicy, MediumConfig
from apc_controller.evaluation.evaluate import evaluate_tracking
from apc_controller.evaluation.shore_mission import ShoreMission, run_shore_mission, summarise
from apc_controller.learning.bundle import PolicyBundle

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "policies" / "amphibious.json"
REPORT = REPO / "policies" / "AMPHIBIOUS.md"


def _paired_difference(a: list, b: list) -> list[float]:
    diff = np.asarray(a) - np.asarray(b)
    half = 1.96 * diff.std(ddof=1) / np.sqrt(diff.size) if diff.size > 1 else float("nan")
    return [float(diff.mean()), float(half)]


def report(results: dict) -> str:
    """AMPHIBIOUS.md from the results."""
    m, cfg = results["shore_mission"], results["medium"]
    wading = m["estimate_error_while_wading"]
    finite_reach = [s for s in m["reached_s"] if np.isfinite(s)]
    lines = [
        "# The amphibious controller: evaluation",
        "",
        f"`policies/{results['walk']}` on land and `policies/{results['swim']}` in the water, switched by the "
        f"medium estimate (apc_controller.amphibious: the legs' support, the thrusters' lift and the "
        f"accelerometer, medians over {cfg['window_s']:g} s; swim at >= {cfg['swim_above']:g}, "
        f"walk at <= {cfg['walk_below']:g}, each held "
        f"{cfg['hold_s']:g} s). Made by `python scripts/evaluate_shore.py` ({results['wall_time_s'] / 60:.1f} min "
        f"on {results['machine']}).",
        "",
        f"## The shore mission ({m['episodes']} seeded episodes of `scripts/missions/shore.json`, seed "
        f"{results['seed']})",
        "",
        f"{results['mission']['description']}",
        "",
        "| measure | value |",
        "|---|---|",
        f"| reached x = {m['goal_x_m']:.2f} m (10 m past the waterline) within "
        f"{results['mission']['goal_within_s']:g} s "
        f"| {m['reached_in_time']} / {m['episodes']} (Wilson 95 %: {m['reached_in_time_ci95'][0]:.2f}-"
        f"{m['reached_in_time_ci95'][1]:.2f}) |",
        f"| time to the goal [s] | {min(finite_reach):.1f}-{max(finite_reach):.1f} |"
        if finite_reach
        else "| time to the goal | never |",
        f"| episodes with roll or pitch beyond 0.4 rad | {m['tipped_over']} "
        f"(largest tilt {max(m['max_tilt_rad']):.2f} rad) |",
        f"| walk -> swim at [s] / x [m] | {np.nanmin(m['first_swim_s']):.1f}-{np.nanmax(m['first_swim_s']):.1f} / "
        f"{np.nanmin(m['first_swim_x_m']):.2f}-{np.nanmax(m['first_swim_x_m']):.2f} |",
        f"| mode switches per episode | {min(m['mode_switches'])}-{max(m['mode_switches'])} |",
        f"| walking again on the way back / at the end | {m['walking_again']} / {m['walking_at_end']} |",
        f"| final x [m] | {min(m['final_x_m']):.2f}-{max(m['final_x_m']):.2f} |",
        f"| final true submerged fraction | {min(m['final_fraction_true']):.2f}-{max(m['final_fraction_true']):.2f} |",
        f"| medium estimate error while wading (true fraction 0.05-0.95, walking) | mean {wading['mean']:.3f}, "
        f"p95 {wading['p95']:.3f}, max {wading['max']:.3f}; {100 * wading['within_0_15']:.1f} % of "
        f"{wading['steps']} steps within 0.15 |",
        f"| while swimming: true fraction / estimate error | {m['true_fraction_while_swimming_mean']:.2f} / "
        f"{m['estimate_error_while_swimming_mean']:.3f} |",
        *(
            f"| drift along the {np.linalg.norm(p['force_n']):g} N push from {p['start_s'] + 2:g} s [m/s] | "
            f"{p['drift_along_push_mps']:.3f} |"
            for p in m["pushes"]
        ),
        "",
        f"## Open water ({results['open_water']['episodes']} episodes per level, seed {results['open_water']['seed']})",
        "",
        "| push | swimming policy alone | amphibious (automatic start) | difference (paired, 95 %) |",
        "|---|---|---|---|",
    ]
    for level in results["open_water"]["levels"]:
        alone, amph, diff = level["swim_tracking"], level["amphibious_tracking"], level["difference"]
        lines.append(
            f"| {level['disturbance_n']:g} N | {alone[0]:.3f} ± {alone[1]:.3f} | {amph[0]:.3f} ± {amph[1]:.3f} | "
            f"{diff[0]:+.3f} ± {diff[1]:.3f} |"
        )
    lines.append("")
    return "\n".join(lines)


def main() -> None:
    """Run both protocols and write the results."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--walk", type=Path, default=REPO / "policies" / "walk_slope")
    parser.add_argument("--swim", type=Path, default=REPO / "policies" / "apc32")
    parser.add_argument("--mission", type=Path, default=REPO / "scripts" / "missions" / "shore.json")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--open-water-episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--report-only", action="store_true")
    args = parser.parse_args()
    if args.report_only:
        REPORT.write_text(report(json.loads(RESULTS.read_text())))
        return
    start = time.time()
    mission = ShoreMission.from_file(args.mission)
    walk, swim = PolicyBundle(args.walk), PolicyBundle(args.swim)
    medium = MediumConfig()
    policy = AmphibiousPolicy(walk, swim, medium)
    rec = run_shore_mission(policy, mission, args.episodes, args.seed)
    summary = summarise(rec, mission, medium.window_s)
    print(json.dumps({k: v for k, v in summary.items() if not isinstance(v, list)}, indent=1), flush=True)
    levels = []
    for force in (0.0, 50.0):
        alone = evaluate_tracking(swim, force, args.open_water_episodes, seed=args.seed)
        amph = evaluate_tracking(policy, force, args.open_water_episodes, seed=args.seed)
        levels.append(
            {
                "disturbance_n": force,
                "swim_tracking": alone["tracking"],
                "amphibious_tracking": amph["tracking"],
                "difference": _paired_difference(amph["per_episode_tracking"], alone["per_episode_tracking"]),
                "terminated": [alone["terminated_episodes"], amph["terminated_episodes"]],
            }
        )
        print(levels[-1], flush=True)
    results = {
        "walk": args.walk.name,
        "swim": args.swim.name,
        "seed": args.seed,
        "medium": {k: getattr(medium, k) for k in ("window_s", "swim_above", "walk_below", "hold_s")},
        "mission": {
            "file": str(args.mission.relative_to(REPO)) if args.mission.is_relative_to(REPO) else str(args.mission),
            "description": mission.description,
            "goal_within_s": mission.goal_within_s,
        },
        "shore_mission": summary,
        "open_water": {"episodes": args.open_water_episodes, "seed": args.seed, "levels": levels},
        "wall_time_s": time.time() - start,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
    }
    RESULTS.write_text(json.dumps(results, indent=1) + "\n")
    REPORT.write_text(report(results))
    print(REPORT.read_text())


if __name__ == "__main__":
    main()
