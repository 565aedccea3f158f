#!/usr/bin/env python3
"""Where is the estimate lost: in the teacher's latent or in the student's? (stage-2 diagnostic)

  python scripts/analysis/diagnose_latent.py --config apc32           # runs/apc32/stage{1,2}/checkpoint.pt

Rolls out the frozen stage-1 policy with the TEACHER latent in the loop (random disturbances, faults
at --fault-probability per thruster per 4 s) and decodes, with the stage-2 predictor, both the
teacher's latent z and the student's z' (from the same 50-step history). Prints, for each: the
fraction of failed-thruster time flagged (< 0.5), the false-alarm fraction of healthy time, and the
disturbance-force MAE [N]. A teacher column near perfect and a weak student column mean the
information is in z but the student does not recover it from the history.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from apc_common.observation import split_privileged
from apc_controller.learning.config import KNOWN_CONFIGS, make_config, make_env_config
from apc_controller.learning.history import ObservationHistory
from apc_controller.learning.models import Predictor
from apc_controller.learning.runners import build_student, load_frozen_actor, safe_load
from apc_sim.vec_env import AmphibiousVecEnv

REPO = Path(__file__).resolve().parents[2]


def main() -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="apc32", choices=[c for c in KNOWN_CONFIGS if c != "ppo"])
    parser.add_argument("--runs", type=Path, default=REPO / "runs")
    parser.add_argument("--envs", type=int, default=128)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument(
        "--fault-probability",
        type=float,
        default=None,
        help="per thruster per 4 s (default: the stage-2 world of the configuration)",
    )
    parser.add_argument("--seed", type=int, default=77)
    args = parser.parse_args()

    cfg = make_config(args.config)
    teacher_dir = args.runs / (cfg.teacher_from or cfg.name)
    world = dict(cfg.stage2.env_overrides)
    if args.fault_probability is not None:
        world["fault_probability"] = args.fault_probability
    env = AmphibiousVecEnv(args.envs, make_env_config(world), seed=args.seed, nthread=1)
    obs = env.get_observations()
    actor = load_frozen_actor(cfg, teacher_dir / "stage1" / "checkpoint.pt")
    state = safe_load(args.runs / cfg.name / "stage2" / "checkpoint.pt")
    student, predictor = build_student(cfg.latent_dim, cfg.stage2), Predictor(cfg.latent_dim)
    student.load_state_dict(state["student"])
    predictor.load_state_dict(state["predictor"])
    student.eval()
    predictor.eval()
    history = ObservationHistory(args.envs)
    dones = torch.ones(args.envs, dtype=torch.bool)
    decoded: dict[str, list] = {"teacher": [], "student": [], "true": []}
    with torch.no_grad():
        for _ in range(args.steps):
            window = torch.from_numpy(history.push(actor.normalised_observation(obs), dones))
            decoded["teacher"].append(predictor(actor.latent(obs)).numpy())
            decoded["student"].append(predictor(student(window)).numpy())
            decoded["true"].append(obs["privileged"].numpy())
            obs, _, dones, _ = env.step(actor(obs))  # the teacher's latent acts
    env.close()
    force_true, health_true = split_privileged(np.array(decoded["true"]))
    failed = health_true < 0.5
    print(
        f"{args.config}: {args.envs} envs x {args.steps} steps, teacher latent in the loop, "
        f"{failed.any(-1).mean():.0%} of samples with a failed thruster"
    )
    print("| latent decoded | failed-thruster time flagged | false alarms (healthy time) | force MAE [N] |")
    print("|---|---|---|---|")
    for name in ("teacher", "student"):
        force, health = split_privileged(np.array(decoded[name]))
        flagged = health < 0.5
        print(
            f"| {name} | {(flagged & failed).sum() / max(failed.sum(), 1):.3f} | "
            f"{(flagged & ~failed).sum() / max((~failed).sum(), 1):.4f} | {np.abs(force - force_true).mean():.2f} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
