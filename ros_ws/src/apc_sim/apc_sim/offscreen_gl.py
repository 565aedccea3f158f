"""Which OpenGL backend offscreen rendering uses (EGL or OSMesa), found without importing MuJoCo.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and a backend whose library is
missing can make that import itself fail (``MUJOCO_GL=osmesa`` without libOSMesa raises inside
PyOpenGL). So a backend is tried in a fresh Python process (:func:`probe_backend`: import mujoco with
it, create a context, render one frame), and :func:`select_backend` writes the one that works to
``os.environ["MUJOCO_GL"]`` so that a later ``import mujoco`` in this process, and every child
process, use it. :mod:`apc_sim.rendering` creates its context from that backend's module
(``mujoco.egl``, ``mujoco.osmesa``) directly, so it also works in a process that imported mujoco
before the backend was chosen (with MuJoCo's default, GLFW, which needs a display).

The Debian packages: EGL (Mesa, also on a machine without a GPU) ``libegl1`` and ``libgl1-mesa-dri``;
OSMesa (software) ``libosmesa6``.
"""

from __future__ import annotations

import os
import subprocess
import sys

#: The headless backends tried, in this order, when ``MUJOCO_GL`` is not set.
HEADLESS_BACKENDS: tuple[str, ...] = ("egl", "osmesa")
#: What to install for each backend (Debian / Ubuntu package names).
BACKEND_PACKAGES: dict[str, str] = {"egl": "libegl1 and libgl1-mesa-dri", "osmesa": "libosmesa6"}
#: ``MUJOCO_GL`` values that turn MuJoCo's rendering off.
DISABLED_VALUES = ("disable", "disabled", "off", "false", "0")
#: Wall-clock limit of one probe [s] (an import of mujoco on a loaded machine takes a few seconds).
PROBE_TIMEOUT_S = 120.0

# Run in a fresh interpreter with MUJOCO_GL set: exit 0 when one frame renders, else print the reason.
_PROBE_CODE = """
import importlib, sys
backend = sys.argv[1]
try:
    import mujoco
    module = importlib.import_module("mujoco." + backend) if backend in ("egl", "osmesa") else mujoco
    context = module.GLContext(16, 16)
    context.make_current()
    model = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="1"/></worldbody></mujoco>')
    gl = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, gl)
    rect = mujoco.MjrRect(0, 0, 16, 16)
    scene = mujoco.MjvScene(model, maxgeom=10)
    mujoco.mjv_updateScene(model, mujoco.MjData(model), mujoco.MjvOption(), None, mujoco.MjvCamera(),
                           mujoco.mjtCatBit.mjCAT_ALL, scene)
    mujoco.mjr_render(rect, scene, gl)
except BaseException as error:
    text = (str(error).strip().splitlines() or [""])[-1]
    print(f"{type(error).__name__}: {text}"[:200])
    sys.exit(1)
"""


class RenderingUnavailable(RuntimeError):
    """Offscreen rendering cannot work in this environment; the message is one line naming what to
    install or set. ``details`` holds each tried backend's own error."""

    def __init__(self, message: str, details: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.details = dict(details or {})


_selected: str | None = None


def probe_backend(backend: str, timeout_s: float = PROBE_TIMEOUT_S) -> str | None:
    """Try ``backend`` (a ``MUJOCO_GL`` value) in a fresh Python process: None when a frame renders,
    else the child's one-line reason."""
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)  # mujoco.egl / mujoco.osmesa set it to match themselves
    try:
        result = subprocess.run(
            [sys.executable, "-c", _PROBE_CODE, backend],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        return f"no answer within {timeout_s:.0f} s"
    if result.returncode == 0:
        return None
    lines = (result.stdout.strip() or result.stderr.strip() or f"exit code {result.returncode}").splitlines()
    return lines[-1][:200]


def select_backend() -> str:
    """The backend offscreen rendering uses here, chosen once per process: ``MUJOCO_GL`` when set
    (and it works), else the first of :data:`HEADLESS_BACKENDS` that works; written to
    ``os.environ["MUJOCO_GL"]``. Raises :class:`RenderingUnavailable` when none works."""
    global _selected
    if _selected is not None:
        return _selected
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    if requested in DISABLED_VALUES:
        raise RenderingUnavailable(f"offscreen rendering unavailable: MUJOCO_GL={requested} turns it off")
    candidates = (requested,) if requested else HEADLESS_BACKENDS
    details = {}
    for backend in candidates:
        reason = probe_backend(backend)
        if reason is None:
            os.environ["MUJOCO_GL"] = backend
            _selected = backend
            return backend
        details[backend] = reason
    if requested:
        needs = BACKEND_PACKAGES.get(requested)
        hint = f"install {needs}; " if needs else ""
        raise RenderingUnavailable(
            f"offscreen rendering unavailable: MUJOCO_GL={requested} does not work here "
            f"({hint}or unset MUJOCO_GL to try EGL, then OSMesa)",
            details,
        )
    raise RenderingUnavailable(
        "offscreen rendering unavailable: no EGL or OSMesa (install libegl1 and libgl1-mesa-dri, or libosmesa6); "
        "or set MUJOCO_GL",
        details,
    )
