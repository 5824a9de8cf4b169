"""3D view: nodes created once, then updated in place from a snapshot.

Frames. The model is NED-like (x forward/north, y starboard/east, z down). three.js draws with
z up, so every position is shown in ENU, ``display = (y, x, -z)``: a proper rotation (not a
mirror), so a turn to starboard still looks like one and "deeper" is drawn lower. The vehicle's
body (forward, starboard, down) frame is the node ``/vehicle``; its children are in body
coordinates.

Drawn: the vehicle's hull as a translucent box sized from its data (``vehicles.hull_box``:
the thrusters' extent and the displaced volume), turned by heading, pitch and roll, with a
heading arrow; each of its thrusters as an arrow from its position along its force, scaled by
the demanded normalised thrust and coloured green -> amber -> red as |T| approaches and passes 1
(a dead thruster dark grey, a weakened one faded towards grey by the thrust it has lost); a new
vehicle (a preset or a config of another one) rebuilds the craft; the full reference path
(grey), the travelled trail (blue), the MPC predicted path (orange, dashed, with sample dots),
the current reference point (red); optionally a comparison ghost (purple) with its trail; the
sea surface (z = 0) as a grid of lines; north, east and down arrows at the origin.
"""

from __future__ import annotations

import numpy as np
import viser
import viser.transforms as vtf

from uuv_dash.config import RunConfig, path_meta
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.runner import Snapshot
from uuv_dash.events import efficiency_at
from uuv_dash.vehicles import Vehicle, hull_box

Array = np.ndarray
NED_TO_DISPLAY = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
ARROW_PER_UNIT = 0.5
"""Arrow length at |T| = 1, in hull lengths."""
ARROW_MAX = 1.0
"""Longest thruster arrow, in hull lengths; larger demands are still shown red."""
PREDICTION_POINTS = int(path_meta("mpc.np")["hi"]) + 1
"""Points of the longest prediction, Np + 1 at the schema's largest Np (a buffer of fixed size,
so that the scene node is created once)."""

GREEN, AMBER, RED = np.array([40, 180, 70]), np.array([255, 170, 0]), np.array([220, 30, 30])
DEAD_GREY = np.array([70, 70, 70])
REF_GREY, TRAIL_BLUE = (150, 150, 150), (30, 110, 220)
PRED_ORANGE, GHOST_PURPLE, REF_RED = (255, 120, 0), (150, 80, 200), (230, 20, 20)


def to_display(p: Array) -> Array:
    """Earth-frame (NED) positions (..., 3) -> display (ENU) positions (..., 3)."""
    return np.asarray(p, dtype=float) @ NED_TO_DISPLAY.T


def body_wxyz(psi: float, phi: float = 0.0, theta: float = 0.0) -> Array:
    """Quaternion (4,) of the body (forward, starboard, down) frame in display coordinates,
    for heading ``psi``, roll ``phi`` and pitch ``theta`` (rad; zyx Euler, R = Rz Ry Rx)."""
    c, s = np.cos(psi), np.sin(psi)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    c, s = np.cos(theta), np.sin(theta)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    c, s = np.cos(phi), np.sin(phi)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return vtf.SO3.from_matrix(NED_TO_DISPLAY @ rz @ ry @ rx).wxyz


def thrust_colors(thrust: Array) -> Array:
    """RGB uint8 (n, 3) for normalised thrusts (n,): green below 0.6, amber at 0.85, red >= 1."""
    a = np.abs(np.nan_to_num(np.asarray(thrust, dtype=float), nan=0.0))
    g_to_a = np.clip((a - 0.6) / 0.25, 0.0, 1.0)[:, None]
    a_to_r = np.clip((a - 0.85) / 0.15, 0.0, 1.0)[:, None]
    rgb = GREEN + g_to_a * (AMBER - GREEN)
    rgb = rgb + a_to_r * (RED - rgb)
    return np.round(rgb).astype(np.uint8)


def fault_colors(colors: Array, efficiency: Array) -> Array:
    """Thruster colours (N, 3) uint8 with the faults shown: a dead thruster (efficiency 0)
    dark grey whatever it is asked for, a weakened one faded towards that grey in proportion to
    the thrust it has lost, a healthy one unchanged."""
    e = np.clip(np.nan_to_num(np.asarray(efficiency, dtype=float), nan=1.0), 0.0, 1.0)[:, None]
    rgb = DEAD_GREY + e * (np.asarray(colors, dtype=float) - DEAD_GREY)
    return np.round(rgb).astype(np.uint8)


def thruster_arrows(vehicle: Vehicle, thrust: Array) -> Array:
    """Arrow segments (N, 2, 3) in body coordinates: from each thruster's position along its
    force (its direction, reversed for a negative thrust), |T| * ARROW_PER_UNIT hull lengths
    long (at least 2 % of one, at most ARROW_MAX)."""
    pos = np.array([u.position for u in vehicle.units], dtype=float)
    direction = np.array([u.direction for u in vehicle.units], dtype=float)
    scale = float(hull_box(vehicle)[1][0])
    t = np.nan_to_num(np.asarray(thrust, dtype=float), nan=0.0)
    sign = np.where(t < 0, -1.0, 1.0)
    length = np.clip(np.abs(t) * ARROW_PER_UNIT, 0.02, ARROW_MAX) * sign * scale
    return np.stack([pos, pos + direction * length[:, None]], axis=1)


def polyline_segments(points: Array, capacity: int, dashed: bool = False) -> Array:
    """(capacity, 2, 3) segments through ``points`` (n, 3); unused slots repeat the last point.

    A fixed segment count keeps the message shape constant (no client re-allocation). Dashed
    lines keep every other segment.
    """
    p = np.asarray(points, dtype=np.float32)
    out = np.empty((capacity, 2, 3), dtype=np.float32)
    out[:] = p[-1] if len(p) else 0.0
    seg = np.stack([p[:-1], p[1:]], axis=1) if len(p) > 1 else np.empty((0, 2, 3))
    if dashed:
        seg = seg[::2]
    seg = seg[-capacity:]
    out[: len(seg)] = seg
    return out


SURFACE_HALF_WIDTH, SURFACE_CELL, SURFACE_SECTION = 20.0, 1.0, 5.0
"""The sea-surface grid (m): a 40 m square at z = 0, a line every metre, darker every 5 m."""
CELL_GREY, SECTION_GREY = (200, 200, 200), (140, 140, 140)


def surface_grid(half: float = SURFACE_HALF_WIDTH, cell: float = SURFACE_CELL,
                 section: float = SURFACE_SECTION) -> tuple[Array, Array]:
    """Segments (n, 2, 3) float32 and their colours (n, 2, 3) uint8 of the z = 0 grid.

    Lines, not viser's grid plane: the plane shades every pixel it covers, which in a
    software-rendered page (no GPU: headless browsers, remote desktops) cost a fifth to a
    quarter of each 3D frame, about twice what the same lines cost (docs/performance.md).
    Symmetric about the origin, so the same in model (NED) and display (ENU) coordinates.
    """
    k = np.arange(-round(half / cell), round(half / cell) + 1)  # line number from the origin
    at, zero, end = (k * cell).astype(np.float32), np.zeros(len(k), np.float32), np.float32(half)
    along_x = np.stack([np.stack([zero - end, at, zero], axis=1),
                        np.stack([zero + end, at, zero], axis=1)], axis=1)
    segments = np.concatenate([along_x, along_x[:, :, [1, 0, 2]]])  # and the same along y
    is_section = np.tile(k % round(section / cell) == 0, 2)
    colors = np.where(is_section[:, None, None], np.array(SECTION_GREY, dtype=np.uint8),
                      np.array(CELL_GREY, dtype=np.uint8))
    return segments, np.broadcast_to(colors, segments.shape).astype(np.uint8)


REFERENCE_TOLERANCE = 0.002
"""Largest distance (m) between the sampled reference path and its drawn polyline: a third of
a pixel at the default framing of the paper's spiral."""


def simplify(points: Array, tol: float) -> Array:
    """Indices (m,) of the points (n, 3) a polyline keeps within ``tol`` (m) of all of them.

    Ramer-Douglas-Peucker: the first and last points are kept, then, in every span, the point
    farthest from the chord joining the span's ends, while it lies farther than ``tol``. Corners
    survive; a straight stretch becomes one segment.
    """
    p = np.asarray(points, dtype=float)
    n = len(p)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    spans = [(0, n - 1)]
    while spans:
        a, b = spans.pop()
        if b - a < 2:
            continue
        inner = p[a + 1: b]
        chord = p[b] - p[a]
        length2 = float(chord @ chord)
        # distance to the segment a-b (to the point a where a == b: a closed path)
        u = np.clip((inner - p[a]) @ chord / length2, 0.0, 1.0) if length2 > 0 else 0.0
        d = np.linalg.norm(inner - (p[a] + np.multiply.outer(u, chord)), axis=1)
        k = int(np.argmax(d))
        if d[k] > tol:
            keep[a + 1 + k] = True
            spans += [(a, a + 1 + k), (a + 1 + k, b)]
    return np.flatnonzero(keep)


def path_segments(points: Array, tol: float = REFERENCE_TOLERANCE) -> Array:
    """(m - 1, 2, 3) segments of the polyline through ``points`` (n, 3) that :func:`simplify`
    keeps (at least one segment), with no padding.

    For the reference path, which changes only with the config. Each segment costs every frame
    of the page, drawn or not: with software WebGL, a buffer padded to the longest path
    (4 000 points) held the page at 13 frames/s with the paper's 30 s spiral and plot redraws
    stubbed out, its 599 sampled segments at 20, no reference (and no trail) at 34; the spiral
    drawn within 2 mm takes about a quarter of them. A new size costs one geometry rebuild,
    once per config change.
    """
    kept = np.asarray(points)[simplify(points, tol)]
    return polyline_segments(kept, max(1, len(kept) - 1))


class Trail:
    """A travelled path drawn as fixed-size chunks: finished chunks are never sent again.

    Re-sending a whole long trail at every refresh costs the browser a geometry rebuild of
    thousands of segments each time (with software WebGL that made the page sluggish); here only
    the newest chunk of ``chunk`` segments changes. Chunks whose points have left the history's
    ring are removed, so the node count stays bounded.
    """

    def __init__(self, scene: viser.SceneApi, name: str, color: tuple[int, int, int],
                 thickness: float, chunk: int = 64) -> None:
        self.scene, self.name, self.color = scene, name, color
        self.thickness, self.chunk = thickness, chunk
        self.chunks: dict[int, viser.LineSegmentsHandle] = {}
        self.complete: set[int] = set()
        """Chunks drawn with all their points: never sent again."""
        self.run_id = -1
        self.visible = True

    def _draw(self, k: int, points: Array) -> None:
        segments = polyline_segments(to_display(points), self.chunk)
        handle = self.chunks.get(k)
        if handle is None:
            self.chunks[k] = self.scene.add_line_segments(
                f"{self.name}/{k}", segments, self.color, thickness=self.thickness,
                thickness_units="screen", visible=self.visible)
        else:
            handle.points = segments

    def clear(self) -> None:
        for handle in self.chunks.values():
            handle.remove()
        self.chunks.clear()
        self.complete.clear()

    def set_visible(self, visible: bool) -> None:
        self.visible = visible
        for handle in self.chunks.values():
            handle.visible = visible

    def update(self, trail: Array, total: int, run_id: int) -> None:
        """Draw ``trail`` (n, 3), the newest n of ``total`` positions ever appended (NED)."""
        if run_id != self.run_id:
            self.clear()
            self.run_id = run_id
        n, c = len(trail), self.chunk
        if n < 2:
            return
        first = total - n  # absolute index of trail[0]
        # Chunk k joins absolute points k*c .. (k+1)*c: c segments, neighbours share a point.
        for k in [k for k in self.chunks if (k + 1) * c < first]:
            self.chunks.pop(k).remove()  # its points have left the ring
            self.complete.discard(k)
        for k in range(first // c, (total - 2) // c + 1):
            if k in self.complete:
                continue
            lo, hi = max(k * c, first), min((k + 1) * c, total - 1)
            self._draw(k, trail[lo - first: hi - first + 1])
            if hi == (k + 1) * c:
                self.complete.add(k)


class _Craft:
    """A hull sized from the vehicle's data with a heading arrow (and optionally its thrusters)
    under one body-frame node; :meth:`remove` takes it off the scene (a new vehicle)."""

    def __init__(self, scene: viser.SceneApi, name: str, color: tuple[int, int, int],
                 opacity: float, vehicle: Vehicle, thrusters: bool) -> None:
        centre, size = hull_box(vehicle)
        length = float(size[0])
        self.vehicle, self.size = vehicle, size
        self.frame = scene.add_frame(name, show_axes=False)
        self.parts = [
            scene.add_box(f"{name}/hull", color=color, dimensions=tuple(size), opacity=opacity,
                          position=tuple(centre), cast_shadow=False, receive_shadow=False),
            scene.add_arrows(f"{name}/heading",
                             np.array([[[0.5 * length, 0.0, centre[2]],
                                        [0.85 * length, 0.0, centre[2]]]]),
                             (255, 210, 0), shaft_radius=0.02 * length,
                             head_radius=0.05 * length, head_length=0.1 * length)]
        self.thrusters = None
        if thrusters:
            n = len(vehicle.units)
            self.thrusters = scene.add_arrows(
                f"{name}/thrusters", thruster_arrows(vehicle, np.zeros(n)),
                thrust_colors(np.zeros(n)), shaft_radius=0.02 * length,
                head_radius=0.05 * length, head_length=0.08 * length)
            self.parts.append(self.thrusters)

    def place(self, eta: Array, attitude: Array) -> None:
        """Pose ``eta`` (x, y, z, psi) with roll and pitch ``attitude`` (2,)."""
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(attitude))):
            return
        self.frame.position = to_display(eta[:3])
        self.frame.wxyz = body_wxyz(float(eta[3]), float(attitude[0]), float(attitude[1]))

    def remove(self) -> None:
        for part in self.parts:
            part.remove()
        self.frame.remove()


def _pose(run: RunView, cfg: RunConfig) -> tuple[Array, Array]:
    """Where to draw ``run``'s vehicle: its pose (4,) and roll and pitch (2,), the initial
    state's before the first step (6 values under the 6-DOF plant: x, y, z, phi, theta, psi)."""
    if run.steps:
        return run.eta_now, run.attitude_now
    eta0 = np.asarray(cfg.initial_state.eta, dtype=float)
    if len(eta0) == 6:
        return eta0[[0, 1, 2, 5]], eta0[3:5]
    return eta0, np.zeros(2)


class SceneView:
    """The 3D scene of one dashboard; :meth:`update` is called by the render loop only."""

    def __init__(self, server: viser.ViserServer, cfg: RunConfig) -> None:
        scene = server.scene
        self.server = server
        scene.set_up_direction("+z")
        # No shadows: they mean nothing under water and triple the cost of a software-rendered
        # frame (headless browsers, remote desktops).
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.add_line_segments("/surface", *surface_grid(), thickness=1.0,
                                thickness_units="screen")
        self._axes(scene)
        # Sized to each path when it is set (see update), not to a fixed buffer.
        self.reference = scene.add_line_segments(
            "/reference", polyline_segments(np.zeros((1, 3)), 1), REF_GREY, thickness=2.0,
            thickness_units="screen")
        self.trail = Trail(scene, "/trail", TRAIL_BLUE, 3.0)
        self.predicted = scene.add_line_segments(
            "/predicted", polyline_segments(np.zeros((1, 3)), PREDICTION_POINTS, dashed=True),
            PRED_ORANGE, thickness=4.0, thickness_units="screen")
        self.predicted_dots = scene.add_point_cloud(
            "/predicted_dots", np.zeros((PREDICTION_POINTS, 3), dtype=np.float32), PRED_ORANGE,
            point_size=0.035, point_shape="circle")
        self.target = scene.add_icosphere("/reference_point", radius=0.08, color=REF_RED,
                                          cast_shadow=False, receive_shadow=False)
        self.scene = scene
        self._crafts(cfg)
        self.ghost_trail = Trail(scene, "/ghost_trail", GHOST_PURPLE, 2.0)
        self._set_ghost_visible(False)
        self._ref_source: Array | None = None
        self._tick = 0

    def _crafts(self, cfg: RunConfig) -> None:
        """The vehicle and its comparison ghost, drawn from ``cfg``'s vehicle data."""
        vehicle = cfg.vehicle_data
        self._vehicle_key = (cfg.vehicle, cfg.units)
        self.vehicle = _Craft(self.scene, "/vehicle", (240, 200, 40), 0.35, vehicle, True)
        self.ghost = _Craft(self.scene, "/ghost", GHOST_PURPLE, 0.3, vehicle, False)

    @staticmethod
    def _axes(scene: viser.SceneApi) -> None:
        """North (x), east (y) and down (z) arrows at the origin, labelled in model terms."""
        ends = to_display(np.eye(3)) * 0.8
        scene.add_arrows("/axes", np.stack([np.zeros((3, 3)), ends], axis=1),
                         np.array([[220, 60, 60], [60, 170, 60], [60, 90, 220]]),
                         shaft_radius=0.01, head_radius=0.03, head_length=0.08)
        for name, end in zip(("x (N)", "y (E)", "z (down)"), ends, strict=True):
            scene.add_label(f"/axes/{name}", name, position=end * 1.1, font_screen_scale=0.8)

    def _set_ghost_visible(self, visible: bool) -> None:
        self.ghost.frame.visible = visible
        self.ghost_trail.set_visible(visible)

    @staticmethod
    def framed_points(snap: Snapshot) -> Array:
        """(n, 3) display points a framing camera must show: the whole reference path (sampled
        evenly from t = 0 to the duration) and the vehicle where it is now."""
        main = snap.main
        vehicle = main.eta_now[:3] if main.steps else snap.cfg.initial_state.eta[:3]
        return to_display(np.vstack([snap.reference_path, np.asarray(vehicle)[None]]))

    def update(self, snap: Snapshot) -> None:
        """Move everything to ``snap`` (a few small messages inside one atomic block)."""
        self._tick += 1
        heavy = self._tick % 3 == 1  # trails and paths at a third of the pose rate
        main = snap.main
        with self.server.atomic():
            if snap.reference_path is not self._ref_source:
                self._ref_source = snap.reference_path
                self.reference.points = path_segments(to_display(snap.reference_path))
            if (snap.cfg.vehicle, snap.cfg.units) != self._vehicle_key:  # another vehicle
                self._vehicle_key = (snap.cfg.vehicle, snap.cfg.units)
                visible = self.ghost.frame.visible
                self.vehicle.remove()
                self.ghost.remove()
                self._crafts(snap.cfg)
                self.ghost.frame.visible = visible
            self._update_craft(main, snap)
            if heavy:
                self.trail.update(main.trail, main.steps + 1, snap.run_id)
                self._update_prediction(main)
            self._update_ghost(snap, heavy)

    def _update_craft(self, main: RunView, snap: Snapshot) -> None:
        self.vehicle.place(*_pose(main, snap.cfg))
        thrust = main.thrust_now
        if len(thrust) != len(self.vehicle.vehicle.units):
            return  # a snapshot of the vehicle before: the next one matches the craft
        assert self.vehicle.thrusters is not None
        self.vehicle.thrusters.points = thruster_arrows(self.vehicle.vehicle, thrust)
        health = efficiency_at(snap.cfg.faults, snap.t)
        self.vehicle.thrusters.colors = fault_colors(thrust_colors(thrust), health)
        target = main.eta_d[-1, :3] if main.steps else snap.reference_path[0]
        self.target.position = to_display(target)

    def _update_prediction(self, main: RunView) -> None:
        visible = main.predicted is not None
        self.predicted.visible = visible
        self.predicted_dots.visible = visible
        if main.predicted is None:
            return
        pts = to_display(main.predicted[:, :3])
        self.predicted.points = polyline_segments(pts, PREDICTION_POINTS, dashed=True)
        dots = np.empty((PREDICTION_POINTS, 3), dtype=np.float32)
        dots[:] = pts[-1]
        dots[: len(pts)] = pts
        self.predicted_dots.points = dots

    def _update_ghost(self, snap: Snapshot, heavy: bool) -> None:
        ghost = snap.ghost
        self._set_ghost_visible(ghost is not None)
        if ghost is None:
            self.ghost_trail.clear()
            return
        self.ghost.place(*_pose(ghost, snap.cfg))
        if heavy:
            self.ghost_trail.update(ghost.trail, ghost.steps + 1, snap.run_id)
