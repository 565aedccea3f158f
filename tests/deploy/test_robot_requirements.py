"""requirements-robot.txt: requirements.lock's pins, without the training and simulation stack.

The robot install itself is checked by tests/ros/test_onnx_backend.py, which runs apc_node with every
package this file leaves out made unimportable.
"""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LEFT_OUT = ("torch", "mujoco", "rsl-rl-lib", "tensordict", "safetensors", "onnx", "onnxscript", "scipy")
NEEDED = ("ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "ros-jazzy-std-srvs", "numpy", "onnxruntime")


def _pins(path: Path) -> dict[str, str]:
    lines = [line.strip() for line in path.read_text().splitlines()]
    pins = [line.split("==") for line in lines if line and not line.startswith("#")]
    assert all(len(pin) == 2 for pin in pins), f"{path.name}: every line must be name==version"
    return {name.lower(): version for name, version in pins}


def test_robot_requirements_pin_the_locks_versions_without_torch():
    robot, lock = _pins(REPO / "requirements-robot.txt"), _pins(REPO / "requirements.lock")
    differing = {name: (version, lock.get(name)) for name, version in robot.items() if lock.get(name) != version}
    assert not differing, f"requirements-robot.txt pins differ from requirements.lock (robot, lock): {differing}"
    assert not [name for name in LEFT_OUT if name in robot]
    assert all(name in robot for name in NEEDED), sorted(set(NEEDED) - set(robot))
