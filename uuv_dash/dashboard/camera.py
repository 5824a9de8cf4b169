"""Framing the 3D view: a camera that shows the whole reference path and the vehicle.

Pure functions of points in display coordinates (ENU, z up: ``scene.to_display``), so they are
tested without a browser. viser's camera is a perspective camera given by its position, the
point it looks at, the up direction (+z here) and its vertical field of view; the page's
canvas aspect (width / height) sets the horizontal one.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray
VIEW_DIRECTION = np.array([-0.9, -1.3, 0.9]) / np.linalg.norm([-0.9, -1.3, 0.9])
"""From the target towards the camera: behind-left and above, so depth and turns both read."""
UP = np.array([0.0, 0.0, 1.0])
"""The display frame's up (ENU)."""
DEFAULT_FOV = np.radians(50.0)
"""viser's default vertical field of view (used until a page has reported its own)."""
MARGIN = 1.15
"""Extra distance so the path does not touch the edges of the view."""
MIN_RADIUS = 1.0
"""Smallest framed radius (m): a point-sized path is still shown with the vehicle at a size."""


def frame(points: Array, fov: float = DEFAULT_FOV, aspect: float = 1.0,
          direction: Array = VIEW_DIRECTION, centre_on: Array | None = None
          ) -> tuple[Array, Array]:
    """(position, look_at) of a camera that sees every one of ``points``.

    The target is the centre of the bounding box of ``centre_on`` (default: ``points``; the
    dashboard passes the reference path, so the target lies inside the path's box even when
    the vehicle is off the path, e.g. at another depth); the distance is that of a sphere
    around the target holding that whole box and every point (radius ``r``), seen under the
    narrower of the two half-angles of the view, ``r / sin(half angle)``, times
    :data:`MARGIN`: the sphere, and so every point and the whole box, is then inside the view
    whatever the direction.

    Args:
        points: (n, 3) display coordinates (m), n >= 1.
        fov: Vertical field of view (rad).
        aspect: Canvas width / height.
        direction: (3,) from the target towards the camera (normalised here).
        centre_on: (m, 3) display coordinates whose box centre is the target, m >= 1.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    box = pts if centre_on is None else np.asarray(centre_on, dtype=float).reshape(-1, 3)
    lo, hi = box.min(axis=0), box.max(axis=0)
    centre = (lo + hi) / 2.0
    reach = float(np.max(np.linalg.norm(pts - centre, axis=1)))
    radius = max(float(np.linalg.norm(hi - lo)) / 2.0, reach, MIN_RADIUS)
    half_v = fov / 2.0
    half_h = np.arctan(np.tan(half_v) * max(aspect, 1e-3))
    distance = MARGIN * radius / np.sin(min(half_v, half_h))
    d = np.asarray(direction, dtype=float)
    return centre + distance * d / np.linalg.norm(d), centre


def project(points: Array, position: Array, look_at: Array, fov: float, aspect: float,
            up: Array = UP) -> Array:
    """(n, 3) normalised device coordinates of ``points`` for a camera: x and y in [-1, 1]
    are inside the view, and the third column is the depth along the view (> 0: in front)."""
    forward = np.asarray(look_at, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    rel = np.asarray(points, float).reshape(-1, 3) - np.asarray(position, float)
    depth = rel @ forward
    tan_v = np.tan(fov / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (rel @ right) / (depth * tan_v * aspect)
        y = (rel @ true_up) / (depth * tan_v)
    return np.stack([x, y, depth], axis=1)


def fits(points: Array, position: Array, look_at: Array, fov: float, aspect: float) -> bool:
    """True if every point is in front of the camera and inside its view."""
    ndc = project(points, position, look_at, fov, aspect)
    return bool(np.all(ndc[:, 2] > 0) and np.all(np.abs(ndc[:, :2]) <= 1.0))


def box_corners(points: Array) -> Array:
    """(8, 3) corners of the axis-aligned bounding box of ``points``."""
    pts = np.asarray(points, float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                     for i in (0, 1) for j in (0, 1) for k in (0, 1)])
