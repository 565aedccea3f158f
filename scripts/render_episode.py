#!/usr/bin/env python3
"""Run one seeded evaluation episode with a policy bundle and render it to an MP4 (and snapshots).

  python scripts/render_episode.py [--policy policies/apc32] [--seed 0] [--seconds 20]
                                   [--disturbance-n 50] [-o OUT.mp4] [--fps 25]
                                   [--width 480 --height 360] [--snapshots 0,5,10,15]

The episode is the evaluation protocol's (apc_controller.evaluation.video.episode_states: random
commands, random disturbances of level --disturbance-n, noise and thruster lag on) in the batched env,
the controller as deployed; it ends early if the robot overturns. The video (default
runs/videos/<policy>_seed<seed>_<F>N.mp4) follows the robot; ``--snapshots`` also writes the frames
at those times [s], side by side, to the video's path with the suffix .png. Exit codes: 0 written,
2 a bad command line, 3 offscreen rendering unavailable (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from apc_sim import offscreen_gl

REPO = Path(__file__).resolve().parents[1]
EXIT_NO_RENDERING = 3  # as scripts/render_bag.py's


def main(argv: list[str] | None = None) -> int:
    """Run and render the episode; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, default=REPO / "policies" / "apc32")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seconds", type=float, default=20.0, help="episode length [s of sim time]")
    parser.add_argument("--disturbance-n", type=float, default=0.0, help="random disturbance level [N]")
    parser.add_argument("-o", "--output", type=Path, default=None)
    parser.add_argument("--fps", type=float, default=25.0)
    parser.add_argument("--width", type=int, default=480, help="frame width [px], even")
    parser.add_argument("--height", type=int, default=360, help="frame height [px], even")
    parser.add_argument("--snapshots", default="", help="comma-separated episode times [s] for a still strip")
    args = parser.parse_args(argv)
    if args.width < 2 or args.height < 2 or args.width % 2 or args.height % 2 or not args.fps > 0:
        parser.error("--width and --height must be even and at least 2, --fps positive (H.264, yuv420p)")
    try:
        snapshot_times_s = [float(t) for t in args.snapshots.split(",") if t.strip()]
    except ValueError:
        parser.error(f"--snapshots must be comma-separated times in seconds, got {args.snapshots!r}")
    output = args.output or (
        REPO / "runs" / "videos" / f"{args.policy.name}_seed{args.seed}_{args.disturbance_n:g}N.mp4"
    )
    try:
        # Before mujoco is first imported (the env and the renderer import it): MUJOCO_GL is read then.
        backend = offscreen_gl.select_backend()
    except offscreen_gl.RenderingUnavailable as error:
        print(f"[render_episode] ERROR: {error}", file=sys.stderr)
        return EXIT_NO_RENDERING
    from apc_controller.evaluation.video import episode_states
    from apc_controller.learning.bundle import PolicyBundle
    from apc_sim.rendering import render_video, snapshot_strip

    start = time.monotonic()
    states = episode_states(PolicyBundle(args.policy), args.seconds, args.seed, args.disturbance_n)
    print(
        f"[render_episode] {args.policy.name}, seed {args.seed}, {args.disturbance_n:g} N: "
        f"{states.duration_s:.2f} s of sim time in {time.monotonic() - start:.1f} s"
        + ("" if states.duration_s >= args.seconds - 0.05 else " (the robot overturned)")
    )
    output.parent.mkdir(parents=True, exist_ok=True)
    result = render_video(states, output, args.fps, args.width, args.height)
    print(
        f"[render_episode] wrote {result.path}: {result.frames} frames at {result.fps:g} fps, "
        f"{args.width} x {args.height}, {result.size_bytes / 1e3:.0f} kB, in {result.wall_s:.1f} s "
        f"({1e3 * result.wall_s / result.frames:.0f} ms per frame, MUJOCO_GL={backend})"
    )
    if snapshot_times_s:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        strip_path = output.with_suffix(".png")
        plt.imsave(strip_path, snapshot_strip(states, snapshot_times_s, args.width, args.height))
        print(f"[render_episode] snapshots at {', '.join(f'{t:g}' for t in snapshot_times_s)} s: {strip_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
