"""apc_node without torch: ``backend:=onnxruntime`` runs the bundle's controller.onnx.

- In a Python process where torch, the simulator and the other packages a robot install leaves out
  cannot be imported (tests/ros/_blocked_imports.py), apc_node and the ONNX controller import, and
  ControllerStep steps on an observation; none of those packages was even tried.
- apc_node started that way with ``backend:=onnxruntime`` (sim_node beside it, with torch allowed
  there: it is the other machine) publishes actuator commands and estimates.
- A bad ``backend`` value, and a bundle without its ONNX export, stop apc_node at start with a clear
  message.
"""

from __future__ import annotations

from ._util import REPO_ROOT, node_env, require_sourced_env, wait_for

require_sourced_env()  # before the ROS imports below

import shutil
import subprocess
import sys

import numpy as np

from ._blocked_imports import BLOCKED, BLOCKED_IMPORT, BLOCKER_ACTIVE, blocked_imports_env

APC32 = REPO_ROOT / "policies" / "apc32"

STEP_WITHOUT_TORCH = f"""
import sys
import numpy as np
for name in {BLOCKED!r}:
    try:
        __import__(name)
    except ImportError:
        pass
    else:
        raise SystemExit(f"{{name}} imported: the blocker is not active")
import apc_controller.apc_node
from apc_common import robot_spec as spec
from apc_common.observation import Proprioception
from apc_controller.controller_step import ControllerStep
from apc_controller.deploy.onnx_policy import OnnxPolicy

step = ControllerStep(OnnxPolicy(sys.argv[1]), 1)
sensors = Proprioception(
    np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), spec.NOMINAL_JOINT_POS_RAD, np.zeros(12), np.zeros(4)
)
for _ in range(3):
    out = step.step(sensors, np.array([0.5, 0.0, 0.0, 0.0]))
assert out.finite.all() and out.thrusts_n.shape == (1, 4) and out.disturbance_force_body_n.shape == (1, 3)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in {BLOCKED!r})
assert not loaded, f"imported without torch: {{loaded}}"
print("thrusts", out.thrusts_n[0].tolist())
"""


def test_apc_node_and_the_onnx_controller_import_and_step_without_torch(tmp_path):
    env = node_env(**blocked_imports_env(tmp_path / "hook"))
    result = subprocess.run(
        [sys.executable, "-c", STEP_WITHOUT_TORCH, str(APC32)], env=env, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    assert BLOCKER_ACTIVE in result.stderr
    # Only the script's own probes of the blocked names may have been refused.
    refused = [line for line in result.stderr.splitlines() if line.startswith(BLOCKED_IMPORT)]
    assert sorted(line.split()[-1] for line in refused) == sorted(BLOCKED), refused
    assert "thrusts" in result.stdout


def test_the_blocker_refuses_the_torch_controller(tmp_path):
    """The control of the test above: the torch path cannot import under the same hook."""
    env = node_env(**blocked_imports_env(tmp_path / "hook"))
    result = subprocess.run(
        [sys.executable, "-c", "import apc_controller.learning.bundle"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode != 0 and f"{BLOCKED_IMPORT} torch" in result.stderr, result.stderr[-3000:]


def _apc_node_command(policy_path, **params) -> list[str]:
    params = {"use_sim_time": "true", "policy_path": str(policy_path), **params}
    args = [arg for name, value in params.items() for arg in ("-p", f"{name}:={value}")]
    return ["ros2", "run", "apc_controller", "apc_node", "--ros-args", *args]


def test_apc_node_runs_the_onnx_controller_without_torch(start_node, stack, probe, tmp_path):
    stack.sim()
    apc = start_node(_apc_node_command(APC32, backend="onnxruntime"), **blocked_imports_env(tmp_path / "hook"))
    line = apc.wait_for_line(r"apc_node started", timeout=120)
    assert "backend onnxruntime" in line and "estimate on" in line, line
    wait_for(lambda: probe.count("/apc/actuator_cmd") >= 100, timeout=120, what="100 commands seen by the probe")
    wait_for(lambda: probe.count("/apc/disturbance_estimate") >= 10, timeout=60, what="10 estimates")
    thrusts = np.array([cmd.thrusts_n for cmd in probe.messages("/apc/actuator_cmd")])
    assert np.all(np.isfinite(thrusts)) and np.ptp(thrusts, axis=0).max() > 0.1, "the commands do not move"
    assert apc.proc.poll() is None, apc.output
    assert BLOCKER_ACTIVE in apc.output
    assert BLOCKED_IMPORT not in apc.output, apc.output


def test_apc_node_refuses_an_unknown_backend(start_node):
    apc = start_node(_apc_node_command(APC32, backend="tensorrt"))
    rc = apc.wait(timeout=120)
    assert rc != 0, apc.output
    assert "cannot start" in apc.output and "backend must be 'torch' or 'onnxruntime'" in apc.output, apc.output
    assert "Traceback" not in apc.output


def test_apc_node_refuses_a_bundle_without_its_onnx_export(start_node, tmp_path):
    bundle = shutil.copytree(APC32, tmp_path / "apc32", ignore=shutil.ignore_patterns("controller.onnx*"))
    apc = start_node(_apc_node_command(bundle, backend="onnxruntime"))
    rc = apc.wait(timeout=120)
    assert rc != 0, apc.output
    assert "cannot start" in apc.output and "has no ONNX export" in apc.output, apc.output
    assert "apc_node started" not in apc.output and "Traceback" not in apc.output
