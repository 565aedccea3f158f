"""Builds the MJCF of the amphibious B1-class quadruped from robot_spec (the one source of numbers).

Run ``python -m apc_sim.model_builder > robot.xml`` to see the generated model.
The model is medium-agnostic: water (density, viscosity, buoyancy, current) is switched on or off at
run time by :mod:`apc_sim.water`, so land and water use the same model.
"""

from __future__ import annotations

import mujoco
import numpy as np

from apc_common import robot_spec as spec
from apc_sim.shore import ShoreConfig, floor_mjcf

#: Indices into ``model.actuator`` / ``data.ctrl``: 12 joint PD actuators, 4 thrusters, 1 buoyancy.
JOINT_ACTUATOR_SLICE = slice(0, spec.NUM_JOINTS)
THRUSTER_ACTUATOR_SLICE = slice(spec.NUM_JOINTS, spec.NUM_JOINTS + spec.NUM_THRUSTERS)
BUOYANCY_ACTUATOR_INDEX = spec.NUM_JOINTS + spec.NUM_THRUSTERS
#: Sensor layout (sensordata): 12 joint actuator torques [N m]. (No accelerometer: it forces MuJoCo's
#: post-constraint pass, ~20 % of the step; the IMU's acceleration is differenced from velocities.)
SENSOR_JOINT_TORQUE_SLICE = slice(0, spec.NUM_JOINTS)
#: Then 4 foot touch sensors (LEG_NAMES order): the normal force of the ground on each foot [N].
SENSOR_FOOT_TOUCH_SLICE = slice(spec.NUM_JOINTS, spec.NUM_JOINTS + len(spec.LEG_NAMES))
#: Then 8 touch sensors on the legs above the feet, thigh then calf of each leg in LEG_NAMES order [N]:
#: a knee or a shin on the ground (the land gait penalises it, apc_sim.locomotion).
SENSOR_LEG_TOUCH_SLICE = slice(SENSOR_FOOT_TOUCH_SLICE.stop, SENSOR_FOOT_TOUCH_SLICE.stop + 2 * len(spec.LEG_NAMES))
#: The touch sensors' volume around the geoms they watch: its radius beyond theirs [m].
FOOT_TOUCH_MARGIN_M = 0.01
#: The calf's sensor stops this far above the foot's centre, so that the foot's own contacts (at its
#: bottom) never count as the shin's [m].
_CALF_TOUCH_CLEARANCE_M = 0.06

_LEG_SIGNS = {"FL": (1, 1), "FR": (1, -1), "RL": (-1, 1), "RR": (-1, -1)}


def _site_quat(leg: str) -> np.ndarray:
    """Thruster site orientation in the thigh frame of ``leg``: the outward cant about z, then the
    leg's signed downward pitch minus the nominal thigh angle about y, so that at the nominal pose the
    axis is R_y(pitch) (cos cant, +-sin cant, 0) in the trunk frame; it then turns with the hip joints."""
    k = spec.LEG_NAMES.index(leg)
    side = _LEG_SIGNS[leg][1]
    pitch_down = spec.THRUSTER_PITCH_SIGNS[k] * spec.THRUSTER_PITCH_DOWN_RAD
    pitch, cant, quat = np.zeros(4), np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(pitch, np.array([0.0, 1.0, 0.0]), pitch_down - spec.NOMINAL_JOINT_POS_RAD[3 * k + 1])
    mujoco.mju_axisAngle2Quat(cant, np.array([0.0, 0.0, 1.0]), side * spec.THRUSTER_CANT_OUTWARD_RAD)
    mujoco.mju_mulQuat(quat, pitch, cant)
    return quat


def _fmt(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _leg_xml(leg: str) -> str:
    sx, sy = _LEG_SIGNS[leg]
    hip_pos = (sx * spec.HIP_OFFSET_M[0], sy * spec.HIP_OFFSET_M[1], 0.0)
    site_quat = _site_quat(leg)  # the thrust axis is the site's x
    site_pos = (0.0, sy * spec.THRUSTER_MOUNT_OUTBOARD_M, -spec.THRUSTER_MOUNT_ALONG_THIGH_M)
    axis = np.zeros(3)  # the thrust axis in the thigh frame, for the thruster's capsule
    mujoco.mju_rotVecQuat(axis, np.array([1.0, 0.0, 0.0]), site_quat)
    thr_from = np.array(site_pos) - 0.05 * axis
    thr_to = np.array(site_pos) + 0.05 * axis
    lo, hi = spec.JOINT_LOWER_RAD, spec.JOINT_UPPER_RAD
    i = spec.LEG_NAMES.index(leg) * 3
    return f"""
      <body name="{leg}_hip" pos="{_fmt(hip_pos)}">
        <joint name="{leg}_hip_joint" axis="1 0 0" range="{lo[i]:.6g} {hi[i]:.6g}"/>
        <geom type="cylinder" size="{spec.HIP_RADIUS_M} {spec.HIP_LENGTH_M / 2}" quat="0.707107 0 0.707107 0"
              mass="{spec.HIP_MASS_KG}"/>
        <body name="{leg}_thigh" pos="0 {sy * spec.THIGH_OFFSET_Y_M:.6g} 0">
          <joint name="{leg}_thigh_joint" axis="0 1 0" range="{lo[i + 1]:.6g} {hi[i + 1]:.6g}"/>
          <geom type="capsule" fromto="0 0 0 0 0 {-spec.THIGH_LENGTH_M}" size="{spec.THIGH_RADIUS_M}"
                mass="{spec.THIGH_MASS_KG}"/>
          <site name="{leg}_thigh_touch" type="capsule" fromto="0 0 0 0 0 {-spec.THIGH_LENGTH_M}"
                size="{spec.THIGH_RADIUS_M + FOOT_TOUCH_MARGIN_M}" group="4"/>
          <geom name="{leg}_thruster_body" type="capsule" fromto="{_fmt(thr_from)} {_fmt(thr_to)}" size="0.045"
                mass="{spec.THRUSTER_MASS_KG}"/>
          <site name="{leg}_thruster_site" pos="{_fmt(site_pos)}" quat="{_fmt(site_quat)}" size="0.02"/>
          <body name="{leg}_calf" pos="0 0 {-spec.THIGH_LENGTH_M}">
            <joint name="{leg}_calf_joint" axis="0 1 0" range="{lo[i + 2]:.6g} {hi[i + 2]:.6g}"/>
            <geom type="capsule" fromto="0 0 0 0 0 {-spec.CALF_LENGTH_M}" size="{spec.CALF_RADIUS_M}"
                  mass="{spec.CALF_MASS_KG}"/>
            <site name="{leg}_calf_touch" type="capsule"
                  fromto="0 0 0 0 0 {-(spec.CALF_LENGTH_M - _CALF_TOUCH_CLEARANCE_M)}"
                  size="{spec.CALF_RADIUS_M + FOOT_TOUCH_MARGIN_M}" group="4"/>
            <geom name="{leg}_foot" type="sphere" pos="0 0 {-spec.CALF_LENGTH_M}" size="{spec.FOOT_RADIUS_M}"
                  mass="{spec.FOOT_MASS_KG}" friction="0.8 0.02 0.01"/>
            <site name="{leg}_foot_touch" pos="0 0 {-spec.CALF_LENGTH_M}"
                  size="{spec.FOOT_RADIUS_M + FOOT_TOUCH_MARGIN_M}" group="4"/>
          </body>
        </body>
      </body>"""


_POOL_FLOOR = '<geom name="floor" type="plane" size="50 50 0.1" contype="0" conaffinity="1"/>'


def build_mjcf(spawn_height_m: float = 2.0, shore: ShoreConfig | None = None) -> str:
    """Return the robot-in-a-pool MJCF as a string (medium set later by :func:`apc_sim.water.apply_medium`);
    with ``shore``, the shore world's ground (:func:`apc_sim.shore.floor_mjcf`) replaces the pool floor."""
    floor = _POOL_FLOOR if shore is None else floor_mjcf(shore)
    spawn_x_m = 0.0 if shore is None else shore.spawn_x_m
    legs = "".join(_leg_xml(leg) for leg in spec.LEG_NAMES)
    joint_actuators = "\n".join(
        f'    <position name="{name}" joint="{name}" kp="{spec.JOINT_KP_NM_PER_RAD}" '
        f'kv="{spec.JOINT_KD_NMS_PER_RAD}" forcerange="{-spec.JOINT_TORQUE_LIMIT_NM[k]} '
        f'{spec.JOINT_TORQUE_LIMIT_NM[k]}" ctrlrange="{spec.JOINT_LOWER_RAD[k]:.6g} {spec.JOINT_UPPER_RAD[k]:.6g}"/>'
        for k, name in enumerate(spec.JOINT_NAMES)
    )
    # Thrust along the thruster site's x axis; the control is the force actually produced [N].
    thrusters = "\n".join(
        f'    <general name="{name}" site="{leg}_thruster_site" gear="1 0 0 0 0 0" '
        f'ctrlrange="{spec.THRUST_MIN_N} {spec.THRUST_MAX_N}"/>'
        for leg, name in zip(spec.LEG_NAMES, spec.THRUSTER_NAMES)
    )
    torque_sensors = "\n".join(f'    <actuatorfrc name="{n}_torque" actuator="{n}"/>' for n in spec.JOINT_NAMES)
    foot_sensors = "\n".join(f'    <touch name="{leg}_foot_touch" site="{leg}_foot_touch"/>' for leg in spec.LEG_NAMES)
    leg_sensors = "\n".join(
        f'    <touch name="{leg}_{part}_touch" site="{leg}_{part}_touch"/>'
        for leg in spec.LEG_NAMES
        for part in ("thigh", "calf")
    )
    sx, sy, sz = (s / 2 for s in spec.TRUNK_SIZE_M)
    return f"""<mujoco model="apc_b1_amphibious">
  <compiler angle="radian" autolimits="true"/>
  <!-- Euler: about 3x faster than implicitfast with the fluid model and stable in water (measured). -->
  <option timestep="{spec.PHYSICS_DT_S}" integrator="Euler"/>
  <default>
    <joint damping="{spec.JOINT_DAMPING_NMS_PER_RAD}" armature="{spec.JOINT_ARMATURE_KGM2}"/>
    <!-- robot geoms collide with the floor only (no self-collision) -->
    <geom contype="1" conaffinity="0" friction="0.8 0.02 0.01"/>
  </default>
  <worldbody>
    {floor}
    <site name="world_origin" pos="0 0 0" size="0.01"/>
    <body name="{spec.TRUNK_BODY}" pos="{spawn_x_m:.12g} 0 {spawn_height_m}">
      <freejoint name="root"/>
      <geom name="trunk_box" type="box" size="{sx} {sy} {sz}" mass="{spec.TRUNK_MASS_KG}"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <site name="cob" pos="0 0 0.05" size="0.01"/>{legs}
    </body>
  </worldbody>
  <actuator>
{joint_actuators}
{thrusters}
    <!-- buoyancy: a world-vertical force at the centre of buoyancy, control = force [N] -->
    <general name="buoyancy" site="cob" refsite="world_origin" gear="0 0 1 0 0 0" ctrllimited="false"/>
  </actuator>
  <sensor>
{torque_sensors}
{foot_sensors}
{leg_sensors}
  </sensor>
</mujoco>
"""


def build_model(spawn_height_m: float = 2.0, shore: ShoreConfig | None = None) -> mujoco.MjModel:
    """Compile the robot model (joint angles are absolute: 0 = straight leg, as on Unitree robots), in the
    pool or, with ``shore``, in the shore world."""
    return mujoco.MjModel.from_xml_string(build_mjcf(spawn_height_m, shore))


def nominal_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The free-floating nominal configuration (trunk at its spawn pose, joints nominal)."""
    qpos = model.qpos0.copy()
    qpos[7 : 7 + spec.NUM_JOINTS] = spec.NOMINAL_JOINT_POS_RAD
    return qpos


if __name__ == "__main__":
    print(build_mjcf())
