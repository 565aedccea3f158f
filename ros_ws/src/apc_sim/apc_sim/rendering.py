"""Offscreen rendering of the robot to RGB frames, MP4 videos and still snapshots, ROS-free.

The robot is the simulator's own model (:func:`apc_sim.model_builder.build_mjcf`) with colours, a
checkered pool floor and a water-blue background and haze added for the eye only; a frame is drawn
from a base pose (position [m] and orientation quaternion w, x, y, z in the world/odom frame) and the
12 joint angles [rad] in ``robot_spec.JOINT_NAMES`` order, so a simulated episode and a recorded bag
render the same way. The camera is a MuJoCo free camera that follows the base at a fixed distance,
azimuth and elevation in the world (the robot turning shows as the robot turning), or looks at a
fixed point (:class:`TrackingCamera`).

The OpenGL backend is :func:`apc_sim.offscreen_gl.select_backend`'s (``MUJOCO_GL``, else EGL, else
OSMesa); without one :class:`~apc_sim.offscreen_gl.RenderingUnavailable` says what is missing.
Videos are H.264 MP4 (yuv420p, so every player reads them) written by imageio-ffmpeg's static
ffmpeg; frame sizes must be even (yuv420p halves the chroma resolution).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from apc_common import robot_spec as spec
from apc_sim import model_builder
from apc_sim.offscreen_gl import BACKEND_PACKAGES, RenderingUnavailable, select_backend
from apc_sim.robot_states import RobotStates

#: Frames per second of the videos (the simulation's 50 Hz states are subsampled to it).
DEFAULT_FPS = 25
DEFAULT_WIDTH_PX = 480
DEFAULT_HEIGHT_PX = 360
#: Water-blue of the background (top, bottom of the gradient) and of the haze, RGB in [0, 1].
WATER_TOP_RGB = (0.35, 0.62, 0.80)
WATER_BOTTOM_RGB = (0.05, 0.18, 0.32)
HAZE_RGBA = (0.16, 0.38, 0.55, 1.0)
#: The haze (MuJoCo's linear fog) starts and is complete at these distances from the camera [m].
HAZE_START_M = 3.0
HAZE_END_M = 25.0
#: Colours of the robot's parts (RGBA): the trunk, the legs, the thrusters, the feet.
TRUNK_RGBA = (0.20, 0.22, 0.26, 1.0)
LEG_RGBA = (0.78, 0.78, 0.74, 1.0)
THRUSTER_RGBA = (0.95, 0.50, 0.10, 1.0)
FOOT_RGBA = (0.12, 0.12, 0.12, 1.0)
#: Side of one floor checker square [m] (the squares make the motion visible).
FLOOR_SQUARE_M = 1.0
#: Spacing of the grid a plane is drawn as [m] (fog is computed at its vertices).
FLOOR_GRID_M = 2.0


@dataclass(frozen=True)
class TrackingCamera:
    """Where the camera looks from. Angles are MuJoCo's free camera's: ``azimuth_deg`` the direction
    the camera looks along, about world z from +x (90: looking along +y), ``elevation_deg`` below 0
    looks down. ``fixed_lookat_m`` None: the camera follows the base (its position plus
    ``lookat_offset_m``); a point [m, world]: the camera stays there (e.g. a path's centre)."""

    distance_m: float = 3.5
    azimuth_deg: float = 135.0
    elevation_deg: float = -20.0
    lookat_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fixed_lookat_m: tuple[float, float, float] | None = None


def build_render_model(width_px: int = DEFAULT_WIDTH_PX, height_px: int = DEFAULT_HEIGHT_PX) -> mujoco.MjModel:
    """The simulator's robot model (:func:`model_builder.build_mjcf`) with the look of the videos:
    part colours, a checkered floor, a water-blue sky and haze, a light from above, and an offscreen
    buffer of at least ``width_px`` x ``height_px``. Physics is never stepped on it."""
    model_spec = mujoco.MjSpec.from_string(model_builder.build_mjcf())
    model_spec.add_texture(
        name="water",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=WATER_TOP_RGB,
        rgb2=WATER_BOTTOM_RGB,
        width=256,
        height=256,
    )
    model_spec.add_texture(
        name="floor_checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=(0.55, 0.55, 0.50),
        rgb2=(0.40, 0.42, 0.40),
        width=128,
        height=128,
    )
    floor = model_spec.add_material(name="floor_checker", texrepeat=(1.0 / FLOOR_SQUARE_M, 1.0 / FLOOR_SQUARE_M))
    floor.texuniform = True
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
    for geom in model_spec.geoms:
        if geom.name == "floor":
            geom.material = "floor_checker"
            # A plane is drawn as a grid of this spacing; the physics model's 0.1 m makes a million quads
            # on a 50 m floor, most of a frame's time in software GL.
            geom.size[2] = FLOOR_GRID_M
        elif geom.name == "trunk_box":
            geom.rgba = TRUNK_RGBA
        elif geom.name.endswith("_thruster_body"):
            geom.rgba = THRUSTER_RGBA
        elif geom.name.endswith("_foot"):
            geom.rgba = FOOT_RGBA
        else:
            geom.rgba = LEG_RGBA
    # Directional (the sun through the water): a spot light would leave the floor dark away from it.
    model_spec.worldbody.add_light(
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=(0.0, 0.0, 20.0), dir=(0.3, 0.2, -1.0), diffuse=(0.6,) * 3
    )
    visual = model_spec.visual
    visual.rgba.fog = HAZE_RGBA
    visual.rgba.haze = HAZE_RGBA
    visual.quality.offsamples = 0  # no multisampling: it costs more than it shows at these sizes
    visual.quality.shadowsize = 0
    visual.global_.offwidth = max(int(width_px), visual.global_.offwidth)
    visual.global_.offheight = max(int(height_px), visual.global_.offheight)
    model = model_spec.compile()
    # MuJoCo's fog distances are in units of the model's extent (here set by the 50 m floor)
    model.vis.map.fogstart = HAZE_START_M / model.stat.extent
    model.vis.map.fogend = HAZE_END_M / model.stat.extent
    return model


def _check_frame_size(width_px: int, height_px: int) -> tuple[int, int]:
    width_px, height_px = int(width_px), int(height_px)
    if width_px < 2 or height_px < 2 or width_px % 2 or height_px % 2:
        raise ValueError(f"frame size must be even and at least 2 x 2 (H.264, yuv420p), got {width_px} x {height_px}")
    return width_px, height_px


class RobotRenderer:
    """Draws the robot at a configuration into an RGB frame (height, width, 3) uint8.

    Opens an offscreen OpenGL context of the selected backend (``backend`` None:
    :func:`~apc_sim.offscreen_gl.select_backend`); RenderingUnavailable when it cannot. One renderer
    per thread; ``close()`` (or ``with``) frees the context.
    """

    def __init__(
        self,
        width_px: int = DEFAULT_WIDTH_PX,
        height_px: int = DEFAULT_HEIGHT_PX,
        camera: TrackingCamera = TrackingCamera(),
        backend: str | None = None,
    ) -> None:
        self.width_px, self.height_px = _check_frame_size(width_px, height_px)
        self.camera = camera
        self.backend = backend if backend is not None else select_backend()
        self.model = build_render_model(self.width_px, self.height_px)
        self._data = mujoco.MjData(self.model)
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0  # the model's sites (IMU, thruster axes) are for physics, not the eye
        self._scene = mujoco.MjvScene(self.model, maxgeom=200)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_FOG] = True
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False  # shadow maps triple a frame's time in software GL
        self._rect = mujoco.MjrRect(0, 0, self.width_px, self.height_px)
        self._pixels = np.empty((self.height_px, self.width_px, 3), np.uint8)
        self._gl_context = None
        self._mjr_context = None
        try:
            # The backend's own module, not mujoco.GLContext: that one is fixed by MUJOCO_GL as it was when
            # mujoco was first imported in this process, which may be before select_backend ran.
            module = importlib.import_module(f"mujoco.{self.backend}") if self.backend in BACKEND_PACKAGES else mujoco
            self._gl_context = module.GLContext(self.width_px, self.height_px)
            self._gl_context.make_current()
            self._mjr_context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr_context)
        except Exception as error:
            self.close()
            reason = (str(error).strip().splitlines() or [type(error).__name__])[-1][:160]
            raise RenderingUnavailable(
                f"offscreen rendering unavailable: MUJOCO_GL={self.backend} failed in this process ({reason})",
                {self.backend: reason},
            ) from error
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.distance = camera.distance_m
        self._camera.azimuth = camera.azimuth_deg
        self._camera.elevation = camera.elevation_deg

    def render(self, base_position_m, base_quat_wxyz, joint_pos_rad) -> np.ndarray:
        """The frame of one configuration: base position [m, world], orientation (w, x, y, z), the 12
        joint angles [rad]. A new array each call."""
        qpos = self._data.qpos
        qpos[:3] = base_position_m
        qpos[3:7] = base_quat_wxyz
        qpos[7 : 7 + spec.NUM_JOINTS] = joint_pos_rad
        mujoco.mj_kinematics(self.model, self._data)
        mujoco.mj_camlight(self.model, self._data)
        camera = self.camera
        if camera.fixed_lookat_m is None:
            self._camera.lookat[:] = np.asarray(base_position_m, float) + camera.lookat_offset_m
        else:
            self._camera.lookat[:] = camera.fixed_lookat_m
        self._gl_context.make_current()
        mujoco.mjv_updateScene(
            self.model, self._data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._mjr_context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._mjr_context)
        return np.flipud(self._pixels).copy()  # OpenGL's rows run bottom-up

    def render_state(self, states: RobotStates, index: int) -> np.ndarray:
        """The frame of ``states``' sample ``index``."""
        return self.render(states.base_position_m[index], states.base_quat_wxyz[index], states.joint_pos_rad[index])

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        if self._mjr_context is not None:
            self._mjr_context.free()
            self._mjr_context = None
        if self._gl_context is not None:
            self._gl_context.free()
            self._gl_context = None

    def __enter__(self) -> RobotRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_frames(states: RobotStates, renderer: RobotRenderer, fps: float = DEFAULT_FPS) -> Iterator[np.ndarray]:
    """The frames of a video of ``states`` at ``fps``: at each frame time the last state at or before it."""
    for index in states.index_at(states.frame_times_s(fps)):
        yield renderer.render_state(states, int(index))


def write_mp4(frames: Iterable[np.ndarray], path: Path, fps: float = DEFAULT_FPS) -> int:
    """Write RGB frames (height, width, 3) uint8, all of one even size, to an H.264 MP4 (yuv420p) at
    ``fps``; returns the number of frames written. The file is written next to ``path`` and renamed
    at the end, so ``path`` never holds half a video."""
    import imageio_ffmpeg

    path = Path(path)
    partial = path.with_name(path.stem + ".partial" + path.suffix)  # ffmpeg picks the format by the suffix
    writer = None
    count = 0
    try:
        for frame in frames:
            frame = np.ascontiguousarray(frame, dtype=np.uint8)
            if writer is None:
                height_px, width_px = _check_frame_size(frame.shape[1], frame.shape[0])[::-1]
                size = (width_px, height_px)
                writer = imageio_ffmpeg.write_frames(
                    str(partial),
                    size,
                    fps=fps,
                    codec="libx264",
                    pix_fmt_in="rgb24",
                    pix_fmt_out="yuv420p",
                    macro_block_size=2,  # sizes are even already: no rescaling
                    ffmpeg_log_level="error",
                )
                writer.send(None)  # start ffmpeg
            if frame.shape != (size[1], size[0], 3):
                raise ValueError(f"frame {count} has shape {frame.shape}, the video's frames are {size[1], size[0], 3}")
            writer.send(frame)
            count += 1
        if writer is None:
            raise ValueError(f"no frames to write to {path}")
        writer.close()
        writer = None
        partial.replace(path)
    finally:
        if writer is not None:
            writer.close()
        partial.unlink(missing_ok=True)
    return count


@dataclass(frozen=True)
class VideoResult:
    """What :func:`render_video` wrote: ``frames`` at ``fps`` (``duration_s`` of video), the wall time
    spent rendering and encoding [s] and the file's size [bytes]."""

    path: Path
    frames: int
    fps: float
    duration_s: float
    wall_s: float
    size_bytes: int


def render_video(
    states: RobotStates,
    path: Path,
    fps: float = DEFAULT_FPS,
    width_px: int = DEFAULT_WIDTH_PX,
    height_px: int = DEFAULT_HEIGHT_PX,
    camera: TrackingCamera = TrackingCamera(),
) -> VideoResult:
    """Render ``states`` to an MP4 at ``path`` (one frame per 1 / fps of the states' time)."""
    start = time.monotonic()
    with RobotRenderer(width_px, height_px, camera) as renderer:
        count = write_mp4(render_frames(states, renderer, fps), path, fps)
    return VideoResult(Path(path), count, float(fps), count / fps, time.monotonic() - start, Path(path).stat().st_size)


def snapshot_strip(
    states: RobotStates,
    times_s,
    width_px: int = DEFAULT_WIDTH_PX,
    height_px: int = DEFAULT_HEIGHT_PX,
    camera: TrackingCamera = TrackingCamera(),
    gap_px: int = 4,
) -> np.ndarray:
    """Still frames of ``states`` at ``times_s`` [s, on the states' clock; the last state at or before
    each], side by side left to right with ``gap_px`` white columns between: an RGB image
    (height_px, n * width_px + (n - 1) * gap_px, 3) uint8, e.g. for ``matplotlib.pyplot.imsave``.

    With the default camera each frame follows the robot; ``TrackingCamera(fixed_lookat_m=centre,
    distance_m=9.0, azimuth_deg=90.0, elevation_deg=-89.0)`` looks down on a fixed point instead, world
    +x to the right and +y up (a 3 m circle's centre: the robot's place on it shows)."""
    indices = states.index_at(np.atleast_1d(np.asarray(times_s, float)))
    with RobotRenderer(width_px, height_px, camera) as renderer:
        frames = [renderer.render_state(states, int(i)) for i in indices]
    gap = np.full((height_px, int(gap_px), 3), 255, np.uint8)
    pieces = [frames[0]]
    for frame in frames[1:]:
        pieces += [gap, frame]
    return np.concatenate(pieces, axis=1)
