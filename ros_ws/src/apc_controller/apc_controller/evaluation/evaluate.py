"""Seeded evaluation of a policy bundle in the batched env, as deployed (student in the loop).

Protocol: ``episodes`` parallel episodes of 20 s, random commands (Table I, resampled every 10 s),
random disturbances of the given level F (each axis uniform in [-F, F], new every 4 s, acting at a
random trunk point), observation noise and thruster lag on, deterministic actions, random faults off
(fault detection has its own run: one thruster fails per episode at a random time).
A terminated episode scores 0 tracking for its remaining steps.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from apc_common import observation
from apc_common import robot_spec as spec
from apc_controller.amphibious import AmphibiousPolicy, AmphibiousStep
from apc_controller.controller_step import ControllerStep, StepResult
from apc_controller.evaluation import metrics
from apc_controller.learning.bundle import PolicyBundle, PolicyOutput
from apc_controller.learning.config import TrainConfig
from apc_controller.learning.runners import load_frozen_actor
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig, PlantVariation


def _difference_ci95(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Mean of a - b and its 95 % half-width (Welch: Student's t with the Welch-Satterthwaite degrees of
    freedom)."""
    diff = float(np.mean(a) - np.mean(b))
    va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)
    if va + vb == 0:
        return diff, 0.0
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    return diff, metrics.t_quantile(0.975, dof) * float(np.sqrt(va + vb))


class TeacherPolicy:
    """A stage-1 checkpoint with its teacher encoder reading the TRUE privileged vector (disturbance
    force and thruster health): what the policy reaches before any student exists, so stage-1 runs can
    be compared without a stage 2. Not deployable (no robot knows p); no predictor, so no estimates.
    A PPO checkpoint (latent 0) runs on the observation alone."""

    predictor = None

    def __init__(self, cfg: TrainConfig, checkpoint: Path) -> None:
        self.actor = load_frozen_actor(cfg, Path(checkpoint))

    def controller(self, num_envs: int = 1) -> "TeacherController":
        """A controller running the frozen actor (``num_envs`` is unused: the teacher keeps no state)."""
        return TeacherController(self.actor)


class TeacherController:
    """Step interface of :class:`~apc_controller.learning.bundle.BundleController`, plus the privileged
    vector (``policy_step`` passes it when ``needs_privileged``)."""

    needs_privileged = True

    def __init__(self, actor) -> None:
        self.actor = actor

    @torch.no_grad()
    def step(self, obs: np.ndarray, privileged: np.ndarray) -> PolicyOutput:
        """Deterministic actions (N, 16) from observations (N, 57) and the true privileged vector (N, 7)."""
        td = TensorDict(
            {
                "policy": torch.as_tensor(np.asarray(obs, np.float32)),
                "privileged": torch.as_tensor(np.asarray(privileged, np.float32)),
            },
            batch_size=[len(obs)],
        )
        return PolicyOutput(self.actor(td).numpy().astype(np.float64), None, None, None)

    def reset(self, env_mask: np.ndarray | None = None) -> None:
        """Nothing to forget: the teacher reads the true privileged vector, it keeps no history."""


def make_step(policy, num_envs: int) -> ControllerStep | AmphibiousStep:
    """The control step of ``policy`` for ``num_envs`` robots (an amphibious pair gets its switch)."""
    if isinstance(policy, AmphibiousPolicy):
        return AmphibiousStep(policy, num_envs)
    return ControllerStep(policy, num_envs)


def policy_step(controller: ControllerStep | AmphibiousStep, obs: np.ndarray, env: BatchedAmphibiousEnv) -> StepResult:
    """One controller step on the env's observation (built by the same builder with the same previous
    action); a teacher (``needs_privileged``) also gets the env's true privileged vector, the amphibious
    controller the joint torques of the same readings first."""
    if isinstance(controller, AmphibiousStep):
        readings = env.readings
        controller.update_medium(
            readings.joint_pos_rad,
            readings.joint_torque_nm,
            readings.quat_wxyz,
            readings.thrust_feedback_n,
            readings.linear_accel_mps2,
        )
        return controller.act(obs)
    if getattr(controller.stepper, "needs_privileged", False):
        return controller.act(obs, env.privileged)
    return controller.act(obs)


def rollout(
    bundle: PolicyBundle | TeacherPolicy,
    cfg: EnvConfig,
    episodes: int,
    seed: int,
    nthread: int | None = None,
    fault_schedule: list[tuple[int, int]] | None = None,
) -> dict[str, np.ndarray]:
    """Run one episode per env; returns time-major records. ``fault_schedule[e] = (step, thruster)``."""
    env = BatchedAmphibiousEnv(episodes, cfg, seed=seed, nthread=nthread)
    controller = make_step(bundle, episodes)
    steps = cfg.episode_length_steps
    rec = {
        name: np.zeros((steps, episodes) + shape)
        for name, shape in {
            "lin_vel": (3,),
            "commands": (4,),
            "disturbance_world": (3,),
            "disturbance_body": (3,),
            "force_estimate": (3,),
            "health_estimate": (spec.NUM_THRUSTERS,),
            "health_true": (spec.NUM_THRUSTERS,),
            "thrust_feedback": (spec.NUM_THRUSTERS,),
            "r_vel": (),
            "r_ang": (),
            "r_total": (),
            "alive": (),
        }.items()
    }
    alive = np.ones(episodes, dtype=bool)
    obs = env.obs
    try:
        for t in range(steps):
            if fault_schedule is not None:
                for env_id, (fault_step, thruster) in enumerate(fault_schedule):
                    if t == fault_step:
                        env.thrusters.set_health(env_id, thruster, 0.0)
            out = policy_step(controller, obs, env)
            rec["commands"][t] = env.commands
            rec["disturbance_world"][t] = env.disturbance_force_world_n
            rec["disturbance_body"][t] = env.disturbance_force_body_n
            rec["health_true"][t] = env.thrusters.health
            if out.disturbance_force_body_n is not None:
                rec["force_estimate"][t] = out.disturbance_force_body_n
                rec["health_estimate"][t] = out.thruster_health
            obs, _, terminated, truncated, info = env.step(out.action)
            terms = info["reward_terms"]
            rec["lin_vel"][t] = info["base_lin_vel_mps"]
            rec["thrust_feedback"][t] = env.thrusters.feedback_n
            for name in ("r_vel", "r_ang", "r_total"):
                rec[name][t] = terms[name]
            rec["alive"][t] = alive
            alive &= ~terminated
    finally:
        env.close()
    return rec


def evaluate_tracking(
    bundle: PolicyBundle | TeacherPolicy,
    disturbance_n: float,
    episodes: int = 50,
    seed: int = 0,
    nthread: int | None = None,
    disturbance_application: str = "random_point",
    plant_variation: PlantVariation | None = None,
) -> dict:
    """Tracking metrics at one disturbance level; per-episode values for confidence intervals.
    ``disturbance_application`` "centre" (no torque) is a diagnostic; the protocol's is the default.
    ``plant_variation``: the simulated robot differs from the nominal one (the robustness table); the
    commands and disturbances of a seed are the same whatever the plant, so runs pair by episode."""
    cfg = dataclasses.replace(
        EnvConfig(),
        disturbance_max_n=disturbance_n,
        fault_probability=0.0,
        disturbance_application=disturbance_application,
        plant_variation=plant_variation,
    )
    rec = rollout(bundle, cfg, episodes, seed, nthread)
    alive = rec["alive"].astype(bool)
    tracking = metrics.normalised_tracking(rec["r_vel"], rec["r_ang"]) * alive
    steady = metrics.steady_state_mask(rec["commands"], rec["disturbance_world"], spec.POLICY_DT_S) & alive
    after_force_change = (
        metrics.steady_state_mask(np.zeros_like(rec["commands"]), rec["disturbance_world"], spec.POLICY_DT_S) & alive
    )
    per_episode_tracking = tracking.mean(0)
    per_episode_rmse = np.array(
        [metrics.velocity_rmse(rec["lin_vel"][:, e], rec["commands"][:, e, :3], steady[:, e]) for e in range(episodes)]
    )
    result = {
        "disturbance_n": disturbance_n,
        "episodes": episodes,
        "seed": seed,
        "disturbance_application": disturbance_application,
        "terminated_episodes": int((~alive[-1]).sum()),
        "tracking": metrics.mean_ci95(per_episode_tracking),
        "total_reward_per_step": metrics.mean_ci95((rec["r_total"] * alive).mean(0)),
        "velocity_rmse_steady_mps": metrics.mean_ci95(per_episode_rmse[np.isfinite(per_episode_rmse)]),
        "steady_per_axis": metrics.command_following(rec["lin_vel"], rec["commands"][..., :3], steady),
        "tracking_deficit": metrics.tracking_deficit(rec["lin_vel"], rec["commands"], rec["r_ang"], alive),
        "per_episode_tracking": per_episode_tracking.tolist(),
        "per_episode_rmse": per_episode_rmse.tolist(),
    }
    if bundle.predictor is not None:
        result["disturbance_mae_n"] = metrics.disturbance_mae(rec["force_estimate"], rec["disturbance_body"], alive)
        result["disturbance_mae_settled_n"] = metrics.disturbance_mae(
            rec["force_estimate"], rec["disturbance_body"], after_force_change
        )
    return result


FAULT_WINDOW_STEPS = int(round(1.0 / spec.POLICY_DT_S))  # the 1 s identification window
THRUST_BANDS_N = ((0.0, 20.0), (20.0, 35.0), (35.0, None))  # None: no upper bound


def evaluate_faults(
    bundle: PolicyBundle, episodes: int = 50, seed: int = 100, disturbance_n: float = 50.0, nthread: int | None = None
) -> dict:
    """One thruster fails per episode at a random time in [5, 15] s: the tracking with the fault, and for a
    policy with a predictor the detection within 1 s."""
    rng = np.random.default_rng(seed)
    schedule = [(int(rng.integers(250, 750)), int(rng.integers(0, spec.NUM_THRUSTERS))) for _ in range(episodes)]
    cfg = dataclasses.replace(EnvConfig(), disturbance_max_n=disturbance_n, fault_probability=0.0)
    rec = rollout(bundle, cfg, episodes, seed, nthread, fault_schedule=schedule)
    alive = rec["alive"].astype(bool)
    tracking_with_fault = metrics.mean_ci95((metrics.normalised_tracking(rec["r_vel"], rec["r_ang"]) * alive).mean(0))
    if bundle.predictor is None:
        return {"tracking_with_fault": tracking_with_fault}
    runs = []
    for e in range(episodes):
        keep = alive[:, e]
        runs.append(
            metrics.fault_detection(rec["health_estimate"][keep, e], rec["health_true"][keep, e], spec.POLICY_DT_S)
        )
    summary = metrics.summarise_fault_runs(runs)
    # A failure shows only through the force that goes missing: split by how hard the failed thruster
    # was working (its ESC feedback = the healthy-rotor thrust, mean |.| over the 1 s after the onset).
    working_n = np.array(
        [
            np.abs(rec["thrust_feedback"][step : step + FAULT_WINDOW_STEPS, e, thruster]).mean()
            for e, (step, thruster) in enumerate(schedule)
        ]
    )
    failures = np.array([r["failures"] for r in runs])
    identified = np.array([r["identified"] for r in runs])
    summary["by_failed_thruster_thrust"] = []
    for low, high in THRUST_BANDS_N:
        band = (working_n >= low) & (working_n < (np.inf if high is None else high))
        summary["by_failed_thruster_thrust"].append(
            {"thrust_n": [low, high], "failures": int(failures[band].sum()), "identified": int(identified[band].sum())}
        )
    summary["tracking_with_fault"] = tracking_with_fault
    return summary


SCENARIO_VX_MPS = 0.5  # tests/ros/test_behaviour.py's forward command, and its bars below
SCENARIO_VX_TOLERANCE_MPS = 0.1
SCENARIO_PUSH_N = 50.0
SCENARIO_PUSH_ERROR_BAR_N = 10.0


# The held-push scenario along each axis: (body axis made horizontal, 0 = x, 1 = y; or 2 = world z, sign).
# "push" is tests/ros/test_behaviour.py's (+y); the others show whether an estimator is good along one axis only.
PUSH_DIRECTIONS = {
    "push": (1, 1.0),
    "push_-y": (1, -1.0),
    "push_+x": (0, 1.0),
    "push_-x": (0, -1.0),
    "push_+z": (2, 1.0),
    "push_-z": (2, -1.0),
}


def push_force_world_n(
    env: BatchedAmphibiousEnv, axis: int, sign: float, force_n: float = SCENARIO_PUSH_N
) -> np.ndarray:
    """``force_n`` along the robot's horizontal body x / y (axis 0 / 1) or world z (2), per env."""
    if axis == 2:
        return np.tile([0.0, 0.0, sign * force_n], (env.num_envs, 1))
    direction = observation.quat_wxyz_to_rotmat(env.state[:, env._qpos][:, 3:7])[:, :, axis].copy()
    direction[:, 2] = 0.0
    return sign * force_n * direction / np.linalg.norm(direction, axis=1, keepdims=True)


def evaluate_command_response(
    bundle: PolicyBundle | TeacherPolicy,
    commands: np.ndarray,
    episodes: int = 8,
    seed: int = 3000,
    duration_s: float = 10.0,
    settle_s: float = 5.0,
    push_world_n: tuple[float, float, float] | None = None,
    nthread: int | None = None,
    push_body: tuple[int, float] | None = None,
) -> list[dict]:
    """The steady response to held commands: what the aggregate tracking score hides (a dead zone, a
    drift when told to hold still, an axis ignored). Each row of ``commands`` (vx, vy, vz, yaw rate;
    body frame) is held from the reset for ``duration_s`` in ``episodes`` seeded episodes (noise and
    thruster lag on, no disturbance, no faults); the body velocity and yaw rate are averaged from
    ``settle_s`` on. Per command: the mean response (vx, vy, vz [m/s], yaw rate [rad/s]), its error
    from the command, and the mean speed of the linear error [m/s] with its 95 % CI half-width over
    episodes. Terminated episodes are left out of the means (``terminated`` counts them).
    ``push_world_n``: a world-frame force [N] held at the trunk centre from the reset (a steady current:
    does the policy hold its velocity against it?); None = no force. ``push_body`` (axis, sign): instead,
    SCENARIO_PUSH_N held from the reset along each robot's initial horizontal body x / y (axis 0 / 1)
    or world z (2), as :data:`PUSH_DIRECTIONS`."""
    commands = np.atleast_2d(np.asarray(commands, dtype=float))
    if commands.shape[1] != 4 or not np.all(np.isfinite(commands)):
        raise ValueError(f"commands must be finite rows of (vx, vy, vz, yaw rate), got shape {commands.shape}")
    cfg = dataclasses.replace(
        EnvConfig(),
        disturbance_max_n=0.0,
        fault_probability=0.0,
        command_resample_s=1000.0,
        episode_length_s=duration_s + 1.0,
    )
    count = len(commands) * episodes
    held = np.repeat(commands, episodes, axis=0)
    env = BatchedAmphibiousEnv(count, cfg, seed=seed, nthread=nthread)
    controller = ControllerStep(bundle, count)
    env.set_commands(held)
    if push_world_n is not None:
        env.set_disturbance(np.tile(np.asarray(push_world_n, float), (count, 1)))
    if push_body is not None:
        env.set_disturbance(push_force_world_n(env, *push_body))
    obs, alive = env.obs, np.ones(count, dtype=bool)
    response, samples = np.zeros((count, 4)), 0
    try:
        for t in range(int(round(duration_s / spec.POLICY_DT_S))):
            out = policy_step(controller, obs, env)
            obs, _, terminated, _, info = env.step(out.action)
            alive &= ~terminated
            if t * spec.POLICY_DT_S >= settle_s:
                response[:, :3] += info["base_lin_vel_mps"]
                response[:, 3] += info["base_ang_vel_radps"][:, 2]
                samples += 1
    finally:
        env.close()
    response /= max(samples, 1)
    rows = []
    for i, command in enumerate(commands):
        episode = slice(i * episodes, (i + 1) * episodes)
        ok = alive[episode]
        mean = response[episode][ok].mean(axis=0) if ok.any() else np.full(4, np.nan)
        speed_error = np.linalg.norm(response[episode][ok, :3] - command[:3], axis=1)
        linear_error = metrics.mean_ci95(speed_error) if ok.any() else (float("nan"), float("nan"))
        rows.append(
            {
                "command": command.tolist(),
                "response": mean.tolist(),
                "error": (mean - command).tolist(),
                "linear_error_mps": linear_error[0],
                "linear_error_ci95_mps": linear_error[1],
                "terminated": int((~ok).sum()),
                "episodes": episodes,
            }
        )
    return rows


def evaluate_body_push(policy, axis: int, sign: float, episodes: int = 8, seed: int = 3000) -> dict:
    """Told to hold still against SCENARIO_PUSH_N held along body x / y (axis 0 / 1, made horizontal)
    or world z (2): the drift, the speed of the mean body velocity over 5-10 s [m/s] (mean and 95 %
    half-width over ``episodes``), and the terminated episodes."""
    row = evaluate_command_response(policy, np.zeros((1, 4)), episodes=episodes, seed=seed, push_body=(axis, sign))[0]
    return {
        "drift_mps": row["linear_error_mps"],
        "drift_ci95_mps": row["linear_error_ci95_mps"],
        "response": row["response"],
        "terminated": row["terminated"],
        "episodes": episodes,
    }


def evaluate_push_rejection(policy, episodes: int = 8, seed: int = 3000) -> dict:
    """:func:`evaluate_body_push` along every direction of :data:`PUSH_DIRECTIONS` (named as there)."""
    return {
        name: evaluate_body_push(policy, axis, sign, episodes, seed) for name, (axis, sign) in PUSH_DIRECTIONS.items()
    }


def evaluate_scenarios(bundle: PolicyBundle, episodes: int = 32, seed: int = 2000, nthread: int | None = None) -> dict:
    """The scripted ROS behaviour tests (tests/ros/test_behaviour.py) replayed over many seeded
    episodes in the batched env (noise and thruster lag on, no random disturbances or faults), so a
    bundle's chance of passing those single runs is measured rather than sampled once:

    - forward: vx 0.5 m/s commanded from the reset; mean body vx over 3.0-3.5 s;
    - push: same, plus from 2 s a held 50 N world-frame force along the robot's horizontal body y at
      the trunk centre (``/sim/set_disturbance``); estimate error |estimate - truth| over 1.9-2.1 s after;
      push_-y, push_+x, push_-x, push_+z, push_-z: the same push along the other axes (``PUSH_DIRECTIONS``);
    - restart: same command; at 3 s the controller stops (1 s of zero thrust and nominal joints, as
      the simulator's watchdog gives), then a fresh controller (empty history); vx over 3.0-3.5 s after.
    Per scenario: mean ± 95 % half-width, the worst episode, and the fraction within the tests' bar.
    """
    cfg = dataclasses.replace(EnvConfig(), disturbance_max_n=0.0, fault_probability=0.0, command_resample_s=1000.0)
    steps = {"forward": 200, **{name: 250 for name in PUSH_DIRECTIONS}, "restart": 400}
    result = {}
    for name, length in steps.items():
        push = PUSH_DIRECTIONS.get(name)
        if push is not None and bundle.predictor is None:
            continue
        env = BatchedAmphibiousEnv(episodes, cfg, seed=seed, nthread=nthread)
        controller = ControllerStep(bundle, episodes)
        env.set_commands(np.tile([SCENARIO_VX_MPS, 0.0, 0.0, 0.0], (episodes, 1)))
        obs, samples = env.obs, []
        try:
            for t in range(length):
                if push is not None and t == 100:
                    env.set_disturbance(push_force_world_n(env, *push))
                if name == "restart" and 150 <= t < 200:  # controller gone: the watchdog's output
                    obs, *_ = env.step_commands(spec.NOMINAL_JOINT_POS_RAD, np.zeros(spec.NUM_THRUSTERS))
                    if t == 199:
                        controller.reset()
                    continue
                out = policy_step(controller, obs, env)
                obs, _, _, _, info = env.step(out.action)
                if push is not None and 195 <= t < 205:
                    samples.append(np.linalg.norm(out.disturbance_force_body_n - env.disturbance_force_body_n, axis=1))
                elif push is None and length - 50 <= t < length - 25:  # 3.0-3.5 s after the (re)start
                    samples.append(info["base_lin_vel_mps"][:, 0].copy())
        finally:
            env.close()
        per_episode = np.mean(samples, axis=0)
        if push is not None:
            within, worst = per_episode < SCENARIO_PUSH_ERROR_BAR_N, float(per_episode.max())
        else:
            within = np.abs(per_episode - SCENARIO_VX_MPS) < SCENARIO_VX_TOLERANCE_MPS
            worst = float(per_episode[np.argmax(np.abs(per_episode - SCENARIO_VX_MPS))])
        result[name] = {
            "mean": metrics.mean_ci95(per_episode),
            "worst": worst,
            "within_bar": float(within.mean()),
            "episodes": episodes,
        }
    return result


def _paired(apc: dict, ppo: dict) -> bool:
    """Whether two tracking results ran the same seeded episodes (same commands and disturbances)."""
    return (
        apc.get("seed") is not None
        and apc.get("seed") == ppo.get("seed")
        and apc.get("disturbance_n") == ppo.get("disturbance_n")
        and apc.get("disturbance_application", "random_point") == ppo.get("disturbance_application", "random_point")
        and len(apc["per_episode_tracking"]) == len(ppo["per_episode_tracking"])
    )


def compare(apc: dict, ppo: dict) -> dict:
    """APC minus PPO on tracking (higher better) and steady RMSE (lower better), with 95 % half-widths.

    When both ran the same seeded episodes (evaluate_tracking with one seed and level) the difference
    is paired, episode by episode (mean_ci95 of the per-episode differences; an RMSE pair counts where
    both are finite): the episodes share commands and disturbances, so most of the between-episode
    spread cancels. Otherwise Welch's two-sample interval. ``method`` says which."""
    a_track, p_track = np.array(apc["per_episode_tracking"]), np.array(ppo["per_episode_tracking"])
    a_rmse, p_rmse = np.array(apc["per_episode_rmse"]), np.array(ppo["per_episode_rmse"])
    if _paired(apc, ppo):
        both = np.isfinite(a_rmse) & np.isfinite(p_rmse)
        d_track = metrics.mean_ci95(a_track - p_track)
        d_rmse = metrics.mean_ci95(a_rmse[both] - p_rmse[both])
        method = "paired"
    else:
        d_track = _difference_ci95(a_track, p_track)
        d_rmse = _difference_ci95(a_rmse[np.isfinite(a_rmse)], p_rmse[np.isfinite(p_rmse)])
        method = "welch"
    return {
        "tracking_diff": d_track,
        "rmse_diff": d_rmse,
        "method": method,
        "apc_better_tracking": d_track[0] > d_track[1],
        "apc_better_rmse": -d_rmse[0] > d_rmse[1],
    }
