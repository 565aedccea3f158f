"""Path following and station keeping in closed loop: the guidance law drives a policy bundle.

The outer loop of :mod:`apc_controller.guidance` turns each robot's pose into a velocity command every
policy step (50 Hz); the bundle runs as deployed (:class:`~apc_controller.controller_step.ControllerStep`,
student in the loop) in the batched env, with observation noise and thruster lag on, no random
disturbances and no faults. The command goes to the env with ``set_commands`` and the push with
``set_disturbance``, as :func:`~apc_controller.evaluation.evaluate.evaluate_command_response` does.

Runs, each over ``episodes`` seeded episodes, all in one batch (the robot starts at rest at the
origin with a random heading; every path starts at its initial pose, so it starts on the path):

- ``line``: the straight line along the initial heading at ``speed_mps``;
- ``circle``: the circle of ``radius_m`` through the start, counter-clockwise (centre to the left);
- ``line_push`` / ``circle_push``: the same with a horizontal ``push_n`` force held for ``push_s``
  from ``push_start_s``, perpendicular to the path at the robot's closest point at the onset, to the
  path's left in even episodes and to its right in odd ones;
- ``station``: hold the initial pose (position, heading, depth) for ``station_s``.

Measures (horizontal distances; cross-track error e as defined in :mod:`apc_controller.guidance.paths`):
steady RMS of e from ``settle_s`` to the end (runs without push) or over the same window less the push
and the ``recovery_s`` after it (push runs); the largest |e| from the push onset on; |e| ``recovery_s``
after the push ends and whether it is within ``recovery_bar_m``; the height error RMS; for station
keeping the largest distance from the target over ``station_s`` (and from ``settle_s`` on) and the
largest yaw error.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from apc_common import observation
from apc_common import robot_spec as spec
from apc_controller.controller_step import ControllerStep
from apc_controller.evaluation import metrics
from apc_controller.evaluation.evaluate import policy_step
from apc_controller.guidance import (
    Circle,
    Line,
    LosConfig,
    LosState,
    StationKeepingConfig,
    StationKeepingState,
    los_command,
    station_keeping_command,
)
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig

RUNS: tuple[str, ...] = ("line", "circle", "line_push", "circle_push", "station")


@dataclasses.dataclass(frozen=True)
class PathFollowingProtocol:
    """The closed-loop protocol (times [s], distances [m], speed [m/s], force [N])."""

    episodes: int = 4
    seed: int = 5000
    speed_mps: float = 0.3
    radius_m: float = 3.0
    line_length_m: float = 100.0  # far enough not to be reached in ``duration_s``
    duration_s: float = 30.0
    settle_s: float = 5.0
    push_n: float = 50.0
    push_start_s: float = 10.0
    push_s: float = 5.0
    recovery_s: float = 5.0
    recovery_bar_m: float = 0.3
    station_s: float = 20.0


def _paths(protocol: PathFollowingProtocol, position: np.ndarray, yaw: float, run: str):
    """The path of ``run`` for a robot starting at ``position`` (3,) with heading ``yaw``."""
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    if run.startswith("line"):
        return Line(position, position + protocol.line_length_m * heading)
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    centre = position + protocol.radius_m * left
    return Circle(centre, protocol.radius_m, 1, math.atan2(-left[1], -left[0]))


def evaluate_path_following(
    policy,
    protocol: PathFollowingProtocol = PathFollowingProtocol(),
    los_config: LosConfig = LosConfig(),
    station_config: StationKeepingConfig = StationKeepingConfig(),
    nthread: int | None = None,
    keep_traces: bool = False,
) -> dict:
    """Run :data:`RUNS` with ``policy`` (a bundle, or anything :class:`ControllerStep` steps); returns
    per run the per-episode measures and their means (see the module docstring), and with
    ``keep_traces`` the time series (positions, cross-track errors, commands) for plots."""
    p = protocol
    n_runs, episodes = len(RUNS), int(p.episodes)
    count = n_runs * episodes
    steps = int(round(p.duration_s / spec.POLICY_DT_S))
    cfg = dataclasses.replace(
        EnvConfig(),
        disturbance_max_n=0.0,
        fault_probability=0.0,
        command_resample_s=1000.0,
        episode_length_s=p.duration_s + 1.0,
    )
    env = BatchedAmphibiousEnv(count, cfg, seed=p.seed, nthread=nthread)
    controller = ControllerStep(policy, count)
    run_of = [RUNS[i // episodes] for i in range(count)]
    position0 = env.readings.position_m.copy()
    yaw0 = observation.yaw(env.readings.quat_wxyz)
    paths = [None if run == "station" else _paths(p, position0[i], float(yaw0[i]), run) for i, run in enumerate(run_of)]
    los_states = [LosState() for _ in range(count)]
    sk_states = [StationKeepingState() for _ in range(count)]
    push_on = int(round(p.push_start_s / spec.POLICY_DT_S))
    push_off = int(round((p.push_start_s + p.push_s) / spec.POLICY_DT_S))
    cross = np.zeros((steps, count))  # e, or the distance to the target for station keeping
    height_error = np.zeros((steps, count))
    yaw_error = np.zeros((steps, count))
    positions = np.zeros((steps, count, 3))
    qpos = np.zeros((steps, count, env.qpos.shape[1])) if keep_traces else None  # for rendering
    commands = np.zeros((steps, count, 4))
    alive = np.ones(count, dtype=bool)
    try:
        for t in range(steps):
            readings = env.readings
            yaw = observation.yaw(readings.quat_wxyz)
            for i in range(count):
                position = readings.position_m[i]
                if paths[i] is None:
                    out = station_keeping_command(position0[i], yaw0[i], position, yaw[i], station_config, sk_states[i])
                    sk_states[i] = out.state
                    cross[t, i] = out.distance_m
                    height_error[t, i] = position0[i, 2] - position[2]
                    yaw_error[t, i] = math.remainder(float(yaw0[i] - yaw[i]), 2.0 * math.pi)
                else:
                    out = los_command(paths[i], position, yaw[i], p.speed_mps, los_config, los_states[i])
                    los_states[i] = out.state
                    cross[t, i] = out.point.cross_track_m
                    height_error[t, i] = out.point.closest_m[2] - position[2]
                commands[t, i] = out.command
            if t in (push_on, push_off):
                force = env.disturbance_force_world_n.copy()
                for i, run in enumerate(run_of):
                    if run.endswith("push"):
                        force[i] = 0.0
                        if t == push_on:
                            tangent = paths[i].project(readings.position_m[i], los_states[i].segment).tangent_rad
                            sign = 1.0 if (i % episodes) % 2 == 0 else -1.0
                            force[i, :2] = sign * p.push_n * np.array([-math.sin(tangent), math.cos(tangent)])
                env.set_disturbance(force)
            positions[t] = readings.position_m
            if qpos is not None:
                qpos[t] = env.qpos
            env.set_commands(commands[t])
            result = policy_step(controller, env.obs, env)
            _, _, terminated, _, _ = env.step(result.action)
            alive &= ~terminated
    finally:
        env.close()
    return _summarise(p, run_of, cross, height_error, yaw_error, alive, positions, commands, yaw0, qpos)


def _mean(values: list[float]) -> dict:
    array = np.asarray(values, float)
    array = array[np.isfinite(array)]
    if not array.size:
        return {"mean": float("nan"), "ci95": float("nan"), "max": float("nan")}
    mean, ci = metrics.mean_ci95(array) if array.size > 1 else (float(array[0]), 0.0)
    return {"mean": mean, "ci95": ci, "max": float(array.max())}


def _summarise(p, run_of, cross, height_error, yaw_error, alive, positions, commands, yaw0, qpos) -> dict:
    dt = spec.POLICY_DT_S
    time = np.arange(cross.shape[0]) * dt
    settle = time >= p.settle_s
    push_end = p.push_start_s + p.push_s
    after_push = time >= p.push_start_s
    outside_push = settle & ((time < p.push_start_s) | (time >= push_end + p.recovery_s))
    check = min(int(round((push_end + p.recovery_s) / dt)), len(time) - 1)
    station = time < p.station_s
    results: dict = {"protocol": dataclasses.asdict(p), "runs": {}}
    for run in RUNS:
        ids = [i for i, r in enumerate(run_of) if r == run]
        rows = []
        for i in ids:
            e = np.abs(cross[:, i])
            row = {"episode": ids.index(i), "terminated": bool(not alive[i])}
            if run == "station":
                row["max_distance_m"] = float(e[station].max())
                row["max_distance_after_settle_m"] = float(e[station & settle].max())
                row["final_distance_m"] = float(e[station][-1])
                row["max_yaw_error_rad"] = float(np.abs(yaw_error[station, i]).max())
                row["max_height_error_m"] = float(np.abs(height_error[station, i]).max())
            else:
                window = outside_push if run.endswith("push") else settle
                row["steady_rms_m"] = float(np.sqrt(np.mean(cross[window, i] ** 2)))
                row["max_distance_m"] = float(e[after_push if run.endswith("push") else settle].max())
                row["height_rms_m"] = float(np.sqrt(np.mean(height_error[settle, i] ** 2)))
                if run.endswith("push"):
                    row["push_sign"] = 1 if ids.index(i) % 2 == 0 else -1
                    row["distance_after_recovery_m"] = float(e[check])
                    row["recovered"] = bool(e[check] <= p.recovery_bar_m)
                    back = np.flatnonzero((time >= push_end) & (e <= p.recovery_bar_m))
                    row["back_within_bar_s"] = float(time[back[0]] - push_end) if back.size else float("nan")
            rows.append(row)
        summary = {
            key: _mean([row[key] for row in rows if not row["terminated"]])
            for key in rows[0]
            if key not in ("episode", "terminated", "recovered", "push_sign")
        }
        if run.endswith("push"):
            summary["recovered"] = sum(row["recovered"] for row in rows if not row["terminated"])
        summary["terminated"] = sum(row["terminated"] for row in rows)
        summary["episodes"] = len(rows)
        results["runs"][run] = {"episodes": rows, "summary": summary}
        if qpos is not None:
            results["runs"][run]["traces"] = {
                "time_s": time,
                "position_m": positions[:, ids],
                "cross_track_m": cross[:, ids],
                "command": commands[:, ids],
                "initial_yaw_rad": yaw0[ids],
                "qpos": qpos[:, ids],  # the true configurations (base pose, joints), for rendering
            }
    return results
