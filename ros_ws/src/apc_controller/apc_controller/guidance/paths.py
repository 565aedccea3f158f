"""Paths for the guidance laws: a line, a polyline of waypoints, a circle and a figure-eight.

Every path answers one question, :meth:`project`: for a robot position (world frame ``odom``, ENU,
z up; metres), where is the closest point of the path, which way does the path go there, how far is
the robot to the side of it, and how far along it is.

Sign conventions (the same for every path):

- ``tangent_rad``: the path direction in the horizontal plane, the angle from world +x towards +y
  (counter-clockwise seen from above), wrapped to (-pi, pi].
- ``cross_track_m``: signed horizontal distance from the closest point, **positive when the robot is
  to the left of the path direction** (the left normal n = (-sin t, cos t) of the tangent angle t).
  So a counter-clockwise circle has positive error inside it, a clockwise circle outside it.
- ``along_track_m``: progress along the path from its start [m] (for a line or a segment, the
  projection on it, negative before the start; for a circle, the arc from the start angle).
- ``curvature_1pm``: signed curvature of the path at the closest point [1/m], positive when the path
  turns left (counter-clockwise), so that the tangent turns at ``curvature x speed`` [rad/s].

Paths with pieces (polyline segments, figure-eight lobes) take the active piece as a hint and return
the piece the point belongs to: the caller keeps it between calls (:class:`~.laws.LosState`), so that
switching is monotone and a path that crosses itself is followed in order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def wrap_angle(angle_rad: float) -> float:
    """An angle wrapped to (-pi, pi] [rad]."""
    wrapped = math.remainder(float(angle_rad), 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def _finite_vector(value, size: int, what: str) -> np.ndarray:
    """``value`` as a float vector of ``size`` finite numbers, or a ValueError naming ``what``."""
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.size != size or not np.all(np.isfinite(array)):
        raise ValueError(f"{what} must be {size} finite numbers, got {value!r}")
    return array


def _position(position_m) -> np.ndarray:
    """A robot position: (x, y) or (x, y, z) [m], finite; returned as given (2 or 3 values)."""
    array = np.asarray(position_m, dtype=float).reshape(-1)
    if array.size not in (2, 3) or not np.all(np.isfinite(array)):
        raise ValueError(f"position must be 2 or 3 finite numbers [m], got {position_m!r}")
    return array


def _point3(value, what: str) -> np.ndarray:
    """A path point (x, y) or (x, y, z) [m] as 3 values (z = 0 when not given)."""
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.size == 2:
        array = np.append(array, 0.0)
    return _finite_vector(array, 3, what)


@dataclass(frozen=True)
class PathPoint:
    """Where a robot stands against a path (see the module docstring for the signs)."""

    closest_m: np.ndarray  # (3,) closest point of the path, world frame [m] (z: the path's height there)
    tangent_rad: float  # path direction at the closest point [rad]
    cross_track_m: float  # signed horizontal cross-track error, + = robot left of the path [m]
    along_track_m: float  # progress from the path start [m]
    curvature_1pm: float  # signed curvature, + = path turning left [1/m]
    segment: int = 0  # the active piece (polyline segment, figure-eight lobe); 0 for one-piece paths
    finished: bool = False  # the robot has passed the end of a path that has one


class Path:
    """The interface of a path: :meth:`project` and :attr:`length_m`."""

    #: Total length [m]; ``math.inf`` for a closed path followed forever (circle, figure-eight).
    length_m: float = math.inf

    def project(self, position_m, segment: int = 0) -> PathPoint:
        """The closest point of the path to ``position_m`` ((x, y) or (x, y, z) world [m]), searched
        from the active piece ``segment`` on."""
        raise NotImplementedError


def _project_on_segment(start: np.ndarray, end: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Projection of ``position`` on the infinite line through ``start`` -> ``end`` (3-D points): the
    closest point (z interpolated linearly), the along-track distance from ``start`` [m] and the
    signed cross-track error (+ = left) [m]. Horizontal geometry only."""
    d = end[:2] - start[:2]
    length = float(np.hypot(*d))
    t = d / length
    r = position[:2] - start[:2]
    along = float(r @ t)
    cross = float(t[0] * r[1] - t[1] * r[0])  # n . r with n = (-t_y, t_x): + when left
    closest = start + (end - start) * (along / length)
    return closest, along, cross


class Line(Path):
    """The straight line through ``start`` and ``end`` ((x, y) or (x, y, z) world [m]), directed from
    ``start`` to ``end``. It is followed beyond ``end`` along its extension (``finished`` is set once
    the robot passes ``end``); z varies linearly along it."""

    def __init__(self, start_m, end_m) -> None:
        self.start_m = _point3(start_m, "line start")
        self.end_m = _point3(end_m, "line end")
        self.length_m = float(np.hypot(*(self.end_m[:2] - self.start_m[:2])))
        if self.length_m < 1e-6:
            raise ValueError("a line needs two points at least 1e-6 m apart horizontally")
        d = self.end_m - self.start_m
        self.tangent_rad = math.atan2(d[1], d[0])

    def project(self, position_m, segment: int = 0) -> PathPoint:
        """See :meth:`Path.project`; ``segment`` is ignored."""
        closest, along, cross = _project_on_segment(self.start_m, self.end_m, _position(position_m))
        return PathPoint(closest, self.tangent_rad, cross, along, 0.0, 0, along >= self.length_m)


class Polyline(Path):
    """Straight segments through ``waypoints`` ((K, 2) or (K, 3) world [m], K >= 2, consecutive points
    at least 1e-6 m apart horizontally), in order.

    The robot follows one segment at a time (the ``segment`` hint), its line extended beyond both ends;
    it switches to the next segment once its projection passes the active segment's end less
    ``switch_distance_m`` (Fossen's along-track switching), never back. After the last waypoint it
    goes on along the last segment's extension, with ``finished`` set."""

    def __init__(self, waypoints_m, switch_distance_m: float = 0.0) -> None:
        points = np.asarray(waypoints_m, dtype=float)
        if points.ndim != 2 or points.shape[0] < 2 or points.shape[1] not in (2, 3):
            raise ValueError(f"waypoints must be (K >= 2, 2 or 3), got shape {points.shape}")
        if points.shape[1] == 2:
            points = np.hstack([points, np.zeros((len(points), 1))])
        if not np.all(np.isfinite(points)):
            raise ValueError("waypoints must be finite")
        lengths = np.hypot(*np.diff(points[:, :2], axis=0).T)
        if np.any(lengths < 1e-6):
            raise ValueError("consecutive waypoints must be at least 1e-6 m apart horizontally")
        if not (math.isfinite(switch_distance_m) and switch_distance_m >= 0.0):
            raise ValueError(f"switch_distance_m must be finite and >= 0, got {switch_distance_m}")
        self.waypoints_m = points
        self.segment_lengths_m = lengths
        self.segment_starts_m = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])  # along-track of each start
        self.length_m = float(lengths.sum())
        self.switch_distance_m = float(switch_distance_m)

    @property
    def num_segments(self) -> int:
        """The number of segments (waypoints less one)."""
        return len(self.segment_lengths_m)

    def _on(self, k: int, position: np.ndarray) -> PathPoint:
        a, b = self.waypoints_m[k], self.waypoints_m[k + 1]
        closest, along, cross = _project_on_segment(a, b, position)
        total = float(self.segment_starts_m[k]) + along
        tangent = math.atan2(b[1] - a[1], b[0] - a[0])
        finished = k == self.num_segments - 1 and along >= self.segment_lengths_m[k]
        return PathPoint(closest, tangent, cross, total, 0.0, k, finished)

    def project(self, position_m, segment: int = 0) -> PathPoint:
        """See :meth:`Path.project`: on the active segment, or a later one once it is passed."""
        position = _position(position_m)
        k = min(max(int(segment), 0), self.num_segments - 1)
        point = self._on(k, position)
        # Advance while the robot is past the active segment's end (less the switch distance); the
        # corner is thus turned on the next segment's line, and a robot never returns to a passed one.
        while k < self.num_segments - 1:
            passed = point.along_track_m - float(self.segment_starts_m[k])
            if passed < self.segment_lengths_m[k] - self.switch_distance_m:
                break
            k += 1
            point = self._on(k, position)
        return point

    def closest(self, position_m) -> PathPoint:
        """The globally closest point over all segments (clamped to each segment's ends), without a
        hint: for a path that does not cross itself, or to pick the starting segment. Ties go to the
        earlier segment."""
        position = _position(position_m)
        best, best_distance = None, math.inf
        for k in range(self.num_segments):
            a, b = self.waypoints_m[k], self.waypoints_m[k + 1]
            _, along, _ = _project_on_segment(a, b, position)
            u = min(max(along / self.segment_lengths_m[k], 0.0), 1.0)
            point = a + (b - a) * u
            distance = float(np.hypot(*(position[:2] - point[:2])))
            if distance < best_distance - 1e-12:
                tangent = math.atan2(b[1] - a[1], b[0] - a[0])
                n = np.array([-math.sin(tangent), math.cos(tangent)])
                cross = float(n @ (position[:2] - point[:2]))
                along_total = float(self.segment_starts_m[k]) + u * float(self.segment_lengths_m[k])
                best = PathPoint(point, tangent, cross, along_total, 0.0, k, False)
                best_distance = distance
        return best


class Circle(Path):
    """A circle of ``radius_m`` about ``centre_m`` ((x, y) or (x, y, z) world [m]; the path's z is the
    centre's), followed counter-clockwise (``direction`` +1, seen from above) or clockwise (-1).
    ``start_angle_rad`` is the angle of the along-track origin about the centre (from world +x)."""

    def __init__(self, centre_m, radius_m: float, direction: int = 1, start_angle_rad: float = 0.0) -> None:
        self.centre_m = _point3(centre_m, "circle centre")
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise ValueError(f"radius_m must be finite and > 0, got {radius_m}")
        if direction not in (1, -1):
            raise ValueError(f"direction must be +1 (counter-clockwise) or -1 (clockwise), got {direction}")
        if not math.isfinite(start_angle_rad):
            raise ValueError(f"start_angle_rad must be finite, got {start_angle_rad}")
        self.radius_m = float(radius_m)
        self.direction = int(direction)
        self.start_angle_rad = float(start_angle_rad)
        self.length_m = math.inf

    def point_at(self, angle_rad: float) -> np.ndarray:
        """The circle's point at ``angle_rad`` about the centre (3,) [m]."""
        return self.centre_m + self.radius_m * np.array([math.cos(angle_rad), math.sin(angle_rad), 0.0])

    def project(self, position_m, segment: int = 0) -> PathPoint:
        """See :meth:`Path.project`; ``segment`` is ignored. At the centre itself (every point is
        closest) the start angle's point is taken."""
        position = _position(position_m)
        r = position[:2] - self.centre_m[:2]
        distance = float(np.hypot(*r))
        theta = math.atan2(r[1], r[0]) if distance > 1e-9 else self.start_angle_rad
        closest = self.point_at(theta)
        tangent = wrap_angle(theta + self.direction * math.pi / 2.0)
        # Left of the direction is the centre for counter-clockwise, the outside for clockwise.
        cross = self.direction * (self.radius_m - distance)
        arc = (self.direction * (theta - self.start_angle_rad)) % (2.0 * math.pi) * self.radius_m
        return PathPoint(closest, tangent, cross, arc, self.direction / self.radius_m, 0, False)


class FigureEight(Path):
    """Two circles of ``radius_m`` touching at ``centre_m`` (the crossing), side by side along the
    direction ``heading_rad``: the robot leaves the crossing along ``heading_rad``, turns one full lap
    counter-clockwise about the first lobe, then one clockwise about the second, and so on. The tangent
    is continuous at the crossing (both circles are tangent to the same line there), the curvature
    changes sign.

    The ``segment`` hint is 2 x lap + phase: the lap count (even: first lobe, odd: second) and whether
    the robot has passed the lobe's far side (phase 1). A lobe is left once its lap is complete (phase 1
    and the arc within ``switch_arc_m`` of a full lap, or past the crossing), so that at the crossing,
    where both lobes are equally close, the robot keeps the lobe it is on."""

    def __init__(self, centre_m, radius_m: float, heading_rad: float = 0.0, switch_arc_m: float = 0.05) -> None:
        centre = _point3(centre_m, "figure-eight centre")
        if not (math.isfinite(radius_m) and radius_m > 0.0):
            raise ValueError(f"radius_m must be finite and > 0, got {radius_m}")
        if not math.isfinite(heading_rad):
            raise ValueError(f"heading_rad must be finite, got {heading_rad}")
        self.centre_m, self.radius_m, self.heading_rad = centre, float(radius_m), float(heading_rad)
        left = np.array([-math.sin(heading_rad), math.cos(heading_rad), 0.0]) * radius_m
        # Leaving the crossing along heading: the first lobe's centre is to the left (counter-clockwise),
        # the second's to the right (clockwise). Each starts its arc at the crossing.
        start_first = math.atan2(-left[1], -left[0])
        self.lobes = (
            Circle(centre + left, radius_m, 1, start_first),
            Circle(centre - left, radius_m, -1, wrap_angle(start_first + math.pi)),
        )
        self.lap_m = 2.0 * math.pi * radius_m
        self.switch_arc_m = float(switch_arc_m)
        self.length_m = math.inf

    def project(self, position_m, segment: int = 0) -> PathPoint:
        """See :meth:`Path.project`: on the lobe of the hint's lap, or the next once that lap is done.
        ``along_track_m`` counts the laps done (lap x 2 pi R plus the arc on the active lobe; negative
        arc just behind a lobe's start)."""
        segment = max(int(segment), 0)
        lap, phase = divmod(segment, 2)
        point = self.lobes[lap % 2].project(position_m)
        arc = point.along_track_m
        if phase == 0 and 0.4 * self.lap_m <= arc <= 0.6 * self.lap_m:
            phase = 1  # the far side of the lobe: the end of the lap is next
        elif phase == 1 and (arc >= self.lap_m - self.switch_arc_m or arc < 0.25 * self.lap_m):
            lap, phase = lap + 1, 0
            point = self.lobes[lap % 2].project(position_m)
            arc = point.along_track_m
        if phase == 0 and arc > 0.6 * self.lap_m:
            arc -= self.lap_m  # behind the start of the lobe (the crossing), not near its end
        return PathPoint(
            point.closest_m,
            point.tangent_rad,
            point.cross_track_m,
            lap * self.lap_m + arc,
            point.curvature_1pm,
            2 * lap + phase,
            False,
        )
