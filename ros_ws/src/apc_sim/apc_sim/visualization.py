"""What sim_node publishes for RViz and Foxglove: the robot description, the frame tree, force arrows.

- ``robot_description`` (std_msgs/String, latched): the URDF of the simulated plant
  (:func:`apc_sim.robot_description.build_urdf` of the simulator's compiled model), published once.
- ``/tf_static`` (latched): the fixed frames (imu_link, the thruster frames, the feet), once.
- ``/tf``: ``odom -> base_link`` and each leg joint's parent -> child, from MuJoCo's kinematics of the
  true (noise-free) configuration, one message per tick stamped with the tick.
- ``sim/markers``: per tick, the commanded and the delivered thrust of each thruster (arrows along its
  thrust axis, in its frame) and the true disturbance force at the base (base_link).

Latched is reliable, transient local, depth 1, as robot_state_publisher and tf2's static broadcaster
offer it: a subscriber that joins later (a recorder, a viewer) still gets the one message.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from apc_common import markers, names
from apc_common import robot_spec as spec
from apc_common import ros_conversions as conv
from apc_common.cdr_template import CdrTemplate
from apc_common.node_runtime import STREAM_QOS
from apc_sim.robot_description import FrameJoint, FrameTree, build_urdf
from apc_sim.simulator import GroundTruth, Simulator

#: robot_description and /tf_static: one message, kept for subscribers that join later.
LATCHED_QOS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)


def _transform(prefix: str, parent: str, child: str) -> TransformStamped:
    message = TransformStamped(child_frame_id=prefix + child)
    message.header.frame_id = prefix + parent
    return message


def _set_pose(message: TransformStamped, xyz_m, quat_wxyz) -> None:
    translation, rotation = message.transform.translation, message.transform.rotation
    translation.x, translation.y, translation.z = xyz_m
    rotation.w, rotation.x, rotation.y, rotation.z = quat_wxyz


def static_transforms(joints: list[FrameJoint], prefix: str, stamp) -> TFMessage:
    """The /tf_static message of the fixed frames, stamped ``stamp``."""
    message = TFMessage()
    for joint in joints:
        transform = _transform(prefix, joint.parent, joint.child)
        transform.header.stamp = stamp
        _set_pose(transform, joint.xyz_m, joint.quat_wxyz)
        message.transforms.append(transform)
    return message


class VisualizationPublisher:
    """sim_node's robot description, frame tree and markers (see the module docstring)."""

    def __init__(self, node: Node, sim: Simulator, frame_prefix: str) -> None:
        self.sim = sim
        self.tree = FrameTree(sim.model)
        self.pub_description = node.create_publisher(String, names.ROBOT_DESCRIPTION, LATCHED_QOS)
        self.pub_tf_static = node.create_publisher(TFMessage, names.TF_STATIC, LATCHED_QOS)
        self.pub_tf = node.create_publisher(TFMessage, names.TF, STREAM_QOS)
        self.pub_markers = node.create_publisher(MarkerArray, names.SIM_MARKERS, STREAM_QOS)
        # /tf is written into the bytes of one serialised message each tick (CdrTemplate): rclpy's
        # field-by-field conversion of 13 transforms would cost more than the physics tick's sensors.
        tf = TFMessage(transforms=[_transform(frame_prefix, p, c) for p, c in self.tree.moving_frames])
        self._tf = CdrTemplate(
            tf,
            [
                field
                for t in tf.transforms
                for field in [(t.transform.translation, a) for a in "xyz"] + [(t.transform.rotation, a) for a in "wxyz"]
            ],
            [t.header.stamp for t in tf.transforms],
        )
        thruster_frames = [frame_prefix + name for name in spec.THRUSTER_NAMES]
        self._markers = markers.ArrowMarkers(
            [(markers.NS_THRUST_COMMANDED, frame) for frame in thruster_frames]
            + [(markers.NS_THRUST_DELIVERED, frame) for frame in thruster_frames]
            + [(markers.NS_DISTURBANCE_TRUE, frame_prefix + spec.BASE_FRAME)]
        )
        self.pub_description.publish(String(data=build_urdf(sim.model)))
        self.pub_tf_static.publish(static_transforms(self.tree.fixed, frame_prefix, conv.tick_to_time(0)))

    def publish_tf(self, stamp) -> None:
        """/tf of the current tick: odom -> base_link and every leg joint, stamped ``stamp``."""
        translations, rotations = self.tree.moving_transforms(self.sim.qpos())
        self.pub_tf.publish(self._tf.render(np.hstack([translations, rotations]), stamp))

    def publish_markers(self, stamp, truth: GroundTruth | None = None) -> None:
        """sim/markers of the current tick: commanded and delivered thrusts, the true disturbance (from
        ``truth``, the tick's ground truth when the caller has it already)."""
        truth = truth if truth is not None else self.sim.ground_truth()
        commanded_n, delivered_n = self.sim.thrusts()
        points = np.concatenate(
            [
                markers.thrust_arrow_points(commanded_n),
                markers.thrust_arrow_points(delivered_n),
                markers.force_arrow_points(truth.disturbance_force_body_n)[None],
            ]
        )
        self.pub_markers.publish(self._markers.update(stamp, points))
