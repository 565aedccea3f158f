#!/usr/bin/env python3
"""Train an APC (or baseline) policy and export it as a bundle.

  python scripts/train.py --config apc32                # stage 1 + stage 2 + export to policies/apc32
  python scripts/train.py --config apc32 --stage 1      # one stage (resumes from runs/apc32 by default)
  python scripts/train.py --config ppo                  # the PPO (domain randomisation) baseline
  python scripts/train.py --config apc32_wo_re          # stage 2 without reconstruction, apc32's teacher
  python scripts/train.py --config apc32_paper_student  # stage 2 with the paper's smaller student, apc32's teacher
  python scripts/train.py --config apc32 --smoke        # every stage end to end in well under 2 minutes
  python scripts/train.py --config apc32 --teacher-bundle policies/apc32 --export /tmp/new
                                                        # a new student for a shipped policy (no stage 1)

TensorBoard logs and checkpoints go to runs/<config>/ (``tensorboard --logdir runs``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import torch

from apc_controller.learning.bundle import BundleError, PolicyBundle, export_bundle
from apc_controller.learning.config import KNOWN_CONFIGS, apply_override, make_config
from apc_controller.learning.models import Predictor
from apc_controller.learning.runners import (
    build_student,
    load_frozen_actor,
    phase_env_configs,
    safe_load,
    train_stage1,
    train_stage2,
)
from apc_sim.batched_env import default_nthread

REPO = Path(__file__).resolve().parents[1]


def git_commit() -> str:
    """The repository's HEAD commit hash, or "unknown" without git."""
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def git_dirty() -> bool | None:
    """Whether tracked files other than policies/ differ from that commit (then the commit alone does not
    reproduce the run; the shipped bundles themselves do not count)."""
    try:
        return bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)policies"],
                cwd=REPO,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
    except (OSError, subprocess.CalledProcessError):
        return None


def machine() -> dict:
    """Platform, processor, CPU count and torch version, recorded with the run."""
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "torch": torch.__version__,
    }  # torch threads: per stage, set below


def main() -> int:
    """Train the requested stages of the config and export the bundle; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="apc32", choices=KNOWN_CONFIGS)
    parser.add_argument("--stage", default="all", choices=["1", "2", "all", "export"])
    parser.add_argument("--smoke", action="store_true", help="tiny run of every stage (tests)")
    parser.add_argument("--runs", type=Path, default=REPO / "runs", help="checkpoints and TensorBoard logs")
    parser.add_argument("--export", type=Path, default=None, help="bundle directory (default policies/<config>)")
    parser.add_argument("--no-resume", action="store_true", help="start from scratch even if checkpoints exist")
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="MuJoCo threads (default: 2, at most the cores); also stage 2's torch threads",
    )
    parser.add_argument(
        "--torch-threads",
        type=int,
        default=None,
        help="torch threads of both stages (default: 1 in stage 1, whose 2x32 PPO networks "
        "ran slower with two, 0.90 against 0.65 s per iteration with 2 MuJoCo threads; "
        "--threads, else 2, in stage 2, whose CNN gains from two; set per stage, not inherited)",
    )
    parser.add_argument("--stage1-minutes", type=float, default=None)
    parser.add_argument("--stage2-minutes", type=float, default=None)
    parser.add_argument(
        "--stage2-fault-probability",
        type=float,
        default=None,
        help="thruster-fault probability per 4 s while the student learns (default: config, "
        "0.3; the faults recover, see stage2.env.fault_recovery_probability)",
    )
    parser.add_argument(
        "--stage2-replay",
        type=int,
        default=None,
        help="student batches drawn from the last N iterations' samples (default: config)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="STAGE.FIELD=VALUE",
        help="override a config field, e.g. stage2.mini_batches=12 or "
        "stage2.env.fault_onset=any_step (env.* goes to the stage's EnvConfig overrides; "
        "VALUE is read as JSON, else as a string); repeatable",
    )
    parser.add_argument(
        "--teacher-bundle",
        type=Path,
        default=None,
        metavar="DIR",
        help="stage 2 and export take the frozen policy + teacher from this policy bundle "
        "(e.g. policies/apc32) instead of a stage-1 checkpoint: a new student for a "
        "shipped policy",
    )
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args()
    command_start = time.monotonic()

    cfg = make_config(args.config + ("_smoke" if args.smoke else ""))
    if args.seed is not None:
        cfg.seed = args.seed
    if args.stage1_minutes is not None:
        cfg.stage1.wall_time_min = args.stage1_minutes
    if args.stage2_minutes is not None and cfg.stage2 is not None:
        cfg.stage2.wall_time_min = args.stage2_minutes
    assignments = []  # the stage-2 shorthands are --set assignments: one override mechanism
    if cfg.stage2 is not None and args.stage2_fault_probability is not None:
        assignments.append(f"stage2.env.fault_probability={args.stage2_fault_probability}")
    if cfg.stage2 is not None and args.stage2_replay is not None:
        assignments.append(f"stage2.replay_iterations={args.stage2_replay}")
    for assignment in assignments + args.set:
        try:
            apply_override(cfg, assignment)
        except ValueError as error:
            parser.error(str(error))
    try:  # a bad final phase is refused now, not when training reaches it
        phase_env_configs(cfg.stage1)
    except ValueError as error:
        parser.error(str(error))
    run_dir = args.runs / cfg.name
    teacher_dir = args.runs / cfg.teacher_from if cfg.teacher_from else run_dir
    export_dir = args.export or REPO / "policies" / cfg.name
    resume = not args.no_resume
    record: dict = {
        "config": cfg.to_dict(),
        "seed": cfg.seed,
        "machine": machine(),
        "git_commit": git_commit(),
        "git_dirty": git_dirty(),
        "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }

    if args.teacher_bundle is not None:
        if args.stage == "1" or cfg.stage2 is None:
            parser.error("--teacher-bundle replaces stage 1: use it with --stage 2, export or all of an APC config")
        try:  # refuse a foreign, tampered or mismatched bundle before any training starts
            teacher_manifest = PolicyBundle(args.teacher_bundle).manifest
            load_frozen_actor(cfg, args.teacher_bundle)
        except (BundleError, ValueError) as error:
            print(f"[train] {error}", file=sys.stderr)
            return 2
        record["teacher_bundle"] = {
            "path": str(args.teacher_bundle),
            "weights_sha256": teacher_manifest["weights_sha256"],
        }
        if "stage1" in teacher_manifest:
            record["stage1"] = teacher_manifest["stage1"]
    elif args.stage in ("1", "all") and not cfg.teacher_from:
        torch.set_num_threads(args.torch_threads or 1)
        record["machine"]["torch_threads_stage1"] = torch.get_num_threads()
        result = train_stage1(cfg, run_dir, resume=resume, nthread=args.threads, quiet=args.quiet)
        print(
            f"[train] stage 1: {result.iterations} iterations, {result.env_steps} env steps, "
            f"{result.wall_time_s / 60:.1f} min -> {result.checkpoint}"
        )
    teacher_source = args.teacher_bundle or teacher_dir / "stage1" / "checkpoint.pt"
    if args.stage in ("2", "all") and cfg.stage2 is not None:
        if not teacher_source.exists():
            print(
                f"[train] stage 2 needs the stage-1 checkpoint {teacher_source}: train "
                f"{cfg.teacher_from or cfg.name} stage 1 first (or pass --teacher-bundle)",
                file=sys.stderr,
            )
            return 2
        # Set here, not inherited: stage 1 has just set one thread, and the student's CNN runs about 1.5x
        # faster on two.
        torch.set_num_threads(args.torch_threads or args.threads or default_nthread())
        record["machine"]["torch_threads_stage2"] = torch.get_num_threads()
        result, _ = train_stage2(cfg, teacher_source, run_dir, resume=resume, nthread=args.threads, quiet=args.quiet)
        print(
            f"[train] stage 2: {result.iterations} iterations, {result.env_steps} env steps, "
            f"{result.wall_time_s / 60:.1f} min -> {result.checkpoint}"
        )

    if args.stage in ("all", "export"):
        actor = load_frozen_actor(cfg, teacher_source)
        student = predictor = None
        for stage in ("2",) if args.teacher_bundle else ("1", "2"):
            progress_file = (teacher_dir if stage == "1" else run_dir) / f"stage{stage}" / "progress.json"
            if progress_file.exists():
                progress = json.loads(progress_file.read_text())
                record[f"stage{stage}"] = {k: progress[k] for k in ("iterations", "env_steps", "wall_time_s")}
                record[f"stage{stage}"]["final_training_log"] = progress.get("last_log", {})
        if cfg.stage2 is not None:
            state = safe_load(run_dir / "stage2" / "checkpoint.pt")
            student, predictor = build_student(cfg.latent_dim, cfg.stage2), Predictor(cfg.latent_dim)
            student.load_state_dict(state["student"])
            predictor.load_state_dict(state["predictor"])
        # What this invocation cost end to end (building the envs and checkpoint writes included); the
        # sum of the stages' wall_time_s only when the stages ran here, from scratch.
        record["command_wall_time_s"] = time.monotonic() - command_start
        path = export_bundle(export_dir, actor, cfg.stage1.runner, cfg.kind, cfg.latent_dim, student, predictor, record)
        print(f"[train] exported bundle -> {path}")
    print(f"[train] this command took {(time.monotonic() - command_start) / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
