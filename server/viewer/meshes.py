"""Small triangle meshes drawn once per instance: drone markers, quadcopter bodies, obstacles.

Every mesh is returned as ``(vertices (V, 3) float32, faces (F, 3) uint32)`` in the viewer's
ENU frame (see ``frames``), with unit size so that batched scales give metres.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from server.viewer.frames import ned_to_viewer

Mesh = tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]


def _mesh(vertices: list[tuple[float, float, float]], faces: list[tuple[int, int, int]]) -> Mesh:
    return np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.uint32)


def dart() -> Mesh:
    """A point-mass marker 1 m long pointing along +x (the direction of flight)."""
    vertices = [(0.6, 0, 0), (-0.4, 0.45, 0), (-0.4, -0.45, 0), (-0.25, 0, 0.3), (-0.25, 0, -0.3)]
    faces = [(0, 3, 1), (0, 2, 3), (0, 1, 4), (0, 4, 2), (1, 3, 2), (1, 2, 4)]
    return _mesh(vertices, faces)


def quadcopter() -> Mesh:
    """An X-shaped quadcopter body, arms 1 m from the centre, in body axes mapped to ENU.

    Built in forward-right-down body axes (SwarmLab's drone mesh: arms at +-45 deg, a longer
    nose so the heading shows), then mapped with ``ned_to_viewer`` so that a body-to-NED
    attitude converted by ``frames.ned_quaternion_to_viewer`` orients it.
    """
    vertices: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    width, thick = 0.08, 0.06
    for angle in (45.0, 135.0, 225.0, 315.0):
        a = np.radians(angle)
        along = np.array([np.cos(a), np.sin(a), 0.0])
        side = np.array([-np.sin(a), np.cos(a), 0.0]) * width
        tip = along * (1.2 if angle in (45.0, 315.0) else 1.0)
        base = len(vertices)
        for z in (-thick, thick):
            for p in (side, -side, tip - side, tip + side):
                vertices.append((float(p[0]), float(p[1]), float(p[2] + z)))
        quads = [(0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
        for a0, b, c, d in quads:
            faces += [(base + a0, base + b, base + c), (base + a0, base + c, base + d)]
    return _mesh([tuple(v) for v in ned_to_viewer(np.array(vertices))], faces)


def _box(low: tuple[float, float, float], high: tuple[float, float, float], base: int) -> Mesh:
    """An axis-aligned box from corner ``low`` to ``high``; face indices start at ``base``."""
    (x0, y0, z0), (x1, y1, z1) = low, high
    vertices = [(x, y, z) for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [(base + a, base + b, base + c) for a, b, c, d in quads]
    faces += [(base + a, base + c, base + d) for a, b, c, d in quads]
    return _mesh(vertices, faces)


def fixed_wing() -> Mesh:
    """A fixed-wing body (fuselage, wing, tailplane, fin), span 2 m, in body axes mapped to ENU.

    Built in forward-right-down body axes like :func:`quadcopter`, so the same attitude
    conversion orients it.
    """
    parts = [
        ((-0.9, -0.06, -0.06), (0.7, 0.06, 0.06)),  # fuselage, nose forward
        ((-0.15, -1.0, -0.015), (0.12, 1.0, 0.015)),  # wing
        ((-0.9, -0.35, -0.01), (-0.72, 0.35, 0.01)),  # tailplane
        ((-0.9, -0.01, -0.35), (-0.7, 0.01, 0.0)),  # fin, up is -z
    ]
    vertices: list[npt.NDArray[np.float32]] = []
    faces: list[npt.NDArray[np.uint32]] = []
    for low, high in parts:
        v, f = _box(low, high, 8 * len(vertices))
        vertices.append(v)
        faces.append(f)
    body = ned_to_viewer(np.concatenate(vertices)).astype(np.float32)
    return body, np.concatenate(faces)


def unit_box() -> Mesh:
    """A box of half-width 1 and height 1 standing on z = 0."""
    return _box((-1.0, -1.0, 0.0), (1.0, 1.0, 1.0), 0)


def unit_cylinder(segments: int = 24) -> Mesh:
    """A closed cylinder of radius 1 and height 1 standing on z = 0."""
    angles = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    vertices = [(x, y, 0.0) for x, y in ring] + [(x, y, 1.0) for x, y in ring]
    vertices += [(0.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
    bottom, top = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [(i, j, segments + j), (i, segments + j, segments + i)]
        faces += [(bottom, j, i), (top, segments + i, segments + j)]
    return _mesh(vertices, faces)


def unit_sphere(subdivisions: int = 2) -> Mesh:
    """An icosphere of radius 1 centred on the origin."""
    t = (1.0 + 5**0.5) / 2
    verts = [
        (-1, t, 0),
        (1, t, 0),
        (-1, -t, 0),
        (1, -t, 0),
        (0, -1, t),
        (0, 1, t),
        (0, -1, -t),
        (0, 1, -t),
        (t, 0, -1),
        (t, 0, 1),
        (-t, 0, -1),
        (-t, 0, 1),
    ]
    faces = [
        (0, 11, 5),
        (0, 5, 1),
        (0, 1, 7),
        (0, 7, 10),
        (0, 10, 11),
        (1, 5, 9),
        (5, 11, 4),
        (11, 10, 2),
        (10, 7, 6),
        (7, 1, 8),
        (3, 9, 4),
        (3, 4, 2),
        (3, 2, 6),
        (3, 6, 8),
        (3, 8, 9),
        (4, 9, 5),
        (2, 4, 11),
        (6, 2, 10),
        (8, 6, 7),
        (9, 8, 1),
    ]
    points = [np.array(v, dtype=float) / np.linalg.norm(v) for v in verts]
    cache: dict[tuple[int, int], int] = {}  # edge midpoints (old edges never come back)

    def middle(a: int, b: int) -> int:
        key = (min(a, b), max(a, b))
        if key not in cache:
            mid = points[a] + points[b]
            points.append(mid / np.linalg.norm(mid))
            cache[key] = len(points) - 1
        return cache[key]

    for _ in range(subdivisions):
        refined = []
        for a, b, c in faces:
            ab, bc, ca = middle(a, b), middle(b, c), middle(c, a)
            refined += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = refined
    return _mesh([tuple(p) for p in points], faces)
