"""Every node parameter is documented in docs/ros_interface.md with its default.

The nodes are built for real (in a child process, on their own rclpy context) and asked which
parameters they declared, so a parameter added anywhere in a node without documentation fails here.
"""

from __future__ import annotations

from ._util import REPO_ROOT, node_env, require_sourced_env

require_sourced_env()

import json
import re
import subprocess
import sys

import pytest

DOC = REPO_ROOT / "docs" / "ros_interface.md"
LIST_PARAMETERS = r"""
import json, sys, rclpy
rclpy.init(args=["--ros-args", "-p", "output:=" + sys.argv[2]])
module, cls = sys.argv[1].rsplit(".", 1)
node = getattr(__import__(module, fromlist=[cls]), cls)()
builtin = {"use_sim_time", "start_type_description_service"}  # every rclpy node declares these
print(json.dumps({name: p.value for name, p in node._parameters.items() if name not in builtin}))
node.destroy_node()
rclpy.shutdown()
"""
NODES = {
    "sim_node": "apc_sim.sim_node.SimNode",
    "apc_node": "apc_controller.apc_node.ApcNode",
    "recorder_node": "apc_controller.recorder_node.RecorderNode",
    "path_follower": "apc_controller.path_follower_node.PathFollowerNode",
}


def documented_defaults(node: str) -> dict[str, str]:
    """name -> default cell of the ``## <node> parameters`` table."""
    text = DOC.read_text()
    section = re.search(rf"^## {node} parameters\n(.*?)(?=^## |\Z)", text, re.S | re.M)
    assert section, f"{DOC} has no '## {node} parameters' section"
    rows = re.findall(r"^\| `([^`]+)` \| `([^`]*)` \|", section.group(1), re.M)
    return dict(rows)


def as_doc(value) -> str:
    """A default as the docs write it (ROS parameter syntax)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value.replace(str(REPO_ROOT), "<repo>") if value else '""'
    if isinstance(value, list):
        return "[" + ", ".join(as_doc(v) for v in value) + "]"
    return repr(value)


@pytest.mark.parametrize("node", sorted(NODES))
def test_every_parameter_is_documented_with_its_default(node, tmp_path):
    result = subprocess.run(
        [sys.executable, "-c", LIST_PARAMETERS, NODES[node], str(tmp_path / "bag")],
        env=node_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    declared = json.loads(result.stdout.strip().splitlines()[-1])
    if node == "recorder_node":
        declared["output"] = ""  # set above only so that the node starts
    documented = documented_defaults(node)
    missing = sorted(set(declared) - set(documented))
    assert not missing, f"{node} parameters not in {DOC.name}: {missing}"
    stale = sorted(set(documented) - set(declared))
    assert not stale, f"{DOC.name} documents {node} parameters it does not have: {stale}"
    wrong = {
        name: (documented[name], as_doc(value)) for name, value in declared.items() if documented[name] != as_doc(value)
    }
    assert not wrong, f"{DOC.name} gives other defaults (documented, actual): {wrong}"
