"""Frame ids with a robot's frame prefix: how two robots' frames stay apart in one /tf; ROS-free.

``/tf`` and ``/tf_static`` are global, so each robot's nodes put the same ``frame_prefix`` before
every frame id they publish (``robot1/`` makes ``robot1/odom``, ``robot1/base_link``, ...), as
robot_state_publisher's ``frame_prefix`` does; the default ``""`` leaves the names of
:mod:`apc_common.robot_spec` as they are. The robot description (URDF) keeps the unprefixed link
names: RViz's RobotModel ("TF Prefix") and Foxglove's URDF layer take the prefix as a setting.
"""

from __future__ import annotations


def check_frame_prefix(prefix: str) -> str:
    """``prefix`` if tf2 accepts frame ids that start with it; ValueError naming the problem otherwise.

    Allowed: ``""``, or letters, digits, ``_`` and ``/``, not starting with ``/`` (tf2 frame ids are
    relative) and without ``//``. A prefix is put before the name as it is: ``robot1/`` gives
    ``robot1/base_link``, ``robot1_`` gives ``robot1_base_link``.
    """
    if not isinstance(prefix, str):
        raise ValueError(f"frame_prefix must be a string, got {prefix!r}")
    if not prefix:
        return prefix
    if prefix.startswith("/"):
        raise ValueError(f"frame_prefix {prefix!r} starts with '/': tf2 frame ids are relative (use 'robot1/')")
    if "//" in prefix or not prefix.replace("_", "").replace("/", "").isalnum() or not prefix.isascii():
        raise ValueError(f"frame_prefix {prefix!r} may hold only letters, digits, '_' and single '/'")
    return prefix
