"""tf2_msgs/msg/TFMessage: importable, the upstream type on the wire, and left to a ROS that has its own.

ros_ws/src/tf2_msgs builds TFMessage only where no tf2_msgs is installed (the PyPI wheels have none);
a stock Jazzy keeps its own package: the CMake configure then installs nothing.
"""

import json
import os
import subprocess
from pathlib import Path

import pytest
from conftest import REPO_ROOT, require_sourced_env

require_sourced_env()

PACKAGE = REPO_ROOT / "ros_ws" / "src" / "tf2_msgs"


def test_tfmessage_round_trips():
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    transform = TransformStamped(child_frame_id="FL_thigh")
    transform.header.frame_id = "FL_hip"
    transform.transform.translation.y = 0.11
    transform.transform.rotation.w, transform.transform.rotation.y = 0.92106099, 0.38941834
    message = TFMessage(transforms=[transform, TransformStamped(child_frame_id="base_link")])
    assert deserialize_message(serialize_message(message), TFMessage) == message


def test_tfmessage_has_the_upstream_type_hash():
    """The type hash rosidl generated equals that of Jazzy's own tf2_msgs (rosbags' Jazzy store), so
    the stack's /tf matches a stock RViz or tf2 listener in DDS."""
    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_typestore

    share = Path(get_package_share_directory("tf2_msgs"))
    generated = json.loads((share / "msg" / "TFMessage.json").read_text())["type_hashes"][0]["hash_string"]
    assert generated == get_typestore(Stores.ROS2_JAZZY).hash_rihs01("tf2_msgs/msg/TFMessage")


@pytest.mark.parametrize("installed_elsewhere", [True, False])
def test_the_package_builds_nothing_where_tf2_msgs_is_installed(tmp_path, installed_elsewhere):
    """With another prefix on AMENT_PREFIX_PATH that has tf2_msgs, configure stops before it looks for
    anything to build with; otherwise it goes on (to find_package(ament_cmake), disabled here to stop it)."""
    other = tmp_path / "opt_ros"
    install = tmp_path / "install"  # the package's own earlier install is not "installed elsewhere"
    for prefix, has_tf2_msgs in ((other, installed_elsewhere), (install, True)):
        index = prefix / "share" / "ament_index" / "resource_index" / "packages"
        index.mkdir(parents=True)
        if has_tf2_msgs:
            (index / "tf2_msgs").touch()
    result = subprocess.run(
        [
            "cmake",
            "-S",
            str(PACKAGE),
            "-B",
            str(tmp_path / "build"),
            f"-DCMAKE_INSTALL_PREFIX={install}",
            "-DCMAKE_DISABLE_FIND_PACKAGE_ament_cmake=TRUE",
        ],
        env={**os.environ, "AMENT_PREFIX_PATH": f"{install}:{other}"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    output = result.stdout + result.stderr
    if installed_elsewhere:
        assert result.returncode == 0, output
        assert f"tf2_msgs is installed in {other}: using it, building nothing here" in result.stdout
    else:
        assert result.returncode != 0 and "building nothing" not in output
        assert "CMAKE_DISABLE_FIND_PACKAGE_ament_cmake" in output, output
