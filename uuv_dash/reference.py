"""Reference trajectories: eta_d(t), eta_d_dot(t) and the body-frame feed-forward nu_d(t).

Every reference is vectorised over time, so the MPC can sample its whole horizon in one call
(``window``) and the 3D view can draw the whole path (``path``). Headings are not wrapped
(the spiral's psi_d grows as omega t); errors are wrapped where they are formed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uuv_dash.config import LawnmowerReference, ReferenceConfig, SpiralReference, WaypointsReference

Array = np.ndarray


@dataclass(frozen=True)
class RefWindow:
    """Reference at times ``t`` (n,): ``eta`` (n, 4), ``eta_dot`` (n, 4), ``nu`` (n, 4)."""

    t: Array
    eta: Array
    eta_dot: Array
    nu: Array


def body_velocity(eta: Array, eta_dot: Array) -> Array:
    """nu_d = J(psi_d)^T eta_d_dot, row-wise for shapes (n, 4)."""
    c, s = np.cos(eta[:, 3]), np.sin(eta[:, 3])
    return np.column_stack([c * eta_dot[:, 0] + s * eta_dot[:, 1],
                            -s * eta_dot[:, 0] + c * eta_dot[:, 1], eta_dot[:, 2], eta_dot[:, 3]])


class Reference:
    """Base: subclasses give ``_evaluate(t) -> (eta, eta_dot)`` for t of shape (n,)."""

    duration: float | None = None
    """Natural end time (s) of a finite path, or None for an endless one."""

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        raise NotImplementedError

    def window(self, t: Array) -> RefWindow:
        """The reference at the times ``t`` (n,)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        eta, eta_dot = self._evaluate(t)
        return RefWindow(t, eta, eta_dot, body_velocity(eta, eta_dot))

    def horizon(self, t0: float, dt: float, n: int) -> RefWindow:
        """Samples at t0, t0 + dt, ..., t0 + n dt (n + 1 rows): what the MPC predicts against."""
        return self.window(t0 + dt * np.arange(n + 1))

    def at(self, t: float) -> tuple[Array, Array, Array]:
        """(eta_d, eta_d_dot, nu_d), each (4,), at one time."""
        w = self.window(np.array([t]))
        return w.eta[0], w.eta_dot[0], w.nu[0]

    def path(self, t_end: float, n: int = 600) -> Array:
        """Positions (n, 3) from t = 0 to ``t_end`` for drawing."""
        return self._evaluate(np.linspace(0.0, t_end, n))[0][:, :3]


class Spiral(Reference):
    """Helix of the paper (Sec. IV.1): heading along the tangent, constant body velocity."""

    def __init__(self, cfg: SpiralReference) -> None:
        self.cfg = cfg

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        c = self.cfg
        w, rad = c.omega, c.radius
        ph = w * t
        eta = np.column_stack([c.center[0] + rad * np.sin(ph), c.center[1] - rad * np.cos(ph),
                               c.center[2] + c.climb_rate * t,
                               ph + (np.pi if w < 0 else 0.0)])
        eta_dot = np.column_stack([rad * w * np.cos(ph), rad * w * np.sin(ph),
                                   np.full_like(t, c.climb_rate), np.full_like(t, w)])
        return eta, eta_dot


class Waypoints(Reference):
    """Piecewise-linear path at constant speed per segment; holds the last point at the end.

    With ``heading_mode == "path"`` psi_d is the segment's horizontal direction, so it jumps at a
    corner (with psi_d_dot = 0 between corners), exactly like the paper's polyline.
    """

    def __init__(self, points: Array, speeds: Array, heading_mode: str = "path",
                 heading: float = 0.0) -> None:
        self.points = np.asarray(points, dtype=float)
        seg = np.diff(self.points, axis=0)
        length = np.linalg.norm(seg, axis=1)
        speeds = np.broadcast_to(np.asarray(speeds, dtype=float), length.shape)
        self.seg_time = length / speeds
        self.t_knots = np.concatenate([[0.0], np.cumsum(self.seg_time)])
        self.seg_vel = seg / self.seg_time[:, None]
        if heading_mode == "path":
            raw = np.arctan2(seg[:, 1], seg[:, 0])
            vertical = np.hypot(seg[:, 0], seg[:, 1]) < 1e-12
            # A purely vertical segment keeps the heading it had; unwrap avoids 2 pi turns.
            for i in np.flatnonzero(vertical):
                raw[i] = raw[i - 1] if i > 0 else 0.0
            self.seg_heading = np.unwrap(raw)
        else:
            self.seg_heading = np.full(len(seg), heading)
        self.duration = float(self.t_knots[-1])

    @classmethod
    def from_config(cls, cfg: WaypointsReference) -> Waypoints:
        return cls(np.array(cfg.points), np.array(cfg.speeds), cfg.heading_mode, cfg.heading)

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        n_seg = len(self.seg_time)
        i = np.clip(np.searchsorted(self.t_knots, t, side="right") - 1, 0, n_seg - 1)
        tau = np.clip(t - self.t_knots[i], 0.0, self.seg_time[i])
        pos = self.points[i] + self.seg_vel[i] * tau[:, None]
        moving = (t < self.duration)[:, None]
        vel = np.where(moving, self.seg_vel[i], 0.0)
        eta = np.column_stack([pos, self.seg_heading[i]])
        eta_dot = np.column_stack([vel, np.zeros_like(t)])
        return eta, eta_dot


def lawnmower_points(cfg: LawnmowerReference) -> Array:
    """Corner points (2 lanes, 3) of a survey pattern starting at ``origin`` along +x."""
    pts = []
    for lane in range(cfg.lanes):
        y = cfg.origin[1] + lane * cfg.lane_spacing
        x0, x1 = cfg.origin[0], cfg.origin[0] + cfg.lane_length
        a, b = (x0, x1) if lane % 2 == 0 else (x1, x0)
        pts += [(a, y, cfg.origin[2]), (b, y, cfg.origin[2])]
    return np.array(pts)


def make_reference(cfg: ReferenceConfig) -> Reference:
    """The reference object of a config section."""
    if isinstance(cfg, SpiralReference):
        return Spiral(cfg)
    if isinstance(cfg, WaypointsReference):
        return Waypoints.from_config(cfg)
    if isinstance(cfg, LawnmowerReference):
        return Waypoints(lawnmower_points(cfg), np.array([cfg.speed]))
    raise TypeError(f"unknown reference {cfg!r}")
