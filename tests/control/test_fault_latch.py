"""The fault latch: confirmed failures stay reported until reset; brief dips do not latch."""

import numpy as np
import pytest

from apc_controller.evaluation import metrics
from apc_controller.fault_latch import FaultLatch


def _run(latch, series):
    return np.array([latch(np.array([[h, 1.0, 1.0, 1.0]]))[0, 0] for h in series])


def test_a_dip_shorter_than_the_confirmation_passes_through_unlatched():
    latch = FaultLatch(1, confirm_steps=5)
    series = [1.0] * 3 + [0.2] * 4 + [0.9] * 5
    np.testing.assert_array_equal(_run(latch, series), series)
    assert not latch.latched.any()


def test_a_confirmed_failure_stays_reported_after_the_estimate_recovers_until_reset():
    latch = FaultLatch(1, confirm_steps=5)
    reported = _run(latch, [1.0] * 3 + [0.2, 0.3, 0.1, 0.2, 0.2] + [0.9] * 10 + [0.05])
    np.testing.assert_allclose(reported[8:18], 0.2)  # the mean of the five confirming estimates
    assert reported[18] == pytest.approx(0.05)  # lower still: reported as it is
    latch.reset()
    assert _run(latch, [0.9])[0] == pytest.approx(0.9)


def test_only_the_masked_robots_are_reset():
    latch = FaultLatch(2, confirm_steps=1)
    latch(np.array([[0.1, 1, 1, 1], [0.1, 1, 1, 1]], float))
    latch.reset(np.array([True, False]))
    out = latch(np.ones((2, 4)))
    assert out[0, 0] == 1.0 and out[1, 0] == pytest.approx(0.1)


def test_invalid_settings_are_refused():
    with pytest.raises(ValueError):
        FaultLatch(1, threshold=0.0)
    with pytest.raises(ValueError):
        FaultLatch(1, confirm_steps=0)


def test_fault_detection_reports_how_long_an_identified_failure_stays_identified():
    truth = np.ones((100, 4))
    truth[20:, 2] = 0.0
    estimate = np.ones((100, 4))
    estimate[25:, 2] = 0.1
    estimate[60:80, 2] = 0.8  # forgets it for 20 of the 75 steps after identification
    result = metrics.fault_detection(estimate, truth, dt_s=0.02)
    assert result["identified"] == 1
    assert result["held_fractions"] == [pytest.approx(55 / 75)]
