#!/usr/bin/env python3
"""Regenerate the paper's results (Table II, Figs. 4-8) from the shipped policies, into results/.

  python scripts/reproduce_paper.py                 # everything, about 20 min on 2 cores
  python scripts/reproduce_paper.py --quick --out /tmp/paper   # a few episodes: checks the pipeline
  python scripts/reproduce_paper.py --policies apc32 ppo       # a subset of Table II's rows

Writes (under --out, default results/):
  table2.md, table2.csv, table2_faults.csv   Table II at 0 / 30 / 50 / 80 N beside the paper's, and the
                                             thruster-failure table;
  fig4_velocity_tracking.png                 commanded vs achieved vx, vy, yaw rate (apc32, ppo);
  fig5_adaptation.png                        true vs predicted disturbance and health, thrusts, joints;
  fig6_circle.png, fig7_line.png             circle / line following with a sudden push, APC vs PPO;
  fig6_snapshots.png                         the robot on the circle, rendered offscreen (where GL works);
  fig8_tsne.png                              t-SNE of the student latents per disturbance and fault;
  results.json                               every number above (no time series), with the protocol.
How each number is computed: results/README.md and the docstrings of apc_controller.evaluation.paper.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from apc_controller.allocation.controller import ESTIMATOR_BUNDLE
from apc_controller.evaluation import paper, paper_figures, paper_report
from apc_controller.evaluation.path_following import PathFollowingProtocol, evaluate_path_following
from apc_controller.evaluation.policies import load_policy
from apc_controller.learning.bundle import MANIFEST_FILE, swimming_policies

REPO = Path(__file__).resolve().parents[1]
#: Table II's rows in the paper's column order, then the other shipped bundles and the model-based
#: controller; missing bundles are skipped with a message.
DEFAULT_ROWS = ("apc16", "apc32", "apc64", "ppo", "apc32_wo_re")
ALLOCATION = "allocation"
APC, PPO = "apc32", "ppo"  # the pair the figures compare


def default_names(root: Path) -> list[str]:
    """The paper's rows, every other shipped policy bundle, and the allocation controller."""
    shipped = swimming_policies(root)
    names = [n for n in DEFAULT_ROWS if n in shipped] + [n for n in shipped if n not in DEFAULT_ROWS]
    if (root / ESTIMATOR_BUNDLE / MANIFEST_FILE).is_file():
        names.append(ALLOCATION)
    return names


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def _log(message: str, start: float, stages: dict[str, float]) -> None:
    """Print a stage's start and record its start time [s from ``start``] under ``message``."""
    stages[message] = time.monotonic() - start
    print(f"[reproduce {stages[message]:6.0f} s] {message}", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run every experiment and write results/; returns 0."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=REPO / "results")
    parser.add_argument("--root", type=Path, default=REPO / "policies", help="where the bundles are")
    parser.add_argument(
        "--policies", nargs="*", default=None, help=f"Table II's rows (default: all, '{ALLOCATION}' included)"
    )
    parser.add_argument("--quick", action="store_true", help="4 episodes per cell, 0 and 50 N only: a pipeline check")
    parser.add_argument("--threads", type=int, default=None, help="MuJoCo rollout threads (default: all cores)")
    args = parser.parse_args(argv)
    start, stages = time.monotonic(), {}
    names = args.policies if args.policies else default_names(args.root)
    try:
        policies = {name: load_policy(args.root, name) for name in names}
    except (OSError, ValueError) as error:
        parser.error(str(error))
    protocol = paper.PaperProtocol()
    path_protocol = PathFollowingProtocol()
    if args.quick:
        protocol = dataclasses.replace(
            protocol, levels_n=(0.0, 50.0), episodes=4, fault_episodes=4, latent_episodes=2, latent_duration_s=5.0
        )
        path_protocol = dataclasses.replace(path_protocol, episodes=2, duration_s=20.0, push_start_s=6.0)
    args.out.mkdir(parents=True, exist_ok=True)
    given = sys.argv[1:] if argv is None else argv
    command = "python scripts/reproduce_paper.py" + (" " + shlex.join(given) if given else "")

    _log(f"Table II: {', '.join(names)} at {', '.join(f'{f:g}' for f in protocol.levels_n)} N", start, stages)
    results = paper.table2(policies, protocol, args.threads)
    results["protocol"] = dataclasses.asdict(protocol)

    figure_pair = {n: policies[n] for n in (APC, PPO) if n in policies}
    _log(f"Fig. 4 and 5: scripted episodes of {', '.join(figure_pair)}", start, stages)
    velocity = {
        n: paper.trace(
            p, paper.VELOCITY_SCENARIO, paper.VELOCITY_DURATION_S, protocol.trace_seed, paper.VELOCITY_DISTURBANCE_N
        )
        for n, p in figure_pair.items()
    }
    if velocity:
        paper_figures.velocity_tracking(velocity, args.out / "fig4_velocity_tracking.png")
    estimator = next((n for n in figure_pair if policies[n].latent_dim > 0), None)
    if estimator is not None:
        adaptation = paper.trace(
            policies[estimator], paper.ADAPTATION_SCENARIO, paper.ADAPTATION_DURATION_S, protocol.trace_seed
        )
        paper_figures.adaptation(adaptation, estimator, args.out / "fig5_adaptation.png")
        results["adaptation_trace"] = _trace_summary(adaptation)

    _log(f"Figs. 6 and 7: path following of {', '.join(figure_pair)}", start, stages)
    paths = {
        n: evaluate_path_following(p, path_protocol, nthread=args.threads, keep_traces=True)
        for n, p in figure_pair.items()
    }
    if paths:
        paper_figures.path_following(paths, "circle_push", args.out / "fig6_circle.png")
        paper_figures.path_following(paths, "line_push", args.out / "fig7_line.png")
        results["path_following"] = {
            n: {run: r["runs"][run]["summary"] for run in ("line_push", "circle_push")} for n, r in paths.items()
        }
        results["path_following_protocol"] = dataclasses.asdict(path_protocol)
        results["snapshots"] = _snapshots(paths, args.out / "fig6_snapshots.png")

    if estimator is not None:
        _log(f"Fig. 8: latents of {estimator} under {len(paper.LATENT_CONDITIONS)} conditions", start, stages)
        samples = paper.latent_samples(policies[estimator], protocol, args.threads)
        embedding = paper.tsne_embedding(samples["latents"], seed=protocol.latent_seed)
        paper_figures.latent_tsne(samples, embedding, estimator, args.out / "fig8_tsne.png")
        results["latents"] = {
            "policy": estimator,
            "samples": int(len(samples["latents"])),
            **{
                k: samples[k]
                for k in (
                    "conditions",
                    "terminated_episodes",
                    "silhouette",
                    "nearest_centroid_accuracy",
                    "chance_accuracy",
                )
            },
        }

    results["wall_time_s"] = time.monotonic() - start
    results["stage_start_s"] = stages
    results["command"] = command
    (args.out / "table2.md").write_text("\n".join(paper_report.table2_markdown(results, command)) + "\n")
    (args.out / "table2.csv").write_text(paper_report.to_csv(paper_report.tracking_rows(results)))
    (args.out / "table2_faults.csv").write_text(paper_report.to_csv(paper_report.fault_rows(results)))
    stored = {k: v for k, v in results.items() if k != "tracking"}
    stored["tracking"] = {
        name: {level: {k: v for k, v in r.items() if not k.startswith("per_episode")} for level, r in levels.items()}
        for name, levels in results["tracking"].items()
    }
    (args.out / "results.json").write_text(json.dumps(_jsonable(stored), indent=1) + "\n")
    _log(f"wrote {args.out} in {results['wall_time_s'] / 60:.1f} min", start, stages)
    print((args.out / "table2.md").read_text())
    return 0


def _snapshots(paths: dict[str, dict], path: Path) -> str:
    """Render Fig. 6's snapshots of APC on the circle; returns the file's name, or the one-line reason
    why there is none (no offscreen GL here), which is also printed."""
    from apc_sim.offscreen_gl import RenderingUnavailable

    name = APC if APC in paths else next(iter(paths))
    try:
        paper_figures.circle_snapshots(paths[name], name, path)
    except RenderingUnavailable as error:
        print(f"[reproduce] no {path.name}: {error}", flush=True)
        return f"not rendered: {error}"
    return path.name


def _trace_summary(trace: dict) -> dict:
    """Fig. 5's trace in numbers: the estimate error while each push is held (after 1 s), and when the
    failed thruster's health estimate first falls below 0.5 after the failure."""
    t = trace["time_s"]
    error = np.linalg.norm(trace["force_estimate_n"] - trace["disturbance_body_n"], axis=1)
    summary = {}
    events = [s for s, _ in paper.ADAPTATION_SCENARIO.disturbances]
    for begin, end in zip(events, events[1:] + [paper.ADAPTATION_DURATION_S]):
        held = (t >= begin + 1.0) & (t < end) & trace["alive"]
        summary[f"estimate_error_n_{begin:g}_{end:g}s"] = float(error[held].mean()) if held.any() else None
    onset, thruster, _ = paper.ADAPTATION_SCENARIO.faults[0]
    flagged = np.flatnonzero((t >= onset) & (trace["health_estimate"][:, thruster] < 0.5))
    summary["fault_flagged_after_s"] = float(t[flagged[0]] - onset) if flagged.size else None
    summary["terminated"] = bool((~trace["alive"]).any())
    return summary


if __name__ == "__main__":
    sys.exit(main())
