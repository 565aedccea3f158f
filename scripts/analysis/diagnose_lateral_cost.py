#!/usr/bin/env python3
"""Does eq. (10) pay for following a lateral command? Open-loop sideways swimming against ignoring it.

  python scripts/analysis/diagnose_lateral_cost.py            (about 5 s)

The trained policies ignore the vy command (policies/EVALUATION.md). This script asks
whether sideways swimming would earn more reward than ignoring the command. For every leg pose of a
grid (each hip and thigh offset by +-0.25, 0.5 or 0.75 rad from nominal), it solves by least squares
for the four thrusts that give a pure sideways force (no other force or moment about the centre of
mass) plus those that cancel the pose's static buoyancy moment (moving the legs moves the centre of
mass, not the buoyancy site), keeps the cheapest poses, and holds each of them open loop at several
sideways forces in the batched env (no noise, disturbance or faults; steady state 3-6 s). Each is
scored with the paper's per-step reward (apc_sim.reward) for a command (0, vy, 0, 0), at the shipped
thrust weight and 10x and 100x lighter ones, against the zero action (nominal pose, no thrust,
vy 0): "ignoring the command". The grid is small and the manoeuvres are open loop (a policy could
balance better and find cheaper poses), so its best is a lower bound on what following can earn.

What it gives: docs/findings.md (lateral tracking).
"""

from __future__ import annotations

import argparse
import itertools

import mujoco
import numpy as np

from apc_common import robot_spec as spec
from apc_common.observation import roll_pitch
from apc_sim import model_builder, reward, water
from apc_sim.batched_env import BatchedAmphibiousEnv
from apc_sim.env_config import EnvConfig
from apc_sim.water import WaterConfig
from apc_sim.world_processes import Scenario

POSE_MAGNITUDES_RAD = (0.25, 0.5, 0.75)  # |thigh offset| and |abduction| from nominal, each leg
LATERAL_FORCES_N = (2.0, 4.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0)  # net sideways thrust asked of a pose
COMMANDS_VY_MPS = (0.1, 0.2, 0.3, 0.4, 0.5)  # Table I's vy range is [-0.5, 0.5]
THRUST_WEIGHTS = (reward.THRUST_PENALTY, reward.THRUST_PENALTY / 10, reward.THRUST_PENALTY / 100)
RANKING_FORCE_N = 12.0
MOMENT_ARM_M = 0.3  # residual moments count as forces at this lever when ranking poses


def thrust_wrench(
    model: mujoco.MjModel, data: mujoco.MjData, buoyancy_n: float, joint_pos_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Trunk level at the origin (trunk frame = world frame), joints at ``joint_pos_rad``:
    (6, 4) force [N] and moment about the whole robot's centre of mass [N m] per 1 N of each thruster,
    and the static moment of buoyancy there (the legs move the centre of mass, not the buoyancy site)."""
    data.qpos[:] = model_builder.nominal_qpos(model)
    data.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    data.qpos[7 : 7 + spec.NUM_JOINTS] = joint_pos_rad
    mujoco.mj_forward(model, data)
    com = data.subtree_com[model.body(spec.TRUNK_BODY).id]
    columns = []
    for name in spec.THRUSTER_NAMES:
        site = model.site(name + "_site").id
        axis = data.site_xmat[site].reshape(3, 3)[:, 0]
        columns.append(np.concatenate([axis, np.cross(data.site_xpos[site] - com, axis)]))
    buoyancy_moment = np.cross(data.site_xpos[model.site("cob").id] - com, (0.0, 0.0, buoyancy_n))
    return np.array(columns).T, buoyancy_moment


def lateral_poses(count: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """The ``count`` leg poses (thigh and hip offsets of +-magnitude per leg) whose least-squares thrusts
    give a pure sideways force (+y) for the least thrust, holding included: (joint targets, thrusts per 1 N, thrusts
    that cancel the pose's static buoyancy moment, residual per 1 N)."""
    model = model_builder.build_model()
    buoyancy_n = water.apply_medium(model, WaterConfig(), model_builder.nominal_qpos(model))
    data = mujoco.MjData(model)
    weights = np.array([1.0, 1.0, 1.0, 1 / MOMENT_ARM_M, 1 / MOMENT_ARM_M, 1 / MOMENT_ARM_M])
    sideways = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]) * weights
    found = []
    for thigh_mag, hip_mag in itertools.product(POSE_MAGNITUDES_RAD, POSE_MAGNITUDES_RAD):
        for thigh_signs in itertools.product((-1, 1), repeat=4):
            for hip_signs in itertools.product((-1, 1), repeat=4):
                joints = spec.NOMINAL_JOINT_POS_RAD.copy()
                joints[0::3] += hip_mag * np.array(hip_signs)
                joints[1::3] += thigh_mag * np.array(thigh_signs)
                joints = np.clip(joints, spec.JOINT_LOWER_RAD, spec.JOINT_UPPER_RAD)
                wrench, buoyancy_moment = thrust_wrench(model, data, buoyancy_n, joints)
                wrench = wrench * weights[:, None]
                per_newton, *_ = np.linalg.lstsq(wrench, sideways, rcond=None)
                hold = np.concatenate([np.zeros(3), -buoyancy_moment]) * weights
                hold_thrusts, *_ = np.linalg.lstsq(wrench, hold, rcond=None)
                residual = float(np.linalg.norm(wrench @ per_newton - sideways))
                found.append((joints, per_newton, hold_thrusts, residual))
    pure = [p for p in found if p[3] < 0.05] or sorted(found, key=lambda p: p[3])[:count]
    # ranked by the thrust^2 of a 12 N sideways push (about 0.3 m/s) including holding the pose level
    return sorted(pure, key=lambda p: float(np.sum((p[2] + RANKING_FORCE_N * p[1]) ** 2)))[:count]


def manoeuvre_commands(poses) -> tuple[np.ndarray, np.ndarray, list[tuple[int, float]]]:
    """Joint targets (M, 12) and thrusts (M, 4) of the zero action (first) and of every pose at every
    lateral force (0 = only holding the pose) whose thrusts fit the limits, with (pose, force) labels."""
    targets, thrusts, labels = [spec.NOMINAL_JOINT_POS_RAD], [np.zeros(spec.NUM_THRUSTERS)], [(-1, 0.0)]
    for index, (joints, per_newton, hold_thrusts, _) in enumerate(poses):
        for force in (0.0,) + LATERAL_FORCES_N:
            command = hold_thrusts + force * per_newton
            if np.all(command <= spec.THRUST_MAX_N) and np.all(command >= spec.THRUST_MIN_N):
                targets.append(joints)
                thrusts.append(command)
                labels.append((index, force))
    return np.array(targets), np.array(thrusts), labels


def steady_samples(
    joint_targets_rad: np.ndarray, thrusts_n: np.ndarray, seconds: float, settle_s: float, threads: int
) -> dict[str, np.ndarray]:
    """Hold each (joint targets, thrusts) row for ``seconds``; readings after ``settle_s`` (M, T, ...)."""
    cfg = EnvConfig(termination_angle_rad=3.0, disturbance_max_n=0.0, fault_probability=0.0)
    cfg.noise.enabled = False
    cfg.initial_joint_noise_rad = 0.0
    cfg.initial_velocity_noise_mps = 0.0
    env = BatchedAmphibiousEnv(len(thrusts_n), cfg, seed=0, nthread=threads, scenario=Scenario())
    env.reset()
    env.state[:, env._qpos][:, 3:7] = (1.0, 0.0, 0.0, 0.0)
    keep: dict[str, list[np.ndarray]] = {k: [] for k in ("lin", "ang", "torque", "thrust", "tilt")}
    for step in range(int(round(seconds / spec.POLICY_DT_S))):
        env.step_commands(joint_targets_rad, thrusts_n)
        if step * spec.POLICY_DT_S < settle_s:
            continue
        true = env.true_readings()
        roll, pitch = roll_pitch(true.quat_wxyz)
        keep["lin"].append(true.base_lin_vel_mps)
        keep["ang"].append(true.base_ang_vel_radps)
        keep["torque"].append(true.joint_torque_nm)
        keep["thrust"].append(env.thrusters.feedback_n.copy())
        keep["tilt"].append(np.maximum(np.abs(roll), np.abs(pitch)))
    env.close()
    return {k: np.stack(v, axis=1) for k, v in keep.items()}


def mean_reward(samples: dict[str, np.ndarray], command_vy: float, thrust_weight: float) -> np.ndarray:
    """Mean eq. (10) reward per step of each manoeuvre under the command (0, vy, 0, 0); (M,)."""
    commands = np.zeros(samples["lin"].shape[:2] + (4,))
    commands[..., 1] = command_vy
    terms = reward.reward_terms(
        samples["lin"],
        samples["ang"],
        commands,
        samples["torque"],
        samples["thrust"],
        np.zeros(samples["torque"].shape),
        thrust_penalty=thrust_weight,
    )
    return terms["r_total"].mean(axis=1)


def main() -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--poses", type=int, default=6, help="purest sideways poses to simulate")
    parser.add_argument("--seconds", type=float, default=6.0)
    parser.add_argument("--settle", type=float, default=3.0, help="seconds before the steady window")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()

    poses = lateral_poses(args.poses)
    print("Purest sideways poses (least-squares thrusts for 1 N along +y, no net force or moment otherwise):")
    print("| pose | hip offsets [rad] FL FR RL RR | thigh offsets [rad] | thrust per N of sideways force | residual |")
    print("|---|---|---|---|---|")
    for index, (joints, per_newton, _, residual) in enumerate(poses):
        offsets = joints - spec.NOMINAL_JOINT_POS_RAD
        print(
            f"| {index} | {np.array2string(offsets[0::3], precision=2)} | "
            f"{np.array2string(offsets[1::3], precision=2)} | {np.array2string(per_newton, precision=2)} | "
            f"{residual:.3f} |"
        )
    targets, thrusts, labels = manoeuvre_commands(poses)
    samples = steady_samples(targets, thrusts, args.seconds, args.settle, args.threads)
    vel = samples["lin"].mean(axis=1)
    yaw_rate = samples["ang"][..., 2].mean(axis=1)
    tilt = samples["tilt"].max(axis=1)

    print(f"\nSteady state ({args.settle:g}-{args.seconds:g} s), no noise, no disturbance:")
    print(
        "| pose | sideways thrust [N] | sum of thrust^2 [N^2] | vy [m/s] | vx [m/s] | vz [m/s] | yaw rate [rad/s] | "
        "max tilt [rad] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for i, (pose, force) in enumerate(labels):
        name = "zero action" if pose < 0 else str(pose)
        print(
            f"| {name} | {force:.0f} | {np.sum(thrusts[i] ** 2):.0f} | {vel[i, 1]:+.3f} | {vel[i, 0]:+.3f} | "
            f"{vel[i, 2]:+.3f} | {yaw_rate[i]:+.3f} | {tilt[i]:.2f} |"
        )

    print(
        "\nMean reward per step (eq. 10) under the command (0, vy, 0, 0): zero action against the best "
        "manoeuvre above (open loop, so it may tilt beyond the 0.4 rad that ends a training episode)"
    )
    print(
        "| thrust weight [1/N^2] | command vy [m/s] | zero action | best manoeuvre | gain of following | "
        "its vy [m/s] | its sideways thrust [N] | its thrust penalty | its torque penalty | its max tilt [rad] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    torque_penalty = reward.TORQUE_PENALTY * (samples["torque"] ** 2).sum(-1).mean(-1)
    for weight in THRUST_WEIGHTS:
        thrust_penalty = weight * (samples["thrust"] ** 2).sum(-1).mean(-1)
        for command_vy in COMMANDS_VY_MPS:
            rewards = mean_reward(samples, command_vy, weight)
            best = 1 + int(np.argmax(rewards[1:]))
            print(
                f"| {weight:.0e} | {command_vy:.1f} | {rewards[0]:.3f} | {rewards[best]:.3f} | "
                f"{rewards[best] - rewards[0]:+.3f} | {vel[best, 1]:+.3f} | {labels[best][1]:.0f} | "
                f"{thrust_penalty[best]:.3f} | {torque_penalty[best]:.3f} | {tilt[best]:.2f} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
