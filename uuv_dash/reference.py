"""Reference trajectories: eta_d(t), eta_d_dot(t) and the body-frame feed-forward nu_d(t).

Every reference is vectorised over time, so the MPC can sample its whole horizon in one call
(``window``) and the 3D view can draw the whole path (``path``). Headings are not wrapped
(the spiral's psi_d grows as omega t); errors are wrapped where they are formed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uuv_dash.config import (
    LawnmowerReference,
    RecordedReference,
    ReferenceConfig,
    SpiralReference,
    WaypointsReference,
)
from uuv_dash.trajectory import Trajectory, load_trajectory, resolve
from uuv_dash.vehicle import rotate

Array = np.ndarray
GRID_BLOCK = 64
"""Steps per block of ``Reference.sample_grid``."""


@dataclass(frozen=True)
class RefWindow:
    """Reference at times ``t`` (n,): ``eta`` (n, 4), ``eta_dot`` (n, 4), ``nu`` (n, 4)."""

    t: Array
    eta: Array
    eta_dot: Array
    nu: Array


def body_velocity(eta: Array, eta_dot: Array) -> Array:
    """nu_d = J(psi_d)^T eta_d_dot, row-wise for shapes (n, 4)."""
    nu = eta_dot.copy()  # heave and yaw rates are the same in both frames
    nu[:, 0], nu[:, 1] = rotate(np.cos(eta[:, 3]), -np.sin(eta[:, 3]), eta_dot[:, 0],
                                eta_dot[:, 1])
    return nu


class Reference:
    """Base: subclasses give ``_evaluate(t) -> (eta, eta_dot)`` for t of shape (n,)."""

    duration: float | None = None
    """Natural end time (s) of a finite path, or None for an endless one."""
    _grid_key: tuple[int, int, float] | None = None
    _grid: tuple[Array, Array]
    _period_key: tuple[float, float, int] | None = None
    _period: tuple[Array, Array, Array]
    """The last at_period block: eta (64, 4), nu (64, 4) and its times (64,)."""

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        raise NotImplementedError

    def window(self, t: Array) -> RefWindow:
        """The reference at the times ``t`` (n,)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        eta, eta_dot = self._evaluate(t)
        return RefWindow(t, eta, eta_dot, body_velocity(eta, eta_dot))

    def sample(self, t: Array) -> tuple[Array, Array]:
        """(eta, eta_dot), each (n, 4), at the times ``t``, a float array (n,): the window
        without the body-frame velocity, for callers that do not need it (the MPC)."""
        return self._evaluate(t)

    def sample_grid(self, k: int, n: int, dt: float) -> tuple[Array, Array]:
        """(eta, eta_dot), each (n + 1, 4), at the grid times (k, ..., k + n) dt, k >= 0.

        What a controller of period ``dt`` needs at every step: the grid is evaluated in blocks
        of ``GRID_BLOCK`` steps, and the last block is kept, so a run pays one evaluation per
        block instead of one per step. A block is always evaluated on the same times, so the
        values do not depend on which steps were asked for before. Returns read-only views.
        """
        b = k // GRID_BLOCK
        key = (b, n, dt)
        if self._grid_key != key:
            times = dt * np.arange(b * GRID_BLOCK, (b + 1) * GRID_BLOCK + n, dtype=float)
            eta, eta_dot = self._evaluate(times)
            eta.setflags(write=False)
            eta_dot.setflags(write=False)
            self._grid_key, self._grid = key, (eta, eta_dot)
        i = k - b * GRID_BLOCK
        eta, eta_dot = self._grid
        return eta[i:i + n + 1], eta_dot[i:i + n + 1]

    def horizon(self, t0: float, dt: float, n: int) -> RefWindow:
        """Samples at t0, t0 + dt, ..., t0 + n dt (n + 1 rows): what the MPC predicts against."""
        return self.window(t0 + dt * np.arange(n + 1))

    def at_period(self, t0: float, period: float, k: int) -> tuple[Array, Array]:
        """(eta_d, nu_d), each (4,), at t = t0 + k period (s): what :meth:`at` gives there.

        The simulator's record of period k needs the reference at its end time; evaluated one
        time per call, numpy's fixed cost is most of a step's Python. Here ``GRID_BLOCK``
        periods are evaluated in one call and the last block kept (as :meth:`sample_grid`).
        The block's times are t0 + j period formed as the simulator forms its clock (one
        product, one sum), and every ``_evaluate`` is elementwise, so the rows are the floats
        :meth:`at` gives at those times. Returns copies (a record owns its rows).
        """
        eta, nu, i = self.period_block(t0, period, k)
        return eta[i].copy(), nu[i].copy()

    def period_block(self, t0: float, period: float, k: int) -> tuple[Array, Array, int]:
        """:meth:`at_period`'s block and the row of k in it: (eta_d (64, 4), nu_d (64, 4), i),
        the arrays kept (not copies: read them, do not write them)."""
        b = k // GRID_BLOCK
        key = (t0, period, b)
        if self._period_key != key:
            times = t0 + np.arange(b * GRID_BLOCK, (b + 1) * GRID_BLOCK, dtype=float) * period
            eta, eta_dot = self._evaluate(times)
            self._period_key = key
            self._period = (eta, body_velocity(eta, eta_dot), times)
        return self._period[0], self._period[1], k - b * GRID_BLOCK

    def pose_at(self, t: float) -> tuple[Array, Array]:
        """(eta_d, nu_d), each (4,), at one time t (s): ``at(t)``'s, from the last
        :meth:`at_period` block when t is one of its times (a controller at the start of a
        period asks for the time the previous record did), else evaluated."""
        if self._period_key is not None:
            eta, nu, times = self._period
            i = int(np.searchsorted(times, t))
            if i < len(times) and times[i] == t:
                return eta[i].copy(), nu[i].copy()
        eta_d, _, nu_d = self.at(t)
        return eta_d, nu_d

    def at(self, t: float) -> tuple[Array, Array, Array]:
        """(eta_d, eta_d_dot, nu_d), each (4,), at one time (the same values as a window row)."""
        eta, eta_dot = self._evaluate(np.array([t], dtype=float))
        return eta[0], eta_dot[0], body_velocity(eta, eta_dot)[0]

    def path(self, t_end: float, n: int = 600) -> Array:
        """Positions (n, 3) from t = 0 to ``t_end`` for drawing."""
        return self._evaluate(np.linspace(0.0, t_end, n))[0][:, :3]


class Spiral(Reference):
    """Helix of the paper (Sec. IV.1): heading along the tangent, constant body velocity."""

    def __init__(self, cfg: SpiralReference) -> None:
        self.cfg = cfg
        self._offset = np.array([*cfg.center, np.pi if cfg.omega < 0 else 0.0])
        self._rate = np.array([0.0, 0.0, cfg.climb_rate, cfg.omega])

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        c = self.cfg
        w, rad = c.omega, c.radius
        ph = w * t
        sin, cos = np.sin(ph), np.cos(ph)
        # The terms linear in t in one broadcast, the circle added per column: numpy's fixed
        # cost per call is most of the time at MPC sizes, so the fewer calls the better.
        eta = self._offset + t[:, None] * self._rate  # (cx, cy, cz + climb t, psi_0 + w t)
        eta[:, 0] += rad * sin
        eta[:, 1] -= rad * cos
        eta_dot = np.empty((len(t), 4))
        eta_dot[:] = self._rate  # (., ., climb, w)
        eta_dot[:, 0] = rad * w * cos
        eta_dot[:, 1] = rad * w * sin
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
        # Per segment, laid out so that a sample's eta and eta_dot are slices of its row:
        # start time, duration, start pose (x, y, z, psi), rate (x, y, z, psi = 0).
        n = len(seg)
        self._segments = np.column_stack([self.t_knots[:-1], self.seg_time, self.points[:-1],
                                          self.seg_heading, self.seg_vel, np.zeros(n)])

    @classmethod
    def from_config(cls, cfg: WaypointsReference) -> Waypoints:
        return cls(np.array(cfg.points), np.array(cfg.speeds), cfg.heading_mode, cfg.heading)

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        # The segment of each sample: the number of inner knots at or before it, which is the
        # clipped searchsorted(t_knots) - 1 in one call. One gather of the segment rows then,
        # as numpy's cost per call is most of the time here.
        seg = self._segments[np.searchsorted(self.t_knots[1:-1], t, side="right")]
        tau = np.minimum(np.maximum(t - seg[:, 0], 0.0), seg[:, 1])  # time into the segment
        eta = seg[:, 2:6].copy()
        eta[:, :3] += seg[:, 6:9] * tau[:, None]
        eta_dot = np.where((t < self.duration)[:, None], seg[:, 6:10], 0.0)
        return eta, eta_dot


class Recorded(Reference):
    """A logged trajectory (``uuv_dash.trajectory``): the cubic Hermite curve through its
    samples with their rates, so pose and rate agree between samples; before its first
    sample and after its last it holds the end pose at rest."""

    def __init__(self, traj: Trajectory) -> None:
        self.traj = traj
        self.duration = float(traj.t[-1])

    def _evaluate(self, t: Array) -> tuple[Array, Array]:
        tr = self.traj
        knots = tr.t
        i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(knots) - 2)
        h = (knots[i + 1] - knots[i])[:, None]
        s = np.clip((t[:, None] - knots[i][:, None]) / h, 0.0, 1.0)
        p0, p1 = tr.eta[i], tr.eta[i + 1]
        m0, m1 = tr.eta_dot[i] * h, tr.eta_dot[i + 1] * h
        s2, s3 = s * s, s * s * s
        eta = ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0
               + (3 * s2 - 2 * s3) * p1 + (s3 - s2) * m1)
        eta_dot = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0
                   + (6 * s - 6 * s2) * p1 + (3 * s2 - 2 * s) * m1) / h
        outside = (t < knots[0]) | (t > knots[-1])
        eta_dot[outside] = 0.0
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
    if isinstance(cfg, RecordedReference):
        return Recorded(load_trajectory(resolve(cfg.path)))
    raise TypeError(f"unknown reference {cfg!r}")
