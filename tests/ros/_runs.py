"""Recorded runs shared by the ROS tests: a lockstep stack under the recorder, and a short mission."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

from ._util import REPO_ROOT, node_env


def start_recorded_stack(stack, bundle_path: Path, bag: Path, topics) -> object:
    """recorder_node into ``bag``, apc_node on ``bundle_path`` and a lockstep sim_node; returns the
    recorder once it has recorded a first message on each of ``topics``."""
    recorder = stack.recorder(bag)
    stack.apc(bundle_path, cmd_vel_timeout_s=5.0)
    stack.sim(mode="lockstep")
    for topic in topics:
        recorder.wait_for_line(rf"first message on {topic}$", timeout=90)
    return recorder


def stop_recorder(recorder) -> None:
    """Stop the recorder as a user does (SIGINT) and check that it closed its bag cleanly."""
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=30) == 0, f"recorder_node did not exit cleanly; its output:\n{recorder.output}"


SHORT_MISSION = {"description": "forward", "duration_s": 2.0, "commands": [[0.0, [0.5, 0, 0, 0]]]}


def run_short_mission(
    tmp_path: Path,
    bundle_path: Path,
    *args: str,
    env: dict | None = None,
    timeout: float = 900,
    mission: dict | None = None,
):
    """scripts/run_mission.py on ``mission`` (default: 2 s forward) into ``tmp_path / "run"``; returns
    the completed process and the run folder."""
    mission_file = tmp_path / "short.json"
    mission_file.write_text(json.dumps(SHORT_MISSION if mission is None else mission))
    out = tmp_path / "run"
    done = subprocess.run(
        [
            sys.executable,
            str(REPO_ROOT / "scripts" / "run_mission.py"),
            *("--policy", str(bundle_path), "--mission", str(mission_file), "--out", str(out)),
            *args,
        ],
        env=node_env(**(env or {})),
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return done, out
