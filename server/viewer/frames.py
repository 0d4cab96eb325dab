"""The one conversion between the engine's NED world frame and the viewer's frame.

The engine works in NED (x north, y east, z down). viser draws Z-up; the viewer uses ENU
(x east, y north, z up), so a point (n, e, d) is drawn at (e, n, -d). The map P: (n, e, d) ->
(e, n, -d) is a proper rotation (180 deg about (1, 1, 0)/sqrt 2), so it maps rotations too:
a body-to-NED quaternion (w, x, y, z) becomes (w, y, x, -z) in the viewer's frame.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def ned_to_viewer(points: npt.ArrayLike) -> FloatArray:
    """(..., 3) NED coordinates [m] to the viewer's ENU frame [m]."""
    p = np.asarray(points, dtype=np.float64)
    return np.stack([p[..., 1], p[..., 0], -p[..., 2]], axis=-1)


def ned_quaternion_to_viewer(wxyz: npt.ArrayLike) -> FloatArray:
    """(..., 4) body-to-NED quaternions (w first) to body-to-viewer quaternions.

    The body mesh's vertices, given in the body's forward-right-down axes, are mapped by
    :func:`ned_to_viewer` as well (see ``meshes.quadcopter``).
    """
    q = np.asarray(wxyz, dtype=np.float64)
    return np.stack([q[..., 0], q[..., 2], q[..., 1], -q[..., 3]], axis=-1)


def heading_quaternions(directions: FloatArray, *, min_norm: float = 1e-6) -> FloatArray:
    """(N, 4) quaternions (w first) turning the mesh's +x axis onto each of ``directions``.

    Args:
        directions: (N, 3) vectors in the viewer's frame (e.g. velocities); vectors shorter
            than ``min_norm`` give the identity.

    Uses the shortest-arc rotation q = normalise(1 + u.x, x cross u): (1 + u_x, 0, -u_z, u_y);
    for u = -x it turns by 180 deg about z.
    """
    norm = np.linalg.norm(directions, axis=1)
    moving = norm > min_norm
    u = np.zeros_like(directions)
    u[moving] = directions[moving] / norm[moving, None]
    q = np.stack([1.0 + u[:, 0], np.zeros(len(u)), -u[:, 2], u[:, 1]], axis=1)
    backwards = moving & (q[:, 0] < 1e-9)
    q[backwards] = (0.0, 0.0, 0.0, 1.0)
    q[~moving] = (1.0, 0.0, 0.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def euler_to_quaternion(euler: npt.ArrayLike) -> FloatArray:
    """(..., 3) roll, pitch, yaw (phi, theta, psi) [rad], ZYX body-to-NED, to (..., 4) w first."""
    half = np.asarray(euler, dtype=np.float64) / 2
    c, s = np.cos(half), np.sin(half)
    cr, cp, cy = c[..., 0], c[..., 1], c[..., 2]
    sr, sp, sy = s[..., 0], s[..., 1], s[..., 2]
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )
