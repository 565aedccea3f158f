"""A robot's configuration over time (base pose and joint angles): what :mod:`apc_sim.rendering`
draws, built from a simulated episode or a recorded bag. numpy only, so a bag can be read and checked
before MuJoCo (and its OpenGL backend) is imported."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from apc_common import robot_spec as spec


@dataclass
class RobotStates:
    """A robot's configuration over time: ``time_s`` (T,) non-decreasing [s], ``base_position_m``
    (T, 3) [m, world], ``base_quat_wxyz`` (T, 4) (normalised here), ``joint_pos_rad`` (T, 12)
    [rad, JOINT_NAMES order]. ValueError for wrong shapes, non-finite values or time going back."""

    time_s: np.ndarray
    base_position_m: np.ndarray
    base_quat_wxyz: np.ndarray
    joint_pos_rad: np.ndarray

    def __post_init__(self) -> None:
        self.time_s = np.asarray(self.time_s, float).reshape(-1)
        count = self.time_s.size
        shapes = {"base_position_m": 3, "base_quat_wxyz": 4, "joint_pos_rad": spec.NUM_JOINTS}
        for name, width in shapes.items():
            value = np.asarray(getattr(self, name), float)
            if value.shape != (count, width):
                raise ValueError(f"{name} must have shape ({count}, {width}) for {count} times, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ValueError(f"{name} has non-finite values")
            setattr(self, name, value)
        if count == 0:
            raise ValueError("no states: a video needs at least one")
        if not np.all(np.isfinite(self.time_s)) or np.any(np.diff(self.time_s) < 0):
            raise ValueError("time_s must be finite and non-decreasing")
        norms = np.linalg.norm(self.base_quat_wxyz, axis=1, keepdims=True)
        if np.any(norms < 1e-9):
            raise ValueError("base_quat_wxyz has a zero quaternion")
        self.base_quat_wxyz = self.base_quat_wxyz / norms

    @classmethod
    def from_qpos(cls, time_s: np.ndarray, qpos: np.ndarray) -> RobotStates:
        """From the simulator's configurations (T, 19): base position, quaternion, then the 12 joints."""
        qpos = np.asarray(qpos, float)
        return cls(time_s, qpos[:, :3], qpos[:, 3:7], qpos[:, 7 : 7 + spec.NUM_JOINTS])

    @property
    def duration_s(self) -> float:
        """Time from the first state to the last [s]."""
        return float(self.time_s[-1] - self.time_s[0])

    def index_at(self, times_s) -> np.ndarray:
        """The state shown at each of ``times_s`` [s, on the states' clock]: the last one at or before
        it (the first state for a time before it)."""
        index = np.searchsorted(self.time_s, np.asarray(times_s, float) + 1e-9, side="right") - 1
        return np.clip(index, 0, self.time_s.size - 1)

    def frame_times_s(self, fps: float) -> np.ndarray:
        """The times of a video's frames at ``fps``: from the first state every 1 / fps to the last."""
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        count = int(np.floor(self.duration_s * fps + 1e-6)) + 1
        return self.time_s[0] + np.arange(count) / fps

    def since(self, start_time_s: float) -> RobotStates:
        """The states from ``start_time_s`` [s] on; ValueError when there are none."""
        keep = self.time_s >= start_time_s - 1e-9
        if not keep.any():
            raise ValueError(f"no states at or after {start_time_s:.2f} s (they end at {self.time_s[-1]:.2f} s)")
        return RobotStates(
            self.time_s[keep], self.base_position_m[keep], self.base_quat_wxyz[keep], self.joint_pos_rad[keep]
        )
