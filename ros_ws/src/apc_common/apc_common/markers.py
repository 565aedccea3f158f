"""Force arrows for RViz and Foxglove: thrusts at the thrusters, disturbance forces at the base.

Pure functions turn force vectors (numpy) into arrow start and end points; :class:`ArrowMarkers`
holds one ``visualization_msgs/MarkerArray`` of ARROW markers, serialised once, and writes each
tick's points and stamp into its bytes (:mod:`apc_common.cdr_template`), so the nodes only hand it
arrays and publish what it returns. Every arrow is 1 cm per newton (:data:`FORCE_ARROW_M_PER_N`:
a full 50 N thrust is 0.5 m), so thrusts and disturbances compare by length.

One convention for the pairs: what the controller asks for or believes (commanded thrust, estimated
disturbance) is a wide translucent arrow, what physically acts (delivered thrust, true disturbance)
a thin opaque one inside it, so a gap between the two shows at a glance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from apc_common.cdr_template import CdrTemplate

#: Arrow length per newton of force [m/N].
FORCE_ARROW_M_PER_N = 0.01
#: An arrow not refreshed for this long (its publisher stopped) disappears [s].
MARKER_LIFETIME_S = 1.0

# Marker namespaces: sim_node's (sim/markers), apc_node's (apc/markers).
NS_THRUST_COMMANDED = "thrust_commanded"
NS_THRUST_DELIVERED = "thrust_delivered"
NS_DISTURBANCE_TRUE = "disturbance_true"
NS_DISTURBANCE_ESTIMATE = "disturbance_estimate"


@dataclass(frozen=True)
class ArrowStyle:
    """How one namespace's arrows look (the head length is left to the viewer: 0)."""

    rgba: tuple[float, float, float, float]
    shaft_diameter_m: float
    head_diameter_m: float


STYLES: dict[str, ArrowStyle] = {
    NS_THRUST_COMMANDED: ArrowStyle((0.3, 0.7, 1.0, 0.45), 0.05, 0.09),
    NS_THRUST_DELIVERED: ArrowStyle((0.05, 0.2, 0.9, 1.0), 0.02, 0.05),
    NS_DISTURBANCE_ESTIMATE: ArrowStyle((0.2, 0.85, 0.2, 0.45), 0.06, 0.11),
    NS_DISTURBANCE_TRUE: ArrowStyle((0.9, 0.1, 0.1, 1.0), 0.025, 0.06),
}


def force_arrow_points(force_n, m_per_n: float = FORCE_ARROW_M_PER_N) -> np.ndarray:
    """(2, 3) start and end [m] of the arrow of a force (3,) [N] from the frame's origin.

    A force with a non-finite component gives a zero-length arrow: viewers refuse non-finite points.
    """
    force = np.asarray(force_n, dtype=float)
    points = np.zeros((2, 3))
    if np.all(np.isfinite(force)):
        points[1] = m_per_n * force
    return points


def thrust_arrow_points(thrusts_n, m_per_n: float = FORCE_ARROW_M_PER_N) -> np.ndarray:
    """(n, 2, 3) arrows of n thrusts [N], each along the x axis (the thrust axis) of its thruster frame."""
    thrusts = np.asarray(thrusts_n, dtype=float)
    points = np.zeros((thrusts.size, 2, 3))
    points[:, 1, 0] = np.where(np.isfinite(thrusts), m_per_n * thrusts, 0.0)
    return points


class ArrowMarkers:
    """A MarkerArray of ARROW markers, one per ``(namespace, frame_id)`` in ``arrows``, reused every tick.

    Ids count from 0 within each namespace, in the order given (thruster k is id k).
    """

    def __init__(self, arrows: list[tuple[str, str]]) -> None:
        message = MarkerArray()
        next_id: dict[str, int] = {}
        for namespace, frame_id in arrows:
            style = STYLES[namespace]
            marker = Marker(ns=namespace, id=next_id.get(namespace, 0), type=Marker.ARROW, action=Marker.ADD)
            next_id[namespace] = marker.id + 1
            marker.header.frame_id = frame_id
            marker.pose.orientation.w = 1.0
            marker.scale.x, marker.scale.y = style.shaft_diameter_m, style.head_diameter_m
            marker.color = ColorRGBA(r=style.rgba[0], g=style.rgba[1], b=style.rgba[2], a=style.rgba[3])
            marker.lifetime = Duration(sec=int(MARKER_LIFETIME_S), nanosec=int(MARKER_LIFETIME_S % 1 * 1e9))
            marker.points = [Point(), Point()]
            message.markers.append(marker)
        self.size = len(message.markers)
        self._cdr = CdrTemplate(
            message,
            [(point, axis) for marker in message.markers for point in marker.points for axis in "xyz"],
            [marker.header.stamp for marker in message.markers],
        )

    def update(self, stamp, points: np.ndarray) -> bytes:
        """The MarkerArray's CDR (what ``Publisher.publish`` sends as it is) with every arrow stamped
        ``stamp`` (builtin_interfaces/Time) and its (start, end) from ``points`` (n, 2, 3) [m]."""
        return self._cdr.render(points, stamp)
