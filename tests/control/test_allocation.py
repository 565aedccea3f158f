"""The allocation controller: the allocator's contract, and holding a sideways push in the batched env."""

import numpy as np
import pytest

from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry
from apc_controller.allocation.allocator import ThrustAllocator
from apc_controller.allocation.controller import AllocationPolicy
from apc_controller.evaluation import evaluate

UP = np.array([[0.0, 0.0, 1.0]])


def _settle(allocator, wrench, health=np.ones((1, 4)), calls=60):
    for _ in range(calls):
        allocation = allocator.solve(wrench, UP, health)
    return allocation


@pytest.mark.parametrize(
    "wrench",
    [
        (40.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        (0.0, 30.0, 0.0, 0.0, 0.0, 0.0),  # sideways: needs flexion + abduction together
        (0.0, 0.0, -30.0, 0.0, 0.0, 0.0),
        (-20.0, 15.0, 10.0, 2.0, -3.0, 5.0),
    ],
)
def test_attainable_wrench_is_reproduced(wrench):
    allocation = _settle(ThrustAllocator(1), np.array([wrench]))
    # the model's wrench at the commanded pose, independent of the allocator's own bookkeeping
    frames = geometry.leg_frames(allocation.pose_rad[0])
    produced = geometry.thrust_wrench_matrix(frames) @ allocation.thrusts_n[0] + geometry.hydrostatic_wrench(
        frames, UP[0]
    )
    # The pull towards the rest pose costs up to about 3.3 N and 1 N m of static error (measured;
    # AllocatorConfig.pose_weight); the velocity loop's integrals remove it in closed loop.
    np.testing.assert_allclose(produced[:3], wrench[:3], atol=4.0)  # N
    np.testing.assert_allclose(produced[3:], wrench[3:], atol=1.2)  # N m


def test_unattainable_wrench_saturates_and_keeps_the_moment():
    allocation = _settle(ThrustAllocator(1), np.array([[0.0, 2000.0, 0.0, 0.0, 0.0, 0.0]]))
    assert np.all(np.isfinite(allocation.thrusts_n))
    assert allocation.wrench[0, 1] > 50.0  # pushes as far as it can the asked way
    assert np.abs(allocation.wrench[0, [0, 2]]).max() < 8.0  # and little any other way
    assert np.abs(allocation.wrench[0, 3:]).max() < 5.0  # the moments nearly kept: the robot stays level


def test_limits_hold_for_any_request_and_a_failed_thruster_gets_zero():
    rng = np.random.default_rng(0)
    allocator = ThrustAllocator(16)
    health = np.ones((16, 4))
    health[:, 2] = 0.0  # RL failed
    for _ in range(40):
        wrench = rng.normal(0.0, 200.0, (16, 6))
        up = rng.normal([0.0, 0.0, 1.0], 0.2, (16, 3))
        allocation = allocator.solve(wrench, up / np.linalg.norm(up, axis=1, keepdims=True), health)
        assert np.all(allocation.thrusts_n >= spec.THRUST_MIN_N) and np.all(allocation.thrusts_n <= spec.THRUST_MAX_N)
        assert np.all(allocation.joint_targets_rad >= spec.JOINT_LOWER_RAD)
        assert np.all(allocation.joint_targets_rad <= spec.JOINT_UPPER_RAD)
        assert np.all(allocation.thrusts_n[:, 2] == 0.0)
        calves = allocation.pose_rad[:, geometry.CALF_INDEX]
        np.testing.assert_array_equal(calves, np.tile(spec.NOMINAL_JOINT_POS_RAD[geometry.CALF_INDEX], (16, 1)))


def test_a_failed_thruster_is_compensated_by_the_others():
    health = np.array([[1.0, 0.0, 1.0, 1.0]])
    allocation = _settle(ThrustAllocator(1), np.array([[40.0, 0.0, 0.0, 0.0, 0.0, 0.0]]), health)
    assert allocation.thrusts_n[0, 1] == 0.0
    np.testing.assert_allclose(allocation.wrench[0], [40.0, 0, 0, 0, 0, 0], atol=1.0)


# Held 50 N pushes along the body's +-y (the direction the learned policies were carried away by),
# zero command, 8 seeded episodes each: the oracle allocation controller's drift over 5-10 s. Measured
# 0.041 / 0.039 m/s at +y / -y (policies/EVALUATION.md has the 32-episode figures); policies/apc32 drifts
# 0.44-0.51 m/s. A push held from the reset, before the legs have reached a sideways pose, tips the robot
# in 1 of the 8 +y episodes (1 of 32 in EVALUATION.md): one is allowed, more is not.
DRIFT_BAR_MPS = 0.10
TERMINATED_ALLOWED = 1


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_allocation_controller_holds_a_50_n_sideways_push(sign):
    rows = evaluate.evaluate_body_push(AllocationPolicy(), axis=1, sign=sign, episodes=8, seed=3000)
    print(f"drift under a {sign * 50:+.0f} N body-y push: {rows['drift_mps']:.3f} m/s, {rows['terminated']} tipped")
    assert rows["terminated"] <= TERMINATED_ALLOWED
    assert rows["drift_mps"] <= DRIFT_BAR_MPS


def test_allocation_controller_follows_a_sideways_command():
    row = evaluate.evaluate_command_response(AllocationPolicy(), np.array([[0.0, 0.3, 0.0, 0.0]]), episodes=4)[0]
    assert row["terminated"] == 0
    assert abs(row["response"][1] - 0.3) < 0.05, row["response"]


def test_oracle_needs_the_privileged_vector_and_estimator_needs_a_predictor():
    stepper = AllocationPolicy().controller(1)
    with pytest.raises(ValueError, match="privileged"):
        stepper.step(np.zeros((1, 57), np.float32))

    class NoPredictor:
        predictor = None

    with pytest.raises(ValueError, match="predictor"):
        AllocationPolicy(estimator=NoPredictor())
