"""The stack's topic and service names: the one place they are spelt.

Every name is relative (``odom``, ``sim/reset``), so a node started with ``--ros-args -r __ns:=/robot1``
uses ``/robot1/odom``, and remapping rules apply as usual; without a namespace they resolve to
``/odom`` and so on. Four names stay absolute by ROS convention: ``/clock`` (ROS time; two simulators
in one graph each get their own by remapping, e.g. ``-r /clock:=/robot1/clock``), ``/diagnostics``
(what the diagnostics aggregator reads; the statuses carry the node's fully qualified name), and
``/tf`` and ``/tf_static`` (the one frame tree of the graph that RViz and Foxglove read; two robots'
frames differ by the nodes' ``frame_prefix`` parameter, e.g. ``robot1/base_link``).
"""

from __future__ import annotations

# Topics published by sim_node.
CLOCK = "/clock"
GROUND_TRUTH = "sim/ground_truth"
IMU = "imu"
ODOM = "odom"
THRUST_FEEDBACK = "thrust_feedback"
JOINT_STATES = "joint_states"
# The frame tree and the robot description (sim_node), and the visualisation markers.
TF = "/tf"
TF_STATIC = "/tf_static"
ROBOT_DESCRIPTION = "robot_description"
SIM_MARKERS = "sim/markers"
APC_MARKERS = "apc/markers"
# Topics published by apc_node.
ACTUATOR_CMD = "apc/actuator_cmd"
DISTURBANCE_ESTIMATE = "apc/disturbance_estimate"
MEDIUM_ESTIMATE = "apc/medium_estimate"
# The operator's (or run_mission.py's) velocity command.
CMD_VEL = "cmd_vel"
# Both nodes.
DIAGNOSTICS = "/diagnostics"

# Services of sim_node.
SIM_RESET = "sim/reset"
SIM_INJECT_FAULT = "sim/inject_fault"
SIM_SET_DISTURBANCE = "sim/set_disturbance"
#: apc_node serves its reset as the private ``~/reset``; this is the name a client in the node's
#: namespace calls it by.
APC_RESET_SERVER = "~/reset"
APC_RESET = "apc_node/reset"

# path_follower (apc_controller): the path it follows, its cross-track error, its services. The
# services are its private ``~/stop`` and ``~/follow``; the client-side names follow each.
PATH_FOLLOWER_PATH = "path_follower/path"
PATH_FOLLOWER_CROSS_TRACK = "path_follower/cross_track_error"
PATH_FOLLOWER_STOP_SERVER = "~/stop"
PATH_FOLLOWER_STOP = "path_follower/stop"
PATH_FOLLOWER_FOLLOW_SERVER = "~/follow"
PATH_FOLLOWER_FOLLOW = "path_follower/follow"

#: The stack's recorded topics and their types (recorder_node's default list, in this order).
RECORDED_TOPICS: dict[str, str] = {
    JOINT_STATES: "sensor_msgs/msg/JointState",
    IMU: "sensor_msgs/msg/Imu",
    ODOM: "nav_msgs/msg/Odometry",
    THRUST_FEEDBACK: "apc_msgs/msg/ThrustFeedback",
    GROUND_TRUTH: "apc_msgs/msg/SimGroundTruth",
    ACTUATOR_CMD: "apc_msgs/msg/ActuatorCommand",
    DISTURBANCE_ESTIMATE: "apc_msgs/msg/DisturbanceEstimate",
    MEDIUM_ESTIMATE: "apc_msgs/msg/MediumEstimate",
    CMD_VEL: "geometry_msgs/msg/Twist",
    DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    ROBOT_DESCRIPTION: "std_msgs/msg/String",
    SIM_MARKERS: "visualization_msgs/msg/MarkerArray",
    APC_MARKERS: "visualization_msgs/msg/MarkerArray",
    PATH_FOLLOWER_CROSS_TRACK: "std_msgs/msg/Float64",
}


def normalize_namespace(namespace: str) -> str:
    """``namespace`` as ROS writes it: absolute, no trailing slash (``""`` and ``"/"`` give ``"/"``).

    ValueError for a name ROS would refuse (characters other than letters, digits, ``_`` and ``/``,
    a token starting with a digit, an empty token).
    """
    namespace = "/" + namespace.strip().strip("/")
    if namespace == "/":
        return namespace
    for token in namespace[1:].split("/"):
        if not token or not (token[0].isalpha() or token[0] == "_") or not token.replace("_", "").isalnum():
            raise ValueError(f"invalid ROS namespace {namespace!r}")
    return namespace


def qualify(name: str, namespace: str = "/") -> str:
    """The fully qualified name of the stack's ``name`` in ``namespace`` (absolute names stay as they are).

    ``qualify("odom", "/robot1")`` is ``/robot1/odom``; ``qualify("odom")`` is ``/odom``;
    ``qualify("/clock", "/robot1")`` is ``/clock``. Remapping is not applied (a node resolves that).
    """
    if name.startswith("/"):
        return name
    namespace = normalize_namespace(namespace)
    return f"{namespace.rstrip('/')}/{name}"


# Diagnostics: each node's status is named "<node's fully qualified name, no leading slash>: <component>"
# ("sim_node: simulation", "robot1/apc_node: control loop"), so two stacks' statuses differ.
SIM_COMPONENT = "simulation"
CONTROL_COMPONENT = "control loop"
GUIDANCE_COMPONENT = "guidance"


def diagnostic_name(node_fqn: str, component: str) -> str:
    """The DiagnosticStatus name of ``component`` of the node ``node_fqn`` (e.g. ``/robot1/sim_node``)."""
    return f"{node_fqn.lstrip('/')}: {component}"
