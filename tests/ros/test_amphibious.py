"""The amphibious controller through the two nodes (lockstep, Fast DDS): apc_node with
``controller:=amphibious`` (policies/walk_slope on land, policies/apc32 in the water) walks from sim_node's
shore world's dry land down the slope into the water, and switches to swimming there."""

from __future__ import annotations

from ._util import require_sourced_env

require_sourced_env()  # before the ROS imports below

from pathlib import Path

import numpy as np
import pytest

from apc_common import names

from ._probe import DEFAULT_TOPICS
from ._util import REPO_ROOT
from .test_behaviour import _loop_events, _start

WALK_BUNDLE = Path(REPO_ROOT) / "policies" / "walk_slope"
SWIM_BUNDLE = Path(REPO_ROOT) / "policies" / "apc32"
#: On the dry land 2 m before the slope's crest (x = 1 m); the waterline is near x = 1.33 m.
SHORE = {"world": "shore", "shore_spawn_x_m": -1.0}


@pytest.mark.probe_topics(*DEFAULT_TOPICS, names.MEDIUM_ESTIMATE)
def test_walks_into_the_water_and_swims(stack, probe):
    assert (WALK_BUNDLE / "manifest.json").is_file() and (SWIM_BUNDLE / "manifest.json").is_file()
    t0, sim = _start(
        stack,
        probe,
        SWIM_BUNDLE,
        sim_params=SHORE,
        apc_params={"controller": "amphibious", "walk_policy_path": str(WALK_BUNDLE)},
        vx=0.5,
    )
    probe.wait_sim_time(t0 + 16.1, timeout=400)
    truth = probe.window("/sim/ground_truth", t0, t0 + 16.0)
    medium = probe.window("/apc/medium_estimate", t0, t0 + 16.0)
    x = np.array([m.base_position_m.x for m in truth])
    fraction = np.array([m.submerged_fraction for m in truth])
    modes = np.array([m.mode for m in medium])
    estimate = np.array([m.submerged_fraction for m in medium])
    print(
        f"x {x[0]:.2f} -> {x[-1]:.2f} m, true fraction {fraction[0]:.2f} -> {fraction[-1]:.2f}, "
        f"estimate {estimate[0]:.2f} -> {estimate[-1]:.2f}, modes {np.unique(modes).tolist()}"
    )
    assert x[-1] > 3.5, f"got to x = {x[-1]:.2f} m only ({_loop_events(probe, sim)})"
    assert fraction[-1] > 0.5, f"not in the water: true submerged fraction {fraction[-1]:.2f}"
    on_land = slice(0, len(modes) // 8)  # the first 2 s, on the dry land
    # (the spawn's first tick can read afloat: the trunk starts 5 cm up, the accelerometer at rest)
    assert np.mean(modes[on_land] == 0) > 0.9, f"modes on dry land: {modes[on_land].tolist()} (0 walk, 1 swim)"
    assert np.median(estimate[on_land]) < 0.2, f"the estimate on dry land: {estimate[on_land].round(2).tolist()}"
    assert modes[-1] == 1, "not swimming at the end"
