"""The attainable-force envelope: the largest steady body force the robot can hold, per direction.

For a direction d in the trunk frame (trunk level), maximise s such that the four thrusts and the
hip/thigh angles produce the wrench (s d, 0): force s d and zero net moment about the centre of mass,
the buoyancy moment of the moved legs included (buoyancy = weight: neutral trim). Thrusts within
THRUST_MIN_N..THRUST_MAX_N (a failed thruster gives none), hip and thigh angles within their range,
calves at the allocation controller's rest angle. The wrench model is
:mod:`apc_common.thrust_geometry`; every optimum is checked against MuJoCo's kinematics of the
simulator's own model (:func:`mujoco_wrench`), and the residual is reported.

Solved with scipy's SLSQP from several starting poses per direction (the problem is not convex).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.optimize import minimize

from apc_common import robot_spec as spec
from apc_common import thrust_geometry as geometry
from apc_sim import model_builder
from apc_sim.water import WaterConfig, apply_medium

HIP, THIGH, CALF = geometry.HIP_INDEX, geometry.THIGH_INDEX, geometry.CALF_INDEX
UP = np.array([0.0, 0.0, 1.0])


def cube_directions() -> np.ndarray:
    """The 26 unit directions to a cube's faces, edges and corners (rows)."""
    rows = [d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)]
    rows.sort(key=lambda d: (sum(map(abs, d)), d))
    directions = np.array(rows, float)
    return directions / np.linalg.norm(directions, axis=1, keepdims=True)


@dataclass
class EnvelopePoint:
    """The best holding found for one direction and one thruster-health case."""

    direction: np.ndarray  # (3,) unit, trunk frame
    health: np.ndarray  # (4,)
    force_n: float  # the largest force held along the direction
    joint_pos_rad: np.ndarray  # (12,) the pose that holds it
    thrusts_n: np.ndarray  # (4,)
    model_residual: float  # |wrench - (s d, 0)| of the numpy model at the optimum [N, N m]
    mujoco_residual: float  # the same wrench computed with MuJoCo's kinematics


def _pose(angles: np.ndarray, calf_rad: np.ndarray) -> np.ndarray:
    pose = np.empty(spec.NUM_JOINTS)
    pose[HIP], pose[THIGH], pose[CALF] = angles[:4], angles[4:8], calf_rad
    return pose


def model_wrench(joint_pos_rad: np.ndarray, thrusts_n: np.ndarray, health: np.ndarray) -> np.ndarray:
    """(6,) body wrench of the numpy model, trunk level, neutral buoyancy."""
    frames = geometry.leg_frames(joint_pos_rad)
    return geometry.thrust_wrench_matrix(frames) @ (thrusts_n * health) + geometry.hydrostatic_wrench(frames, UP)


class MujocoWrench:
    """The same wrench from MuJoCo's kinematics of the simulator's model (trunk at the origin, level)."""

    def __init__(self) -> None:
        self.model = model_builder.build_model()
        qpos = model_builder.nominal_qpos(self.model)
        self.buoyancy_n = apply_medium(self.model, WaterConfig(), qpos)
        self.data = mujoco.MjData(self.model)
        self.trunk = self.model.body(spec.TRUNK_BODY).id
        self.sites = [self.model.site(f"{leg}_thruster_site").id for leg in spec.LEG_NAMES]
        self.cob = self.model.site("cob").id

    def __call__(self, joint_pos_rad: np.ndarray, thrusts_n: np.ndarray, health: np.ndarray) -> np.ndarray:
        """(6,) force [N] and moment about the centre of mass [N m], trunk frame = world frame."""
        m, d = self.model, self.data
        d.qpos[:] = model_builder.nominal_qpos(m)
        d.qpos[:3], d.qpos[3:7], d.qpos[7:] = 0.0, (1.0, 0.0, 0.0, 0.0), joint_pos_rad
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        com = d.subtree_com[self.trunk]
        force, moment = np.zeros(3), np.zeros(3)
        for site, thrust in zip(self.sites, np.asarray(thrusts_n) * np.asarray(health)):
            axis = d.site_xmat[site].reshape(3, 3)[:, 0]
            force += thrust * axis
            moment += np.cross(d.site_xpos[site] - com, thrust * axis)
        weight = m.body_subtreemass[self.trunk] * -m.opt.gravity[2]
        force += (self.buoyancy_n - weight) * UP
        moment += np.cross(d.site_xpos[self.cob] - com, self.buoyancy_n * UP)
        return np.concatenate([force, moment])


def _solve(direction, health, start, calf_rad, bounds):
    def wrench_error(z):
        pose = _pose(z[:8], calf_rad)
        return model_wrench(pose, z[8:12], health) - np.concatenate([z[12] * direction, np.zeros(3)])

    def error_jacobian(z):
        pose = _pose(z[:8], calf_rad)
        frames = geometry.leg_frames(pose)
        jac = np.zeros((6, 13))
        jac[:, :8] = geometry.wrench_jacobian(frames, z[8:12] * health, UP)
        jac[:, 8:12] = geometry.thrust_wrench_matrix(frames) * health
        jac[:3, 12] = -direction
        return jac

    result = minimize(
        lambda z: -z[12],
        start,
        jac=lambda z: np.eye(13)[12] * -1.0,
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "eq", "fun": wrench_error, "jac": error_jacobian}],
        options={"maxiter": 300, "ftol": 1e-9},
    )
    return result.x, float(np.abs(wrench_error(result.x)).max())


def attainable_force(
    direction: np.ndarray,
    health: np.ndarray,
    starts: int = 6,
    seed: int = 0,
    calf_rad: np.ndarray | None = None,
    tolerance: float = 1e-4,
    warm_starts: list[np.ndarray] | None = None,
) -> EnvelopePoint:
    """The largest force held along ``direction`` (trunk frame) with thruster ``health`` (4,).
    ``warm_starts``: further starting points (8 angles, 4 thrusts, force), e.g. the healthy optimum."""
    direction = np.asarray(direction, float) / np.linalg.norm(direction)
    health = np.asarray(health, float)
    calf = spec.NOMINAL_JOINT_POS_RAD[CALF] if calf_rad is None else np.asarray(calf_rad, float)
    thrust_bounds = [(spec.THRUST_MIN_N, spec.THRUST_MAX_N) if h > 0 else (0.0, 0.0) for h in health]
    bounds = (
        list(zip(spec.JOINT_LOWER_RAD[HIP], spec.JOINT_UPPER_RAD[HIP]))
        + list(zip(spec.JOINT_LOWER_RAD[THIGH], spec.JOINT_UPPER_RAD[THIGH]))
        + thrust_bounds
        + [(0.0, 500.0)]
    )
    rng = np.random.default_rng(seed)
    nominal = np.concatenate([spec.NOMINAL_JOINT_POS_RAD[HIP], spec.NOMINAL_JOINT_POS_RAD[THIGH]])
    candidates = [] if warm_starts is None else [np.asarray(z, float).copy() for z in warm_starts]
    for k in range(starts):
        # small random thrusts: at zero thrust (and the nominal pose) the constraint Jacobian is singular
        angles = nominal + (0 if k == 0 else rng.uniform(-1.0, 1.0, 8))
        candidates.append(np.concatenate([angles, rng.uniform(-5.0, 5.0, 4), [0.0]]))
    best = None
    for start in candidates:
        start[8:12] = np.clip(start[8:12], *np.array(thrust_bounds).T)
        z, residual = _solve(direction, health, start, calf, bounds)
        if residual <= tolerance and (best is None or z[12] > best[0][12]):
            best = (z, residual)
    if best is None:  # nothing feasible found: zero force at the best-balanced start
        z, residual = np.concatenate([nominal, np.zeros(4), [0.0]]), float("nan")
    else:
        z, residual = best
    pose = _pose(z[:8], calf)
    return EnvelopePoint(direction, health, float(z[12]), pose, z[8:12].copy(), residual, float("nan"))


def _decision_vector(point: EnvelopePoint) -> np.ndarray:
    """(8 angles, 4 thrusts, force) of an optimum, to start another case from."""
    return np.concatenate([point.joint_pos_rad[HIP], point.joint_pos_rad[THIGH], point.thrusts_n, [point.force_n]])


def single_fault_cases() -> list[tuple[str, np.ndarray]]:
    """(name, health): healthy and each single thruster failed."""
    cases = [("healthy", np.ones(spec.NUM_THRUSTERS))]
    for k, name in enumerate(spec.THRUSTER_NAMES):
        health = np.ones(spec.NUM_THRUSTERS)
        health[k] = 0.0
        cases.append((f"{name.removesuffix('_thruster')} failed", health))
    return cases


def envelope(directions: np.ndarray | None = None, starts: int = 6, seed: int = 0) -> dict[str, list[EnvelopePoint]]:
    """The envelope over ``directions`` (default :func:`cube_directions`) for every single-fault case,
    each optimum re-evaluated with MuJoCo's kinematics."""
    directions = cube_directions() if directions is None else np.asarray(directions, float)
    check = MujocoWrench()
    table: dict[str, list[EnvelopePoint]] = {}
    for name, health in single_fault_cases():
        points = []
        for i, direction in enumerate(directions):
            healthy = table.get("healthy")
            warm = None if healthy is None else [_decision_vector(healthy[i])]
            point = attainable_force(direction, health, starts=starts, seed=seed + i, warm_starts=warm)
            target = np.concatenate([point.force_n * point.direction, np.zeros(3)])
            point.mujoco_residual = float(np.abs(check(point.joint_pos_rad, point.thrusts_n, health) - target).max())
            points.append(point)
        table[name] = points
    return table
