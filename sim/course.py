"""An endless course: the migration direction steered round a closed loop (an addition).

SwarmLab has no such thing: its migration direction ``u_ref`` is fixed (or set by the GUI's
knob), so a migrating swarm leaves any finite forest after ``width / v_ref`` seconds. The
course keeps a swarm in its obstacle field for as long as it runs, for classroom demos,
without touching SwarmLab's laws: every step it replaces the ``u_ref`` that the laws read in
mode ``"migration"`` by a unit vector computed from the swarm's centroid, and nothing else.
Off by default (``course.enabled = false``), and then nothing at all changes.

Frames and units: NED (x north, y east, z down), metres. The loop lives in the horizontal
plane, given as (north, east) points; the direction it gives is horizontal (down component 0),
so the altitude is left to the swarm's own laws.

The rule, "pure pursuit" of a carrot running round the loop:

1. the loop: the closed polygon through ``course.waypoints`` (north, east) [m], in order and
   back to the first, or, with no waypoints, the map's square (``map.bl_corner``,
   ``map.width``) inset by ``course.inset`` [m], flown anticlockwise seen from above (corners
   south-east, north-east, north-west, south-west); every corner is rounded by a circular
   arc of radius ``course.corner_radius`` [m] (smaller where the sides are too short);
2. c: the centroid of the agents' horizontal positions (north, east) [m];
3. s: the arc length along the loop of the loop's point closest to c;
4. the carrot g: the point of the loop at arc length s + ``course.lookahead`` [m] (modulo the
   loop's length);
5. u_ref = ((g - c) / |g - c|, 0).

The rule is stateless (a function of the configuration and the positions), so anyone holding
both, such as the live viewer drawing the migration arrow, gets the same direction. A swarm off
the loop heads back to it at an angle set by its distance and the lookahead; on the loop it
flies along it and turns smoothly at the rounded corners. The carrot moves continuously with
c as long as the closest point does: anywhere outside a convex loop, and inside it within the
corner radius of the loop (and within half of its narrowest width).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numba
import numpy as np
import numpy.typing as npt

from sim._params import FrozenModel, param

FloatArray = npt.NDArray[np.float64]


class MapSquare(Protocol):
    """The map's square, all a course reads of the ``map`` section (``sim.config.MapParams``
    is one)."""

    @property
    def bl_corner(self) -> tuple[float, float]: ...
    @property
    def width(self) -> float: ...


class CourseParams(FrozenModel):
    """An endless course round a closed loop (an addition to SwarmLab; see ``sim.course``).

    When enabled, the migration direction ``swarm.u_ref`` that the law reads is replaced every
    step by the horizontal direction from the swarm's centroid to a point running
    ``lookahead`` ahead of it along the loop. Needs ``swarm.mode = "migration"``.
    """

    enabled: bool = param(
        False,
        "Endless course: steer the migration direction round a closed loop",
        title="Endless course",
    )
    waypoints: list[tuple[float, float]] = param(
        [],
        "Corners of the closed loop (north, east), flown in order (empty: the map's square "
        "inset by 'inset')",
        title="Course waypoints",
        unit="m",
    )
    inset: float = param(
        100.0,
        "Loop without waypoints: distance from the map's edges",
        title="Course inset",
        unit="m",
        ge=0,
    )
    corner_radius: float = param(
        60.0,
        "Radius of the arcs that round the loop's corners (0: sharp corners)",
        title="Course corner radius",
        unit="m",
        ge=0,
    )
    lookahead: float = param(
        50.0,
        "Pure pursuit: distance along the loop from the point closest to the swarm's centroid "
        "to the point it flies toward",
        title="Course lookahead",
        unit="m",
        gt=0,
    )

    def problem(self, map_params: MapSquare) -> str | None:
        """Why this course cannot be flown on ``map_params`` (None when it can)."""
        if not self.enabled:
            return None
        if self.waypoints:
            points = np.asarray(self.waypoints, dtype=np.float64)
            if not np.isfinite(points).all():
                return "course.waypoints: components must be finite numbers"
            if len(points) < 3:
                return "course.waypoints: a loop needs at least 3 waypoints"
            step = np.roll(points, -1, axis=0) - points
            if np.any(np.hypot(step[:, 0], step[:, 1]) == 0.0):
                return "course.waypoints: two consecutive waypoints coincide"
        elif 2.0 * self.inset >= map_params.width:
            return (
                f"course.inset: {self.inset} m leaves no loop inside a map {map_params.width} m "
                "wide (needs inset < width / 2)"
            )
        return None


def course_corners(course: CourseParams, map_params: MapSquare) -> FloatArray:
    """(M, 2) corners (north, east) [m] of the loop, in flying order (before rounding)."""
    if course.waypoints:
        return np.asarray(course.waypoints, dtype=np.float64)
    south, west = (float(c) + course.inset for c in map_params.bl_corner)
    north, east = (float(c) + map_params.width - course.inset for c in map_params.bl_corner)
    # south-east, north-east, north-west, south-west: anticlockwise seen from above
    return np.array([[south, east], [north, east], [north, west], [south, west]])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


@dataclass(frozen=True)
class Loop:
    """A closed loop of straight sides and circular corner arcs, (north, east) [m].

    Piece k is the arc of corner k (from ``arc_start[k]`` to ``arc_end[k]`` round ``centre[k]``,
    radius ``radius[k]``, turning ``turn[k]`` radians, positive from north toward east), then
    the side from ``arc_end[k]`` to ``arc_start[k + 1]``. ``start[2k]`` and ``start[2k + 1]``
    are the arc lengths where arc k and side k begin; ``length`` is the loop's length.
    """

    arc_start: FloatArray
    arc_end: FloatArray
    centre: FloatArray
    radius: FloatArray
    turn: FloatArray
    start: FloatArray
    length: float

    @classmethod
    def rounded(cls, corners: FloatArray, corner_radius: float) -> Loop:
        """The polygon ``corners`` (M, 2) with each corner rounded by an arc of
        ``corner_radius`` [m], smaller where a side is too short for both of its arcs."""
        corners = np.asarray(corners, dtype=np.float64)
        side_in = corners - np.roll(corners, 1, axis=0)  # into corner k
        side_out = np.roll(side_in, -1, axis=0)  # out of corner k
        len_in = np.hypot(side_in[:, 0], side_in[:, 1])
        len_out = np.roll(len_in, -1)
        d_in = side_in / len_in[:, None]
        d_out = side_out / len_out[:, None]
        turn = np.arctan2(_cross(d_in, d_out), (d_in * d_out).sum(axis=1))
        half = np.tan(np.abs(turn) / 2.0)
        # an arc's tangent length is r tan(|turn|/2); both arcs of a side must fit on it
        room = np.minimum(len_in, len_out) / 2.0
        with np.errstate(divide="ignore"):
            radius = np.where(half > 1e-12, np.minimum(corner_radius, room / half), 0.0)
        tangent = radius * half
        arc_start = corners - tangent[:, None] * d_in
        arc_end = corners + tangent[:, None] * d_out
        normal = np.stack([-d_in[:, 1], d_in[:, 0]], axis=1)  # d_in turned toward the east by 90°
        centre = arc_start + (np.sign(turn) * radius)[:, None] * normal
        arc_len = radius * np.abs(turn)
        side_len = np.hypot(*(np.roll(arc_start, -1, axis=0) - arc_end).T)
        pieces = np.stack([arc_len, side_len], axis=1).ravel()
        start = np.concatenate([[0.0], np.cumsum(pieces)[:-1]])
        return cls(arc_start, arc_end, centre, radius, turn, start, float(pieces.sum()))

    def closest(self, point: npt.ArrayLike) -> tuple[float, FloatArray]:
        """(arc length [m], point (north, east) [m]) of the loop's point closest to ``point``
        (the first piece on a tie)."""
        c = np.asarray(point, dtype=np.float64)
        s, n, e = _closest(
            float(c[0]),
            float(c[1]),
            self.arc_start,
            self.arc_end,
            self.centre,
            self.radius,
            self.turn,
            self.start,
        )
        return s, np.array([n, e])

    def point_at(self, s: float) -> FloatArray:
        """The loop's point (north, east) [m] at arc length ``s`` [m] (taken modulo the
        length)."""
        s = math.fmod(s, self.length)
        if s < 0:
            s += self.length
        i = min(int(np.searchsorted(self.start, s, side="right")) - 1, len(self.start) - 1)
        k, offset = divmod(i, 2)[0], s - float(self.start[i])
        if i % 2 == 0:  # arc of corner k
            if self.radius[k] == 0:
                return self.arc_start[k].copy()
            angle = math.copysign(offset / self.radius[k], self.turn[k])
            return self.centre[k] + _rotate(self.arc_start[k] - self.centre[k], angle)
        a = self.arc_end[k]
        b = self.arc_start[(k + 1) % len(self.arc_start)]
        span = math.hypot(*(b - a))
        return a + (b - a) * (offset / span if span > 0 else 0.0)

    def polyline(self, spacing: float = 5.0) -> FloatArray:
        """(K, 2) points (north, east) [m] about ``spacing`` apart round the loop, closed (the
        last equals the first): for drawing."""
        n = max(math.ceil(self.length / spacing), 3)
        return np.array([self.point_at(s) for s in np.linspace(0.0, self.length, n + 1)])


def _rotate(vectors: FloatArray, angle: npt.ArrayLike) -> FloatArray:
    """``vectors`` (..., 2) turned by ``angle`` [rad] (positive from north toward east)."""
    cos, sin = np.cos(angle), np.sin(angle)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([cos * x - sin * y, sin * x + cos * y], axis=-1)


def course_loop(course: CourseParams, map_params: MapSquare) -> Loop:
    """The rounded loop of ``course`` on ``map_params``."""
    return Loop.rounded(course_corners(course, map_params), course.corner_radius)


def carrot(loop: Loop, centre: npt.ArrayLike, lookahead: float) -> FloatArray:
    """The point (north, east) [m] that a swarm centred at ``centre`` (north, east) [m] flies
    toward: ``lookahead`` [m] along ``loop`` from the loop's point closest to ``centre``."""
    s, _ = loop.closest(centre)
    return loop.point_at(s + lookahead)


def course_direction(
    course: CourseParams, map_params: MapSquare, pos: FloatArray, loop: Loop | None = None
) -> tuple[float, float, float]:
    """The migration direction u_ref (unit, NED, horizontal) for agents at ``pos`` (N, 3) NED
    [m]: from their centroid toward the :func:`carrot`. ``loop``: the course's loop if already
    built (``course_loop``), to save rebuilding it."""
    if loop is None:
        loop = course_loop(course, map_params)
    centre = pos[:, :2].mean(axis=0)
    aim = carrot(loop, centre, course.lookahead) - centre
    norm = math.hypot(aim[0], aim[1])
    if norm < 1e-9:  # on the carrot (a loop crossing itself): fly along the loop
        s, _ = loop.closest(centre)
        aim = loop.point_at(s + 1.0) - loop.point_at(s)
        norm = math.hypot(aim[0], aim[1])
    return (float(aim[0] / norm), float(aim[1] / norm), 0.0)


@numba.njit(cache=True)
def _closest(
    cn: float,
    ce: float,
    arc_start: FloatArray,
    arc_end: FloatArray,
    centre: FloatArray,
    radius: FloatArray,
    turn: FloatArray,
    start: FloatArray,
) -> tuple[float, float, float]:
    """(arc length, north, east) of the point of the loop (see :class:`Loop`) closest to
    (cn, ce); a loop over the loop's pieces, not over agents."""
    m = arc_start.shape[0]
    best, best_s, best_n, best_e = np.inf, 0.0, 0.0, 0.0
    for k in range(m):
        # arc of corner k: the radial projection if it falls inside the arc, else an end
        sn, se = arc_start[k, 0], arc_start[k, 1]
        qn, qe, along = sn, se, 0.0
        if radius[k] > 0.0:
            on, oe = centre[k, 0], centre[k, 1]
            rn, re = sn - on, se - oe
            vn, ve = cn - on, ce - oe
            angle = math.copysign(1.0, turn[k]) * math.atan2(rn * ve - re * vn, rn * vn + re * ve)
            sweep = abs(turn[k])
            norm = math.hypot(vn, ve)
            if 0.0 <= angle <= sweep and norm > 0.0:
                qn, qe = on + radius[k] * vn / norm, oe + radius[k] * ve / norm
                along = radius[k] * angle
            elif (arc_end[k, 0] - cn) ** 2 + (arc_end[k, 1] - ce) ** 2 < (sn - cn) ** 2 + (
                se - ce
            ) ** 2:
                qn, qe, along = arc_end[k, 0], arc_end[k, 1], radius[k] * sweep
        gap = math.hypot(qn - cn, qe - ce)
        if gap < best:
            best, best_s, best_n, best_e = gap, start[2 * k] + along, qn, qe
        # side k: from the end of arc k to the start of arc k + 1
        an, ae = arc_end[k, 0], arc_end[k, 1]
        dn, de = arc_start[(k + 1) % m, 0] - an, arc_start[(k + 1) % m, 1] - ae
        length_sq = dn * dn + de * de
        t = 0.0
        if length_sq > 0.0:
            t = min(max(((cn - an) * dn + (ce - ae) * de) / length_sq, 0.0), 1.0)
        qn, qe = an + t * dn, ae + t * de
        gap = math.hypot(qn - cn, qe - ce)
        if gap < best:
            best, best_s, best_n, best_e = gap, start[2 * k + 1] + t * math.sqrt(length_sq), qn, qe
    return best_s, best_n, best_e
