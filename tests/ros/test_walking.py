"""The land gait through the two nodes (lockstep, Fast DDS): apc_node runs policies/walk unchanged,
sim_node's land world (water off, flat floor) walks the robot forward when told to and keeps it up."""

from __future__ import annotations

from ._util import require_sourced_env

require_sourced_env()  # before the ROS imports below

from pathlib import Path

import numpy as np
import pytest

from ._util import REPO_ROOT
from .test_behaviour import _loop_events, _mean_vx, _start

WALK_BUNDLE = Path(REPO_ROOT) / "policies" / "walk"
LAND = {"water_enabled": False}


@pytest.fixture
def walk_bundle() -> Path:
    assert (WALK_BUNDLE / "manifest.json").is_file(), f"the land gait is shipped at {WALK_BUNDLE}"
    return WALK_BUNDLE


def test_walks_forward_on_land(stack, probe, walk_bundle):
    t0, sim = _start(stack, probe, walk_bundle, sim_params=LAND, vx=0.5)
    probe.wait_sim_time(t0 + 6.1, timeout=240)
    v = _mean_vx(probe, t0 + 3.0, t0 + 6.0)
    truth = probe.window("/sim/ground_truth", t0 + 3.0, t0 + 6.0)
    heights = np.array([m.base_position_m.z for m in truth])
    print(f"body velocity over 3-6 s: {v.round(3).tolist()} (command vx 0.5); trunk {heights.min():.3f} m up")
    # The batched evaluation's gain is in policies/WALKING.md; this bar only asks that it walks, upright.
    assert v[0] > 0.3, f"vx {v[0]:.3f} m/s, commanded 0.5 ({_loop_events(probe, sim)})"
    assert heights.min() > 0.25, f"the trunk came down to {heights.min():.3f} m"


def test_stands_still_when_told_to(stack, probe, walk_bundle):
    t0, sim = _start(stack, probe, walk_bundle, sim_params=LAND)
    probe.wait_sim_time(t0 + 6.1, timeout=240)
    v = _mean_vx(probe, t0 + 3.0, t0 + 6.0)
    print(f"body velocity over 3-6 s: {v.round(3).tolist()} (all-zero command)")
    assert np.linalg.norm(v[:2]) < 0.15, f"drifted at {v.round(3).tolist()} m/s ({_loop_events(probe, sim)})"
