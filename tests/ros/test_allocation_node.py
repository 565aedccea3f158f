"""apc_node with ``controller:=allocation`` over real DDS against sim_node (lockstep): it swims sideways
when told to and holds its course against a held sideways push, which the learned policies do not.

Needs policies/apc32_allocation (the student trained under the allocation controller).
"""

from __future__ import annotations

from ._util import REPO_ROOT, require_sourced_env

require_sourced_env()  # before the ROS imports below

import numpy as np
import pytest
from geometry_msgs.msg import Vector3

from apc_common.observation import quat_wxyz_to_rotmat
from apc_msgs.srv import SetDisturbance
from apc_sim.env_config import EnvConfig

from .test_behaviour import APC_PARAMS, _loop_events, _mean_vx, _start

ESTIMATOR = REPO_ROOT / "policies" / "apc32_allocation"
ALLOCATION_PARAMS = {**APC_PARAMS, "controller": "allocation", "estimator_path": str(ESTIMATOR)}


@pytest.fixture
def allocation_stack(stack):
    """``stack`` whose ``apc`` starts the allocation controller."""
    if not (ESTIMATOR / "manifest.json").is_file():
        pytest.skip(f"needs the allocation controller's estimator at {ESTIMATOR}")

    class AllocationStack:
        sim = stack.sim

        @staticmethod
        def apc(_policy, **params):
            return stack.apc(ESTIMATOR, **{**params, **ALLOCATION_PARAMS})

    return AllocationStack()


# One rerun: over DDS the allocation controller is not bit-repeatable (which tick each command lands on
# varies). In one fresh-clone full-suite run vy was followed but vx drifted 0.168 m/s (bar 0.1); it
# passed in the others.
@pytest.mark.flaky(reruns=1)
def test_sideways_command_is_followed(allocation_stack, probe):
    t0, sim = _start(allocation_stack, probe, ESTIMATOR, vy=0.3)
    probe.wait_sim_time(t0 + 5.1, timeout=240)
    v = _mean_vx(probe, t0 + 4.0, t0 + 5.0)
    print(f"body velocity over 4-5 s: {v.round(3).tolist()} (command vy 0.3)")
    assert abs(v[1] - 0.3) < 0.1, f"vy {v[1]:.3f} m/s, commanded 0.3 ({_loop_events(probe, sim)})"
    assert abs(v[0]) < 0.1


def test_held_sideways_push_is_resisted(allocation_stack, probe):
    t0, sim = _start(allocation_stack, probe, ESTIMATOR)
    probe.wait_sim_time(t0 + 1.0, timeout=180)
    o = probe.latest("/odom").pose.pose.orientation
    lateral = quat_wxyz_to_rotmat(np.array([o.w, o.x, o.y, o.z]))[:, 1]
    lateral[2] = 0.0
    force = 50.0 * lateral / np.linalg.norm(lateral)
    req = SetDisturbance.Request(use_random_process=False, force_n=Vector3(x=force[0], y=force[1], z=0.0))
    assert probe.call(SetDisturbance, "/sim/set_disturbance", req).success
    t_push = probe.sim_time()
    probe.wait_sim_time(t_push + 8.1, timeout=300)
    v = _mean_vx(probe, t_push + 3.0, t_push + 8.0)
    drift = float(np.linalg.norm(v))
    tilt = _largest_tilt_rad(probe, t_push, t_push + 8.0)
    print(
        f"body velocity 3-8 s into a held 50 N sideways push: {v.round(3).tolist()} (drift {drift:.3f} m/s), "
        f"largest tilt {tilt:.2f} rad; {_loop_events(probe, sim)}"
    )
    # In 96 batched episodes of this scenario (scripts/analysis/allocation_settings.py, the late sideways
    # push) the allocation controller drifts 0.036 m/s on average (largest 0.205), and 5 tip past the
    # evaluation's termination bound during the push: a known shortfall (policies/README.md), reported
    # here as such; the evaluation leaves those out of its drift too. policies/apc32 is carried sideways
    # at 0.4-0.5 m/s by this push (policies/EVALUATION.md).
    if tilt > TERMINATION_ANGLE_RAD:
        pytest.xfail(f"tipped over ({tilt:.2f} rad): the allocation controller's known shortfall")
    assert drift < 0.25, f"drift {drift:.3f} m/s ({_loop_events(probe, sim)})"


TERMINATION_ANGLE_RAD = EnvConfig().termination_angle_rad


def _largest_tilt_rad(probe, t0: float, t1: float) -> float:
    """The largest angle between the trunk's z axis and the vertical over [t0, t1] (ground truth)."""
    truth = probe.window("/sim/ground_truth", t0, t1)
    assert truth, "no ground truth in the push window"
    q = np.array([[m.base_orientation.x, m.base_orientation.y] for m in truth])
    return float(np.arccos(np.clip(1.0 - 2.0 * (q**2).sum(axis=1), -1.0, 1.0)).max())
