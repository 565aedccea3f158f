"""Print and plot the attainable-force envelope (apc_sim.force_envelope): which steady pushes the robot can
physically hold, per direction, healthy and with each single thruster failed.

    python scripts/force_envelope.py                       # table on stdout, docs/figures/force_envelope.png
    python scripts/force_envelope.py --json envelope.json  # also the optima (poses, thrusts)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from apc_sim import force_envelope as fe  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _label(direction: np.ndarray) -> str:
    names = ("x", "y", "z")
    return " ".join(f"{'+' if v > 0 else '-'}{n}" for v, n in zip(np.sign(np.round(direction, 6)), names) if v)


def main() -> int:
    """Compute, print and plot the envelope."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--starts", type=int, default=4, help="SLSQP starting poses per direction")
    parser.add_argument("--push-n", type=float, default=50.0, help="the push a direction must hold to be rejectable")
    parser.add_argument("--png", type=Path, default=REPO / "docs" / "figures" / "force_envelope.png")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    start = time.monotonic()
    table = fe.envelope(starts=args.starts)
    cases = list(table)
    directions = [p.direction for p in table[cases[0]]]
    print(f"| direction (trunk frame) | {' | '.join(cases)} | {args.push_n:g} N rejectable |")
    print("|---" * (len(cases) + 2) + "|")
    forces = np.array([[p.force_n for p in table[c]] for c in cases]).T  # (directions, cases)
    for direction, row in zip(directions, forces):
        held = "all cases" if row.min() >= args.push_n else ("healthy only" if row[0] >= args.push_n else "no")
        print(f"| {_label(direction)} | {' | '.join(f'{v:.0f} N' for v in row)} | {held} |")
    worst_model = max(p.model_residual for c in cases for p in table[c])
    worst_mujoco = max(p.mujoco_residual for c in cases for p in table[c])
    print(
        f"\nlargest wrench residual at the optima: {worst_model:.1e} (model), {worst_mujoco:.1e} (MuJoCo "
        f"kinematics) [N, N m]; {time.monotonic() - start:.0f} s"
    )
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 10))
    image = ax.imshow(forces, cmap="viridis", aspect="auto", vmin=0)
    ax.set_xticks(range(len(cases)), cases, rotation=20)
    ax.set_yticks(range(len(directions)), [_label(d) for d in directions])
    for i, j in np.ndindex(forces.shape):
        ax.text(j, i, f"{forces[i, j]:.0f}", ha="center", va="center", color="w" if forces[i, j] < 100 else "k")
    ax.set_xlabel("thruster health")
    ax.set_ylabel("force direction (trunk frame, trunk level)")
    ax.set_title("Largest steady force held with zero net moment [N]")
    fig.colorbar(image, ax=ax, label="force [N]")
    fig.tight_layout()
    fig.savefig(args.png, dpi=90)
    print(f"wrote {args.png}")
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {
                    c: [
                        {
                            "direction": p.direction.tolist(),
                            "force_n": p.force_n,
                            "joint_pos_rad": p.joint_pos_rad.tolist(),
                            "thrusts_n": p.thrusts_n.tolist(),
                            "mujoco_residual": p.mujoco_residual,
                        }
                        for p in table[c]
                    ]
                    for c in cases
                },
                indent=1,
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
