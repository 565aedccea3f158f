#!/usr/bin/env python3
"""Evaluate shipped policy bundles as deployed and write the results next to them.

  python scripts/evaluate.py                       # every bundle in policies/, 50 episodes per level
  python scripts/evaluate.py --policies apc32 ppo --episodes 50 --levels 0 50 80
  python scripts/evaluate.py --teacher runs/apc32/stage1/checkpoint.pt --config apc32 [--set ...] [--json out.json]
  python scripts/evaluate.py --report-only         # rebuild EVALUATION.md from the stored evaluation.json

Writes policies/<name>/evaluation.json, adds "final_metrics" to each manifest, and regenerates
policies/EVALUATION.md (the tables policies/README.md summarises). The model-based controllers are rows
of the same tables (``--controllers``, results in policies/controllers/<name>.json): "allocation", the
velocity loop + thrust allocation fed by apc32's student and predictor (apc_node's
``controller:=allocation``), and "allocation_oracle", the same fed by the true disturbance and health
(evaluation only: no robot knows them).
--teacher evaluates a stage-1 checkpoint with its teacher encoder on the true privileged vector (before
any student exists; same protocol) and only prints (and, with --json, writes its per-episode results for
scripts/analysis/compare_results.py); --config / --set must match the run's (train.py's).
--report-only runs nothing: it rebuilds EVALUATION.md from each bundle's evaluation.json (its protocol
line from what those files record), e.g. after a change to how the tables are made.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from apc_controller.allocation.controller import ESTIMATOR_BUNDLE, AllocationPolicy
from apc_controller.evaluation.evaluate import (
    PUSH_DIRECTIONS,
    SCENARIO_PUSH_ERROR_BAR_N,
    SCENARIO_PUSH_N,
    SCENARIO_VX_MPS,
    SCENARIO_VX_TOLERANCE_MPS,
    THRUST_BANDS_N,
    TeacherPolicy,
    compare,
    evaluate_command_response,
    evaluate_faults,
    evaluate_push_rejection,
    evaluate_scenarios,
    evaluate_tracking,
)
from apc_controller.evaluation.metrics import TRACKING_TERMS
from apc_controller.learning.bundle import MANIFEST_FILE, PolicyBundle, swimming_policies
from apc_controller.learning.config import KNOWN_CONFIGS, apply_override, make_config

REPO = Path(__file__).resolve().parents[1]
CONTROLLERS = ("allocation", "allocation_oracle")
CONTROLLERS_DIR = "controllers"


def _fmt(pair) -> str:
    mean, half = pair
    return f"{mean:.3f} ± {half:.3f}"


def tracking_tables(results: dict[str, dict]) -> list[str]:
    """Markdown rows: per-axis command following, and where the tracking reward is lost."""
    lines = [
        "Which commands are followed (steady samples): per body axis the gain of achieved over commanded "
        "velocity (least squares through 0; 1 = followed, 0 = ignored) and the RMSE [m/s].",
        "",
        "| policy | F [N] | gain x | gain y | gain z | RMSE x | RMSE y | RMSE z |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, result in results.items():
        for level, r in result["tracking"].items():
            axes = r["steady_per_axis"]
            lines.append(
                f"| {name} | {level} | "
                + " | ".join(f"{g:.2f}" for g in axes["gain"])
                + " | "
                + " | ".join(f"{e:.3f}" for e in axes["rmse_mps"])
                + " |"
            )
    lines += [
        "",
        "Where the tracking reward is lost: 1 - tracking split into each term's share of (r_vel + r_ang) / 4 "
        "and the samples after a termination (they sum to 1 - tracking).",
        "",
        "| policy | F [N] | 1 - tracking | " + " | ".join(TRACKING_TERMS) + " | terminated |",
        "|---" * (len(TRACKING_TERMS) + 4) + "|",
    ]
    for name, result in results.items():
        for level, r in result["tracking"].items():
            shares = r["tracking_deficit"]
            lines.append(
                f"| {name} | {level} | {1.0 - r['tracking'][0]:.3f} | "
                + " | ".join(f"{shares[k]:.3f}" for k in (*TRACKING_TERMS, "terminated"))
                + " |"
            )
    return lines


def evaluate_teacher(args: argparse.Namespace) -> int:
    """Print the tracking of one stage-1 checkpoint with the teacher latent (nothing is written)."""
    cfg = make_config(args.config)
    for assignment in args.set:
        apply_override(cfg, assignment)
    policy = TeacherPolicy(cfg, args.teacher)
    result = {
        "tracking": {
            f"{level:g}": evaluate_tracking(policy, level, args.episodes, args.seed, args.threads)
            for level in args.levels
        }
    }
    print(
        f"# {args.teacher} ({args.config}{', ' + ', '.join(args.set) if args.set else ''}), teacher latent on "
        f"the true privileged vector, {args.episodes} episodes, seed {args.seed}\n"
    )
    print("| F [N] | tracking | steady vel. RMSE [m/s] | terminated |\n|---|---|---|---|")
    for level, r in result["tracking"].items():
        print(
            f"| {level} | {_fmt(r['tracking'])} | {_fmt(r['velocity_rmse_steady_mps'])} | {r['terminated_episodes']} |"
        )
    print("\n" + "\n".join(tracking_tables({"teacher": result})))
    if args.json is not None:  # evaluation.json's shape, so compare_results.py pairs it with a bundle's
        args.json.write_text(
            json.dumps(
                {
                    "teacher": str(args.teacher),
                    "config": args.config,
                    "set": args.set,
                    "episodes": args.episodes,
                    "seed": args.seed,
                    **result,
                },
                indent=1,
            )
        )
    return 0


def main() -> int:
    """Evaluate the bundles (or a --teacher checkpoint), write their results and EVALUATION.md; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--policies",
        nargs="*",
        default=None,
        help="bundle names under --root (default: all; given with no name: none, only --controllers, "
        "and --report-only then rebuilds the whole table from the stored results)",
    )
    parser.add_argument("--root", type=Path, default=REPO / "policies")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--levels", type=float, nargs="*", default=[0.0, 50.0, 80.0])
    parser.add_argument(
        "--fault-episodes",
        type=int,
        default=200,
        help="episodes of the fault-detection run (one failure each; a binary outcome, so it "
        "needs more episodes than the tracking runs for a usable confidence interval)",
    )
    parser.add_argument(
        "--scenario-episodes",
        type=int,
        default=32,
        help="episodes per scripted scenario (the ROS behaviour tests of tests/ros/test_behaviour.py, "
        "batched) and of the hold-still run",
    )
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument(
        "--teacher",
        type=Path,
        default=None,
        metavar="CHECKPOINT",
        help="a stage-1 checkpoint to evaluate with the teacher latent instead of bundles",
    )
    parser.add_argument(
        "--config",
        default="apc32",
        help=f"with --teacher: the run's config ({', '.join(KNOWN_CONFIGS)}, each also _smoke)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="STAGE.FIELD=VALUE",
        help="with --teacher: the run's train.py --set overrides (repeatable)",
    )
    parser.add_argument(
        "--json", type=Path, default=None, help="with --teacher: also write the results (per episode) to this file"
    )
    parser.add_argument(
        "--controllers",
        nargs="*",
        default=list(CONTROLLERS),
        choices=CONTROLLERS,
        help="model-based controllers evaluated beside the bundles (none: --controllers with no name)",
    )
    parser.add_argument(
        "--estimator",
        default=ESTIMATOR_BUNDLE,
        help="the bundle whose student and predictor feed the allocation controller",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="rebuild EVALUATION.md from the bundles' evaluation.json files, evaluating nothing",
    )
    args = parser.parse_args()
    if args.json is not None and args.teacher is None:
        parser.error("--json goes with --teacher (a bundle's results go to its evaluation.json)")
    if args.teacher is not None:
        try:
            return evaluate_teacher(args)
        except (ValueError, FileNotFoundError) as error:
            parser.error(str(error))

    names = args.policies if args.policies is not None else swimming_policies(args.root)
    if args.report_only:
        results = {}
        for name in names:
            path = args.root / name / "evaluation.json"
            if not path.exists():
                parser.error(f"{path} does not exist: evaluate {name} first")
            results[name] = json.loads(path.read_text())
        for name in args.controllers:
            path = args.root / CONTROLLERS_DIR / f"{name}.json"
            if path.exists():
                results[name] = json.loads(path.read_text())
    else:
        results = {name: evaluate_bundle(args, name) for name in names}
        for name in args.controllers:
            if name != "allocation_oracle" and not (args.root / args.estimator / MANIFEST_FILE).is_file():
                print(f"[evaluate] {name}: skipped (no estimator bundle {args.root / args.estimator})", flush=True)
                continue
            results[name] = evaluate_controller(args, name)
    try:
        lines = report(results, args)
    except ValueError as error:
        parser.error(str(error))
    (args.root / "EVALUATION.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def evaluate_policy(args: argparse.Namespace, bundle) -> dict:
    """The whole protocol for one policy (a bundle or a model-based controller)."""
    start = time.monotonic()
    result = {
        "tracking": {},
        "episodes": args.episodes,
        "seed": args.seed,
        "fault_episodes": args.fault_episodes,
        "scenario_episodes": args.scenario_episodes,
    }
    for level in args.levels:
        result["tracking"][f"{level:g}"] = evaluate_tracking(bundle, level, args.episodes, args.seed, args.threads)
    result["faults"] = evaluate_faults(bundle, args.fault_episodes, args.seed + 1, 50.0, args.threads)
    result["scenarios"] = evaluate_scenarios(bundle, args.scenario_episodes, args.seed + 2, args.threads)
    result["hold_still"] = evaluate_command_response(
        bundle, np.zeros((1, 4)), args.scenario_episodes, args.seed + 3, nthread=args.threads
    )[0]
    result["push_rejection"] = evaluate_push_rejection(bundle, args.scenario_episodes, args.seed + 4)
    result["eval_wall_time_s"] = time.monotonic() - start
    return result


def evaluate_controller(args: argparse.Namespace, name: str) -> dict:
    """Evaluate a model-based controller (:data:`CONTROLLERS`); writes policies/controllers/<name>.json."""
    estimator = None if name == "allocation_oracle" else PolicyBundle(args.root / args.estimator)
    result = evaluate_policy(args, AllocationPolicy(estimator))
    result["estimator"] = "true privileged vector" if estimator is None else args.estimator
    (args.root / CONTROLLERS_DIR).mkdir(exist_ok=True)
    (args.root / CONTROLLERS_DIR / f"{name}.json").write_text(json.dumps(result, indent=1))
    print(f"[evaluate] {name}: done in {result['eval_wall_time_s']:.0f} s", flush=True)
    return result


def evaluate_bundle(args: argparse.Namespace, name: str) -> dict:
    """Evaluate one bundle; write its evaluation.json and the manifest's final_metrics."""
    result = evaluate_policy(args, PolicyBundle(args.root / name))
    (args.root / name / "evaluation.json").write_text(json.dumps(result, indent=1))
    manifest_path = args.root / name / MANIFEST_FILE
    manifest = json.loads(manifest_path.read_text())
    manifest["final_metrics"] = {
        level: {k: v for k, v in r.items() if not k.startswith("per_episode")}
        for level, r in result["tracking"].items()
    }
    manifest["final_metrics"]["faults"] = result["faults"]
    manifest["final_metrics"]["scenarios"] = result["scenarios"]
    manifest["final_metrics"]["hold_still"] = result["hold_still"]
    manifest_path.write_text(json.dumps(manifest, indent=1))
    print(f"[evaluate] {name}: done in {result['eval_wall_time_s']:.0f} s", flush=True)
    return result


def _protocol(results: dict[str, dict], args: argparse.Namespace) -> dict:
    """The evaluation settings the results record (episodes, seed, levels; fault and scenario episode
    counts, or the command line's where an older evaluation.json does not record them); refuses results
    made with different settings, which one table cannot hold."""
    seen = {
        (
            r["episodes"],
            r["seed"],
            tuple(r["tracking"]),
            r.get("fault_episodes", args.fault_episodes),
            r.get("scenario_episodes", args.scenario_episodes),
        )
        for r in results.values()
    }
    if len(seen) != 1:
        raise ValueError(f"the evaluation.json files were made with different settings: {sorted(seen, key=str)}")
    episodes, seed, levels, fault_episodes, scenario_episodes = seen.pop()
    return {
        "episodes": episodes,
        "seed": seed,
        "levels": levels,
        "fault_episodes": fault_episodes,
        "scenario_episodes": scenario_episodes,
    }


def report(results: dict[str, dict], args: argparse.Namespace) -> list[str]:
    """EVALUATION.md's lines from the results of evaluate_bundle (or their evaluation.json)."""
    protocol = _protocol(results, args)
    lines = [
        "# Evaluation of the shipped policies",
        "",
        f"Generated by `python scripts/evaluate.py --episodes {protocol['episodes']} --levels "
        f"{' '.join(protocol['levels'])} --fault-episodes {protocol['fault_episodes']} "
        f"--seed {protocol['seed']}`"
        + (
            f"; tables rebuilt from the stored evaluation.json files with --report-only on {time.strftime('%Y-%m-%d')}."
            if args.report_only
            else f" on {time.strftime('%Y-%m-%d')}."
        ),
        "Student encoder in the loop, observation noise and thruster lag on, deterministic actions, "
        f"{protocol['episodes']} seeded episodes of 20 s per level with random commands; mean ± 95 % CI half-width.",
        "",
        "| policy | F [N] | tracking (r_vel+r_ang)/4 | reward/step (eq. 10) | steady vel. RMSE [m/s] | "
        "dist. MAE [N] (settled) | terminated |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, result in results.items():
        for level, r in result["tracking"].items():
            mae = (
                f"{r['disturbance_mae_n']:.2f} ({r['disturbance_mae_settled_n']:.2f})"
                if "disturbance_mae_n" in r
                else "-"
            )
            lines.append(
                f"| {name} | {level} | {_fmt(r['tracking'])} | {_fmt(r['total_reward_per_step'])} | "
                f"{_fmt(r['velocity_rmse_steady_mps'])} | {mae} | {r['terminated_episodes']} |"
            )
    lines += [""] + tracking_tables(results)
    lines += [
        "",
        "Thruster-fault detection (one thruster fails per episode at a random time in 5-15 s, "
        "F = 50 N): identified = the failed thruster's estimate < 0.5 and all others > 0.5 within 1 s.",
        "",
        "| policy | failures | identified (95 % CI) | median delay [s] | false-alarm rate | held after "
        "identification (min) | tracking with fault |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, result in results.items():
        f = result["faults"]
        if "failures" in f:
            low, high = f["identified_fraction_ci95"]
            held = (
                f"{f['held_after_identification']:.3f} ({f['held_after_identification_min']:.2f})"
                if "held_after_identification" in f
                else "-"
            )
            lines.append(
                f"| {name} | {f['failures']} | {f['identified_fraction']:.2f} ({low:.2f}-{high:.2f}) | "
                f"{f['median_delay_s']:.2f} | "
                f"{f['false_alarm_rate']:.3f} | {held} | {_fmt(f['tracking_with_fault'])} |"
            )
        elif "tracking_with_fault" in f:
            lines.append(f"| {name} | - | - | - | - | - | {_fmt(f['tracking_with_fault'])} |")
    bands = [f"{low:g}-{high:g} N" if high is not None else f">= {low:g} N" for low, high in THRUST_BANDS_N]
    lines += [
        "",
        "Failures identified within 1 s by how hard the failed thruster was working (mean |ESC feedback| "
        "over the 1 s after the failure): a failure shows only through the force that goes missing.",
        "",
        "| policy | " + " | ".join(bands) + " |",
        "|---" * (len(bands) + 1) + "|",
    ]
    for name, result in results.items():
        if "by_failed_thruster_thrust" in result["faults"]:
            lines.append(
                f"| {name} | "
                + " | ".join(
                    f"{b['identified']} / {b['failures']}" for b in result["faults"]["by_failed_thruster_thrust"]
                )
                + " |"
            )
    lines += [
        "",
        "The scripted ROS behaviour tests (tests/ros/test_behaviour.py) replayed over "
        f"{protocol['scenario_episodes']} seeded episodes in "
        f"the batched env (`evaluate_scenarios`): vx {SCENARIO_VX_MPS} m/s commanded from the reset (vx over "
        "3.0-3.5 s), the same with a held 50 N push along body y from 2 s (estimate error over 1.9-2.1 s "
        "after), and a controller restart after 1 s without one (vx 3.0-3.5 s after). Mean ± 95 % half-width, "
        f"worst episode, and the fraction within the tests' bars (±{SCENARIO_VX_TOLERANCE_MPS} m/s, "
        f"< {SCENARIO_PUSH_ERROR_BAR_N:g} N).",
        "",
        "| policy | forward vx [m/s] | within | push estimate error [N] | within | restart vx [m/s] | within |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, result in results.items():
        cells = []
        for scenario in ("forward", "push", "restart"):
            r = result["scenarios"].get(scenario)
            cells += [f"{_fmt(r['mean'])} (worst {r['worst']:.3f})", f"{r['within_bar']:.0%}"] if r else ["-", "-"]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "The held 50 N push along each axis (the same scenario; horizontal body x / y, world z): estimate "
        "error [N] 1.9-2.1 s after onset, mean ± 95 % half-width (an estimator can be good along the "
        "tested axis only).",
        "",
        "| policy | "
        + " | ".join("+y (ROS test)" if d == "push" else d[len("push_") :] for d in PUSH_DIRECTIONS)
        + " | mean |",
        "|---" * (len(PUSH_DIRECTIONS) + 2) + "|",
    ]
    for name, result in results.items():
        pushes = [result["scenarios"][d]["mean"] for d in PUSH_DIRECTIONS if d in result["scenarios"]]
        if pushes:
            lines.append(
                f"| {name} | " + " | ".join(_fmt(p) for p in pushes) + f" | {np.mean([p[0] for p in pushes]):.2f} |"
            )
    held = {name: result["hold_still"] for name, result in results.items() if "hold_still" in result}
    if held:
        lines += [
            "",
            f"Told to hold still: every command zero from the reset, {protocol['scenario_episodes']} seeded "
            "episodes, noise and thruster lag on, no disturbance (`evaluate_command_response`, as "
            "`scripts/analysis/command_response.py`); mean body velocity and yaw rate over 5-10 s, and the mean drift "
            "speed ± 95 % half-width.",
            "",
            "| policy | vx [m/s] | vy [m/s] | vz [m/s] | yaw rate [rad/s] | drift speed [m/s] |",
            "|---|---|---|---|---|---|",
        ]
        for name, row in held.items():
            lines.append(
                f"| {name} | "
                + " | ".join(f"{v:+.3f}" for v in row["response"])
                + f" | {row['linear_error_mps']:.3f} ± {row['linear_error_ci95_mps']:.3f} |"
            )
    pushed = {name: result["push_rejection"] for name, result in results.items() if "push_rejection" in result}
    if pushed:
        lines += [
            "",
            f"Told to hold still against a held {SCENARIO_PUSH_N:g} N push from the reset, along the horizontal body "
            f"x / y or world z (`evaluate_push_rejection`), {protocol['scenario_episodes']} seeded episodes: the "
            "drift speed over 5-10 s [m/s], mean ± 95 % half-width, and the terminated episodes in brackets where "
            "any. The attainable-force envelope (docs/robot_model.md) holds more than 100 N along every one of "
            "these directions, so each can be held.",
            "",
            "| policy | " + " | ".join("+y" if d == "push" else d[len("push_") :] for d in PUSH_DIRECTIONS) + " |",
            "|---" * (len(PUSH_DIRECTIONS) + 1) + "|",
        ]
        for name, rows in pushed.items():
            cells = []
            for direction in PUSH_DIRECTIONS:
                r = rows[direction]
                cells.append(
                    f"{r['drift_mps']:.3f} ± {r['drift_ci95_mps']:.3f}"
                    + (f" ({r['terminated']})" if r["terminated"] else "")
                )
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if "apc32" in results and "ppo" in results:
        comparisons = {
            level: compare(results["apc32"]["tracking"][level], results["ppo"]["tracking"][level])
            for level in results["apc32"]["tracking"]
        }
        methods = {c["method"] for c in comparisons.values()}
        how = (
            "paired over the same seeded episodes"
            if methods == {"paired"}
            else "Welch"
            if methods == {"welch"}
            else "paired where the episodes match, else Welch"
        )
        lines += [
            "",
            f"APC (latent 32) minus PPO, difference of means ± 95 % half-width ({how}):",
            "",
            "| F [N] | tracking diff | APC better? | RMSE diff [m/s] | APC better? |",
            "|---|---|---|---|---|",
        ]
        for level, c in comparisons.items():
            lines.append(
                f"| {level} | {_fmt(c['tracking_diff'])} | {c['apc_better_tracking']} | "
                f"{_fmt(c['rmse_diff'])} | {c['apc_better_rmse']} |"
            )
    return lines


if __name__ == "__main__":
    sys.exit(main())
