"""The package boundaries: the controller does not pull in the simulator (nor the simulator torch), and
the core, training and evaluation import without ROS."""

import subprocess
import sys

import pytest
from conftest import node_env

CONTROLLER_WITHOUT_SIMULATOR = """
import sys
import apc_controller.apc_node, apc_controller.controller_step, apc_controller.learning.bundle
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("apc_sim", "mujoco"))
assert not loaded, f"the controller imports the simulator: {loaded}"
"""

SIMULATOR_WITHOUT_TORCH = """
import sys
import apc_sim.sim_node
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "rsl_rl", "apc_controller"))
assert not loaded, f"the simulator node imports the learning stack: {loaded}"
"""

# rclpy and every message package made unimportable: what remains must still import.
CORE_WITHOUT_ROS = """
import sys
for name in ("rclpy", "apc_msgs", "sensor_msgs", "nav_msgs", "geometry_msgs", "std_msgs", "builtin_interfaces"):
    sys.modules[name] = None
import apc_common.robot_spec, apc_common.observation
import apc_sim.batched_env, apc_sim.simulator, apc_sim.vec_env
import apc_controller.controller_step, apc_controller.learning.runners, apc_controller.evaluation.evaluate
"""


@pytest.mark.parametrize(
    "script",
    [CONTROLLER_WITHOUT_SIMULATOR, SIMULATOR_WITHOUT_TORCH, CORE_WITHOUT_ROS],
    ids=["controller", "simulator", "core"],
)
def test_import_boundaries(script):
    result = subprocess.run([sys.executable, "-c", script], env=node_env(), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
