"""A Python start-up hook that makes the packages a robot install leaves out unimportable.

``blocked_imports_env(directory)`` writes a ``sitecustomize.py`` into ``directory`` and returns the
environment variables that put it first on PYTHONPATH: every Python process started with them (a
``python -c`` script, ``ros2 run``) refuses to import torch and the other training and simulation
packages, prints BLOCKER_ACTIVE once, and prints a BLOCKED_IMPORT line for each refused import, so a
test can tell that the hook ran and that nothing tried.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Not in requirements-robot.txt: the training stack, the simulator and the ONNX exporter.
BLOCKED = ("torch", "rsl_rl", "tensordict", "safetensors", "mujoco", "onnx", "onnxscript", "scipy", "apc_sim")
BLOCKER_ACTIVE = "[blocked-imports] active"
BLOCKED_IMPORT = "[blocked-imports] refused import of"

SITECUSTOMIZE = f'''
import sys

_BLOCKED = {BLOCKED!r}


class _RefuseBlocked:
    """A meta path finder that refuses the blocked packages (and their submodules)."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in _BLOCKED:
            print("{BLOCKED_IMPORT} " + name, file=sys.stderr, flush=True)
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked: not in a robot install)")
        return None


sys.meta_path.insert(0, _RefuseBlocked())
print("{BLOCKER_ACTIVE}", file=sys.stderr, flush=True)
'''


def blocked_imports_env(directory: Path) -> dict[str, str]:
    """Write the hook into ``directory``; returns {"PYTHONPATH": ...} with it first."""
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "sitecustomize.py").write_text(SITECUSTOMIZE)
    rest = os.environ.get("PYTHONPATH", "")
    return {"PYTHONPATH": str(directory) + (os.pathsep + rest if rest else "")}
