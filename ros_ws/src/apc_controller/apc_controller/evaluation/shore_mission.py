"""The shore mission in the batched env (ROS-free): the amphibious controller walks from the dry land
down the slope into the water, swims out, turns and swims back, under the schedule of a mission file
(``scripts/missions/shore.json``, the file ``scripts/run_mission.py`` drives over ROS).

The world is ``sim_node``'s shore world (:func:`apc_sim.simulator.make_sim_env_config`: Table I's
sensor noise, no random pushes or faults, facing the water); the mission's velocity commands and
world-frame pushes are applied at their times, and while the mission sets a heading the yaw rate
comes from the heading hold on the IMU's orientation. Each robot is one seeded episode of the same
schedule.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apc_common import robot_spec as spec
from apc_common.observation import roll_pitch, yaw
from apc_controller.amphibious import AmphibiousPolicy
from apc_controller.evaluation.evaluate import make_step, policy_step
from apc_controller.evaluation.metrics import wilson_ci95
from apc_controller.guidance import heading_hold_yaw_rate
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig
from apc_sim.simulator import make_sim_env_config

#: The roll / pitch bound [rad] of the bar "no tipping over at the transition" (the termination bound).
TIP_BOUND_RAD = 0.4
#: Steps whose true submerged fraction lies in this band are "the transition" of the estimate's error.
TRANSITION_BAND = (0.05, 0.95)
#: A push's drift counts from this long after it starts [s].
PUSH_SETTLE_S = 2.0


@dataclass(frozen=True)
class ShoreMission:
    """The schedule of a shore mission (times from the mission start [s])."""

    description: str
    duration_s: float
    commands: tuple  # ((t_s, (vx, vy, vz [m/s], yaw rate [rad/s])), ...)
    headings: tuple  # ((t_s, world heading [rad] or None), ...): while one is set, it gives the yaw rate
    disturbances: tuple  # ((t_s, (fx, fy, fz) [N], world frame), ...)
    spawn_x_m: float  # the trunk's start on the land [m, world x]
    goal_past_waterline_m: float  # the goal: this far past the waterline along +x [m]
    goal_within_s: float

    @classmethod
    def from_file(cls, path: str | Path) -> ShoreMission:
        """Read a mission JSON (run_mission.py's format with ``sim_parameters`` of the shore world and a
        ``goal``); ValueError naming the file when it is not one."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
            if data["sim_parameters"].get("world") != "shore":
                raise ValueError("sim_parameters.world is not 'shore'")
            return cls(
                description=str(data.get("description", path.stem)),
                duration_s=float(data["duration_s"]),
                commands=tuple((float(t), tuple(map(float, c))) for t, c in data["commands"]),
                disturbances=tuple((float(t), tuple(map(float, f))) for t, f in data.get("disturbances", [])),
                headings=tuple((float(t), None if h is None else float(h)) for t, h in data.get("headings", [])),
                spawn_x_m=float(data["sim_parameters"].get("shore_spawn_x_m", 0.0)),
                goal_past_waterline_m=float(data["goal"]["past_waterline_m"]),
                goal_within_s=float(data["goal"]["within_s"]),
            )
        except (KeyError, TypeError, ValueError, json.JSONDecodeError) as error:
            raise ValueError(f"{path}: not a shore mission ({type(error).__name__}: {error})") from None


def scheduled(events: tuple, t_s: float, default):
    """The value of the last event at or before ``t_s`` (``default`` before the first)."""
    value = default
    for time_s, event in events:
        if time_s <= t_s + 1e-9:
            value = event
    return value


def mission_command(mission: ShoreMission, t_s: float, yaw_rad: np.ndarray) -> np.ndarray:
    """The velocity commands (N, 4) at mission time ``t_s`` for robots heading ``yaw_rad`` (N,): the
    scheduled command, its yaw rate from the heading hold while a heading is set
    (:func:`apc_controller.guidance.heading_hold_yaw_rate`, run_mission.py's law too)."""
    command = np.tile(np.asarray(scheduled(mission.commands, t_s, (0.0,) * 4), float), (len(yaw_rad), 1))
    heading = scheduled(mission.headings, t_s, None)
    if heading is not None:
        command[:, 3] = heading_hold_yaw_rate(yaw_rad, heading)
    return command


def mission_env_config(mission: ShoreMission) -> EnvConfig:
    """sim_node's shore world with the trunk at the mission's start, one episode longer than the mission
    (so it never truncates and resets within it)."""
    cfg = make_sim_env_config(shore_spawn_x_m=mission.spawn_x_m)
    return dataclasses.replace(cfg, episode_length_s=mission.duration_s + 1.0)


def run_shore_mission(policy: AmphibiousPolicy, mission: ShoreMission, episodes: int = 20, seed: int = 0) -> dict:
    """Run the mission for ``episodes`` seeded robots; time-major records (steps, episodes)."""
    cfg = mission_env_config(mission)
    env = BatchedAmphibiousEnv(episodes, cfg, seed=seed)
    controller = make_step(policy, episodes)
    steps = round(mission.duration_s / spec.POLICY_DT_S)
    rec = {
        name: np.zeros((steps, episodes) + shape)
        for name, shape in {
            "position_m": (3,),
            "roll_pitch_rad": (2,),
            "fraction_true": (),
            "fraction_estimate": (),
            "swimming": (),
        }.items()
    }
    try:
        for t in range(steps):
            t_s = t * spec.POLICY_DT_S
            env.set_commands(mission_command(mission, t_s, yaw(env.readings.quat_wxyz)))
            env.set_disturbance(np.asarray(scheduled(mission.disturbances, t_s, (0.0,) * 3), float))
            out = policy_step(controller, env.obs, env)
            rec["fraction_true"][t] = env.submerged_fraction
            rec["fraction_estimate"][t] = controller.submerged_fraction
            rec["swimming"][t] = controller.swimming
            env.step(out.action)
            rec["position_m"][t] = env.qpos[:, :3]
            rec["roll_pitch_rad"][t] = np.stack(roll_pitch(env.qpos[:, 3:7]), -1)
    finally:
        env.close()
    rec["waterline_x_m"] = cfg.shore.waterline_x_m
    return rec


def summarise(rec: dict, mission: ShoreMission, window_s: float) -> dict:
    """The mission's bars from its records: goal reached in time, tip-overs, mode switches, the estimate."""
    dt = spec.POLICY_DT_S
    steps, episodes = rec["fraction_true"].shape
    x = rec["position_m"][..., 0]
    goal_x = rec["waterline_x_m"] + mission.goal_past_waterline_m
    at_goal = x >= goal_x
    reached_s = np.where(at_goal.any(0), (np.argmax(at_goal, 0) + 1) * dt, np.inf)
    reached = reached_s <= mission.goal_within_s
    tilt = np.abs(rec["roll_pitch_rad"]).max(-1)
    tipped = (tilt > TIP_BOUND_RAD).any(0)
    reached_step = np.minimum(np.where(np.isfinite(reached_s), reached_s / dt, steps), steps).astype(int)
    going_out = np.arange(steps)[:, None] < reached_step
    tipped_going_out = ((tilt > TIP_BOUND_RAD) & going_out).any(0)
    # Modes from the first full window on (the automatic start may flip once at the spawn's first tick).
    start = round(window_s / dt)
    swimming = rec["swimming"].astype(bool)
    later = swimming[start:]
    changes = np.diff(later.astype(int), axis=0)
    first_swim_s = np.where(later.any(0), (np.argmax(later, 0) + start) * dt, np.nan)
    back_to_walk = (changes < 0).any(0)
    error = np.abs(rec["fraction_estimate"] - rec["fraction_true"])
    settled = np.arange(steps)[:, None] >= start
    low, high = TRANSITION_BAND
    transition = settled & (rec["fraction_true"] > low) & (rec["fraction_true"] < high) & ~swimming
    afloat = settled & swimming
    ok_low, ok_high = wilson_ci95(int(reached.sum()), episodes)
    velocity = np.gradient(rec["position_m"], dt, axis=0)  # world frame [m/s]
    pushes = []
    for (start_s, force), (end_s, _) in zip(
        mission.disturbances, (*mission.disturbances[1:], (mission.duration_s, None))
    ):
        if np.linalg.norm(force) > 0:
            held = slice(round((start_s + PUSH_SETTLE_S) / dt), round(end_s / dt))
            along = velocity[held] @ (np.asarray(force) / np.linalg.norm(force))
            pushes.append({"start_s": start_s, "force_n": list(force), "drift_along_push_mps": float(along.mean())})
    return {
        "episodes": episodes,
        "goal_x_m": float(goal_x),
        "reached_in_time": int(reached.sum()),
        "reached_in_time_ci95": [ok_low, ok_high],
        "reached_s": [float(v) for v in reached_s],
        "tipped_over": int(tipped.sum()),
        "tipped_over_going_out": int(tipped_going_out.sum()),
        "max_tilt_rad": [float(v) for v in tilt.max(0)],
        "mode_switches": [int(v) for v in np.abs(changes).sum(0)],
        "first_swim_s": [float(v) for v in first_swim_s],
        "first_swim_x_m": [
            float(x[int(round(s / dt)), e]) if np.isfinite(s) else float("nan") for e, s in enumerate(first_swim_s)
        ],
        "walking_again": int(back_to_walk.sum()),
        "walking_at_end": int((~swimming[-1]).sum()),
        "final_x_m": [float(v) for v in x[-1]],
        "final_fraction_true": [float(v) for v in rec["fraction_true"][-1]],
        "pushes": pushes,
        "estimate_error_while_wading": {
            "steps": int(transition.sum()),
            "mean": float(error[transition].mean()) if transition.any() else float("nan"),
            "p95": float(np.percentile(error[transition], 95)) if transition.any() else float("nan"),
            "max": float(error[transition].max()) if transition.any() else float("nan"),
            "within_0_15": float((error[transition] <= 0.15).mean()) if transition.any() else float("nan"),
        },
        # swimming, the legs carry nothing and the estimate says 1 whatever part of the robot is dry
        "estimate_error_while_swimming_mean": float(error[afloat].mean()) if afloat.any() else float("nan"),
        "true_fraction_while_swimming_mean": float(rec["fraction_true"][afloat].mean())
        if afloat.any()
        else float("nan"),
    }
