"""The robot's states of a simulated episode or of a recorded run, for videos and snapshots.

:func:`episode_states` steps one seeded evaluation episode in the batched env, the controller as
deployed (:class:`~apc_controller.controller_step.ControllerStep`, student in the loop), and keeps the
true configuration of every tick; :func:`states_from_bag` rebuilds it from a recorded bag: the base
pose from ``sim/ground_truth``, the joints from ``joint_states``. :mod:`apc_sim.rendering` draws
either (``render_video``, ``snapshot_strip``). Reading a bag imports neither MuJoCo nor torch, so a
bag is checked before an OpenGL backend is chosen.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from apc_common import names
from apc_common import robot_spec as spec
from apc_controller.bags import header_stamp_s, read_bag
from apc_sim.robot_states import RobotStates


class BagWithoutBasePose(ValueError):
    """A bag whose ``sim/ground_truth`` carries no base pose (or that has no ground truth at all)."""


def states_from_bag(bag: Path, namespace: str = "/") -> RobotStates:
    """The robot's states in a recorded bag, one per ``sim/ground_truth`` message (sim time [s]): its
    base pose, and the joint angles of the last ``joint_states`` stamped at or before it (ground
    truth before the first ``joint_states`` is skipped; joints are reordered by name).
    ``namespace``: the stack's, whose topics the bag holds. BagWithoutBasePose when the ground truth
    is missing or has no base pose fields; ValueError when no joint states match."""
    truth_topic = names.qualify(names.GROUND_TRUTH, namespace)
    joints_topic = names.qualify(names.JOINT_STATES, namespace)
    poses, joints = [], []
    for topic, _, msg in read_bag(bag, [truth_topic, joints_topic]):
        if topic == truth_topic:
            if not hasattr(msg, "base_position_m"):
                raise BagWithoutBasePose(
                    f"bag {bag}: {truth_topic} has no base pose (its SimGroundTruth has no base_position_m); "
                    "record the run again with this sim_node"
                )
            p, q = msg.base_position_m, msg.base_orientation
            poses.append((header_stamp_s(msg), p.x, p.y, p.z, q.w, q.x, q.y, q.z))
        else:
            order = [list(msg.name).index(name) for name in spec.JOINT_NAMES]
            joints.append((header_stamp_s(msg), *(msg.position[i] for i in order)))
    if not poses:
        raise BagWithoutBasePose(f"bag {bag} has no {truth_topic} messages: the base pose comes from them")
    if not joints:
        raise ValueError(f"bag {bag} has no {joints_topic} messages: the joint angles come from them")
    poses = np.array(sorted(poses))
    joints = np.array(sorted(joints))
    index = np.searchsorted(joints[:, 0], poses[:, 0] + 1e-9, side="right") - 1
    matched = index >= 0
    if not matched.any():
        raise ValueError(f"bag {bag}: every {truth_topic} message is older than the first {joints_topic}")
    poses, index = poses[matched], index[matched]
    return RobotStates(poses[:, 0], poses[:, 1:4], poses[:, 4:8], joints[index, 1:])


def episode_states(
    policy, duration_s: float = 20.0, seed: int = 0, disturbance_n: float = 0.0, nthread: int = 1
) -> RobotStates:
    """One seeded episode of the evaluation protocol (random commands, random disturbances of level
    ``disturbance_n`` [N], noise and thruster lag on, no random faults) of ``duration_s`` [s], run by
    ``policy`` (a bundle, or anything ControllerStep steps): the true configuration at the start and
    after every 50 Hz step, up to the step the robot overturns (the episode ends there)."""
    # Imported here: they bring MuJoCo, whose OpenGL backend a caller may still be choosing.
    from apc_controller.controller_step import ControllerStep
    from apc_controller.evaluation.evaluate import policy_step
    from apc_sim.batched_env import BatchedAmphibiousEnv
    from apc_sim.env_config import EnvConfig

    cfg = dataclasses.replace(
        EnvConfig(),
        disturbance_max_n=float(disturbance_n),
        fault_probability=0.0,
        episode_length_s=duration_s + 1.0,  # no truncation within the episode
    )
    env = BatchedAmphibiousEnv(1, cfg, seed=seed, nthread=nthread)
    controller = ControllerStep(policy, 1)
    steps = int(round(duration_s / spec.POLICY_DT_S))
    qpos = [env.qpos[0].copy()]
    obs = env.obs
    try:
        for _ in range(steps):
            out = policy_step(controller, obs, env)
            obs, _, terminated, truncated, _ = env.step(out.action)
            if terminated[0] or truncated[0]:
                break  # the env has reset itself: its state is the next episode's
            qpos.append(env.qpos[0].copy())
    finally:
        env.close()
    return RobotStates.from_qpos(np.arange(len(qpos)) * spec.POLICY_DT_S, np.array(qpos))
