#!/usr/bin/env python3
"""Render a recorded run's robot to an MP4: base pose from /sim/ground_truth, joints from /joint_states.

  python scripts/render_bag.py BAG [-o OUT.mp4] [--fps 25] [--width 480 --height 360]
                                   [--start-time-s T] [--namespace /robot1]

BAG is a rosbag2 MCAP bag directory (``runs/mission/<time>/bag``) or its .mcap file; the video goes to
OUT (default: BAG with the suffix .mp4), one frame per 1 / fps of sim time, the camera following the
robot. Exit codes: 0 written; 1 the bag cannot give the robot's states (no base pose in its ground
truth, no joint states, not a bag); 2 a bad command line; 3 offscreen rendering is unavailable here
(no EGL or OSMesa, or a MUJOCO_GL that does not work). Errors are one line on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mcap.exceptions import McapError

from apc_common import names
from apc_controller.evaluation.video import states_from_bag
from apc_sim import offscreen_gl

EXIT_BAD_BAG = 1
EXIT_NO_RENDERING = 3  # 2 is argparse's, for a bad command line


def default_output(bag: Path) -> Path:
    """The video's path when none is given: the bag directory (or .mcap file) with the suffix .mp4."""
    bag = Path(bag)
    return bag.with_suffix(".mp4") if bag.suffix == ".mcap" else bag.parent / f"{bag.name}.mp4"


def main(argv: list[str] | None = None) -> int:
    """Render the bag; returns the exit code (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", type=Path)
    parser.add_argument("-o", "--output", type=Path, default=None)
    parser.add_argument("--fps", type=float, default=25.0)
    parser.add_argument("--width", type=int, default=480, help="frame width [px], even")
    parser.add_argument("--height", type=int, default=360, help="frame height [px], even")
    parser.add_argument("--start-time-s", type=float, default=None, help="sim time [s] the video starts at")
    parser.add_argument("--namespace", default="/", help="the stack's ROS namespace in the bag (e.g. /robot1)")
    args = parser.parse_args(argv)
    if args.width < 2 or args.height < 2 or args.width % 2 or args.height % 2 or not args.fps > 0:
        parser.error("--width and --height must be even and at least 2, --fps positive (H.264, yuv420p)")
    output = args.output or default_output(args.bag)

    try:
        states = states_from_bag(args.bag, names.normalize_namespace(args.namespace))
        if args.start_time_s is not None:
            states = states.since(args.start_time_s)
    except (OSError, ValueError, McapError) as error:
        print(f"[render_bag] ERROR: {error}", file=sys.stderr)
        return EXIT_BAD_BAG
    try:
        # Before mujoco is first imported: a MUJOCO_GL whose library is missing makes that import fail.
        backend = offscreen_gl.select_backend()
        from apc_sim.rendering import TrackingCamera, render_video

        result = render_video(states, output, args.fps, args.width, args.height, TrackingCamera())
    except offscreen_gl.RenderingUnavailable as error:
        print(f"[render_bag] ERROR: {error}", file=sys.stderr)
        return EXIT_NO_RENDERING
    print(
        f"[render_bag] wrote {result.path}: {result.frames} frames at {result.fps:g} fps "
        f"({states.duration_s:.1f} s of sim time), {args.width} x {args.height}, {result.size_bytes / 1e3:.0f} kB, "
        f"in {result.wall_s:.1f} s ({1e3 * result.wall_s / result.frames:.0f} ms per frame, MUJOCO_GL={backend})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
