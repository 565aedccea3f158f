"""Metrics of the paper and of this project's evaluation, on plain arrays (time along axis 0).

Used by the batched-env evaluation and by the ROS run report, so both compute the same numbers.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from apc_sim.reward import (
    normalised_tracking,  # the one definition: (r_vel + r_ang) / 4
    velocity_terms_per_axis,
)

FAULT_THRESHOLD = 0.5


def t_quantile(probability: float, dof: float) -> float:
    """The ``probability`` quantile of Student's t with ``dof`` degrees of freedom (scipy.stats.t.ppf)."""
    return float(stats.t.ppf(probability, dof))


def mean_ci95(values: np.ndarray) -> tuple[float, float]:
    """Mean and the half-width of its 95 % confidence interval: Student t with n - 1 degrees of freedom
    (t_0.975 = 2.0096 at 50 values; scipy.stats), times the standard error. An infinite half-width
    for one value, (nan, nan) for none."""
    values = np.asarray(values, float).ravel()
    if values.size == 0:
        return math.nan, math.nan
    if values.size == 1:
        return float(values[0]), math.inf
    t = t_quantile(0.975, values.size - 1)
    return float(values.mean()), float(t * values.std(ddof=1) / math.sqrt(values.size))


def steps_since_change(commands: np.ndarray, disturbance: np.ndarray) -> np.ndarray:
    """Steps since the last change of command or disturbance (0 at a change and at t = 0), (T, ...) -> (T, ...).

    Inputs have time on axis 0 and the vector on the last axis; changes are detected per series.
    """
    changed = np.zeros(commands.shape[:-1], dtype=bool)
    changed[0] = True
    changed[1:] = np.any(commands[1:] != commands[:-1], -1) | np.any(disturbance[1:] != disturbance[:-1], -1)
    steps_since = np.zeros(changed.shape, dtype=np.int64)
    count = np.zeros(changed.shape[1:], dtype=np.int64)
    for t in range(changed.shape[0]):
        count = np.where(changed[t], 0, count + 1)
        steps_since[t] = count
    return steps_since


def steady_state_mask(commands: np.ndarray, disturbance: np.ndarray, dt_s: float, settle_s: float = 1.0) -> np.ndarray:
    """True for samples at least ``settle_s`` after any change of command or disturbance (T, ...) -> (T, ...)."""
    return steps_since_change(commands, disturbance) * dt_s >= settle_s


def velocity_rmse(lin_vel_mps: np.ndarray, commanded_mps: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root-mean-square error of the 3 body-frame linear velocity components [m/s] over masked samples."""
    error_sq = (np.asarray(lin_vel_mps) - np.asarray(commanded_mps)) ** 2  # (..., 3)
    if mask is not None:
        error_sq = error_sq[np.asarray(mask, bool)]
    return float(np.sqrt(error_sq.mean())) if error_sq.size else math.nan


def command_following(
    lin_vel_mps: np.ndarray, commanded_mps: np.ndarray, mask: np.ndarray | None = None
) -> dict[str, list[float]]:
    """Per body axis x, y, z over masked samples: ``gain`` = least-squares slope of achieved over
    commanded velocity through the origin (1 follows the command, 0 ignores it) and ``rmse_mps``.
    A diagnostic: a low gain on one axis shows a command the policy never learned to follow."""
    achieved, commanded = np.asarray(lin_vel_mps, float), np.asarray(commanded_mps, float)
    if mask is not None:
        achieved, commanded = achieved[np.asarray(mask, bool)], commanded[np.asarray(mask, bool)]
    achieved, commanded = achieved.reshape(-1, 3), commanded.reshape(-1, 3)
    if not achieved.size:
        return {"gain": [math.nan] * 3, "rmse_mps": [math.nan] * 3}
    power = (commanded**2).sum(0)
    gain = np.where(power > 0, (achieved * commanded).sum(0) / np.where(power > 0, power, 1.0), math.nan)
    rmse = np.sqrt(((achieved - commanded) ** 2).mean(0))
    return {"gain": gain.tolist(), "rmse_mps": rmse.tolist()}


TRACKING_TERMS = ("vx", "vy", "vz", "yaw_rate")


def tracking_deficit(
    lin_vel_mps: np.ndarray, commands: np.ndarray, r_ang: np.ndarray, alive: np.ndarray
) -> dict[str, float]:
    """Where the normalised tracking reward is lost: 1 - mean(alive x tracking) split into the share of
    each summand of (r_vel + r_ang) / 4 (vx, vy, vz, yaw_rate) over live samples and ``terminated`` (the
    samples after a termination, which score 0). The five shares sum to 1 - mean tracking."""
    alive = np.asarray(alive, float)
    per_axis = velocity_terms_per_axis(np.asarray(lin_vel_mps), np.asarray(commands))
    losses = np.concatenate([1.0 - per_axis, (1.0 - np.asarray(r_ang))[..., None]], -1) / 4.0
    shares = {name: float((losses[..., i] * alive).mean()) for i, name in enumerate(TRACKING_TERMS)}
    shares["terminated"] = float((1.0 - alive).mean())
    return shares


def disturbance_mae(estimate_n: np.ndarray, true_n: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean absolute error per axis of the disturbance-force estimate [N] (the paper's Err)."""
    error = np.abs(np.asarray(estimate_n) - np.asarray(true_n))
    if mask is not None:
        error = error[np.asarray(mask, bool)]
    return float(error.mean()) if error.size else math.nan


def fault_detection(
    health_estimate: np.ndarray,
    health_true: np.ndarray,
    dt_s: float,
    window_s: float = 1.0,
    threshold: float = FAULT_THRESHOLD,
) -> dict:
    """Thruster-fault detection of one run: arrays (T, 4) of estimated and true health.

    A failure (true health drops below ``threshold``) is identified when, within ``window_s``, the failed
    thruster's estimate is below the threshold while every healthy thruster's is above it. Returns the
    failures, the identified ones, their delays [s], the false-alarm fraction of healthy
    thruster-time (estimate below threshold while truly healthy), and per identified failure the
    fraction of the steps from identification to the end of that failure (or of the run) on which the
    failed thruster's estimate stays below the threshold (``held_fractions``).
    """
    health_estimate, health_true = np.asarray(health_estimate), np.asarray(health_true)
    failed_true = health_true < threshold
    flagged = health_estimate < threshold
    failures, delays, held = 0, [], []
    window = int(round(window_s / dt_s))
    for thruster in range(health_true.shape[1]):
        onsets = np.flatnonzero(failed_true[1:, thruster] & ~failed_true[:-1, thruster]) + 1
        for onset in onsets:
            failures += 1
            recovered = np.flatnonzero(~failed_true[onset:, thruster])
            end = onset + (recovered[0] if recovered.size else health_true.shape[0] - onset)
            for t in range(onset, min(onset + window + 1, health_true.shape[0])):
                others_ok = np.all(flagged[t] == failed_true[t])
                if flagged[t, thruster] and others_ok:
                    delays.append((t - onset) * dt_s)
                    held.append(float(flagged[t:end, thruster].mean()))
                    break
    healthy = ~failed_true
    false_alarms = float((flagged & healthy).sum() / max(healthy.sum(), 1))
    return {
        "failures": failures,
        "identified": len(delays),
        "delays_s": delays,
        "false_alarm_rate": false_alarms,
        "held_fractions": held,
    }


def wilson_ci95(successes: int, trials: int) -> tuple[float, float]:
    """Wilson score 95 % interval (low, high) of a binomial fraction ((nan, nan) without trials)."""
    if trials <= 0:
        return (math.nan, math.nan)
    z = float(stats.norm.ppf(0.975))  # 1.959964
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return (centre - half, centre + half)


def summarise_fault_runs(runs: list[dict]) -> dict:
    """Pool :func:`fault_detection` results of several runs."""
    failures = sum(r["failures"] for r in runs)
    identified = sum(r["identified"] for r in runs)
    delays = [d for r in runs for d in r["delays_s"]]
    held = [h for r in runs for h in r.get("held_fractions", [])]
    return {
        "held_after_identification": float(np.mean(held)) if held else math.nan,
        "held_after_identification_min": float(np.min(held)) if held else math.nan,
        "failures": failures,
        "identified": identified,
        "identified_fraction": identified / failures if failures else math.nan,
        "identified_fraction_ci95": wilson_ci95(identified, failures),
        "median_delay_s": float(np.median(delays)) if delays else math.nan,
        "false_alarm_rate": float(np.mean([r["false_alarm_rate"] for r in runs])) if runs else math.nan,
    }


__all__ = [
    "normalised_tracking",
    "mean_ci95",
    "t_quantile",
    "steady_state_mask",
    "velocity_rmse",
    "command_following",
    "tracking_deficit",
    "disturbance_mae",
    "fault_detection",
    "wilson_ci95",
    "summarise_fault_runs",
]
