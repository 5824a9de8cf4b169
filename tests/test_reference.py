"""References: the paper's spiral and polyline exactly, body-frame feed-forward, windows, holds.

Expected values are the paper's closed-form equations (Sec. IV; paper-notes §5), written out here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.config import LawnmowerReference, RunConfig, SpiralReference, WaypointsReference
from uuv_dash.reference import (
    GRID_BLOCK,
    Reference,
    Spiral,
    Waypoints,
    body_velocity,
    lawnmower_points,
    make_reference,
)
from uuv_dash.vehicle import rotation

QUARTER = math.pi / 4
SAMPLE_TIMES = np.array([0.0, 0.1, 1.7, 5.0, 9.9, 12.3, 17.0, 25.55, 29.9, 30.0])


def finite_difference(ref: Reference, t: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (ref.window(t + h).eta - ref.window(t - h).eta) / (2 * h)


# ---------------------------------------------------------------------------------------------
# Spiral (Sec. IV.1)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def spiral(spiral_cfg: RunConfig) -> Reference:
    return make_reference(spiral_cfg.reference)


def test_spiral_is_the_papers(spiral: Reference) -> None:
    t = SAMPLE_TIMES
    w = spiral.window(t)
    expected = np.column_stack([np.sin(0.5 * t), -np.cos(0.5 * t), 0.1 * t, 0.5 * t])
    np.testing.assert_allclose(w.eta, expected, rtol=0, atol=1e-14)
    expected_dot = np.column_stack([0.5 * np.cos(0.5 * t), 0.5 * np.sin(0.5 * t),
                                    np.full_like(t, 0.1), np.full_like(t, 0.5)])
    np.testing.assert_allclose(w.eta_dot, expected_dot, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(w.t, t)
    # eta_d(0) = (0, -1, 0, 0) and psi_d is not wrapped (it grows as 0.5 t)
    np.testing.assert_allclose(spiral.at(0.0)[0], [0.0, -1.0, 0.0, 0.0], atol=1e-15)
    assert spiral.at(30.0)[0][3] == pytest.approx(15.0, abs=1e-12)
    assert spiral.duration is None


def test_spiral_body_velocity_is_constant(spiral: Reference) -> None:
    t = np.linspace(0.0, 60.0, 601)
    np.testing.assert_allclose(spiral.window(t).nu, np.tile([0.5, 0.0, 0.1, 0.5], (601, 1)),
                               rtol=0, atol=1e-14)


def test_spiral_eta_dot_is_the_derivative(spiral: Reference) -> None:
    t = np.linspace(0.3, 29.7, 50)
    np.testing.assert_allclose(spiral.window(t).eta_dot, finite_difference(spiral, t),
                               rtol=0, atol=1e-8)


def test_spiral_with_centre_radius_and_clockwise_turn() -> None:
    cfg = SpiralReference(radius=2.0, omega=-0.25, climb_rate=-0.05, center=(1.0, -2.0, 3.0))
    ref = Spiral(cfg)
    t = np.linspace(0.0, 20.0, 41)
    w = ref.window(t)
    np.testing.assert_allclose(w.eta[:, 0], 1.0 + 2.0 * np.sin(-0.25 * t), atol=1e-14)
    np.testing.assert_allclose(w.eta[:, 1], -2.0 - 2.0 * np.cos(-0.25 * t), atol=1e-14)
    np.testing.assert_allclose(w.eta[:, 2], 3.0 - 0.05 * t, atol=1e-14)
    # heading along the (clockwise) tangent: surge forward at R |omega|, no sway
    np.testing.assert_allclose(w.nu, np.tile([0.5, 0.0, -0.05, -0.25], (41, 1)), atol=1e-14)
    np.testing.assert_allclose(w.eta_dot, finite_difference(ref, t), atol=1e-8)


# ---------------------------------------------------------------------------------------------
# Polyline (Sec. IV.2)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def polyline(polyline_cfg: RunConfig) -> Reference:
    return make_reference(polyline_cfg.reference)


def paper_polyline(t: float) -> tuple[list[float], list[float]]:
    """The paper's piecewise equations (heading written psi_d, the paper prints y_d)."""
    if t < 10.0:
        return [3 + 0.3 * t, 0.3 * t, 0.3 * t, QUARTER], [0.3, 0.3, 0.3, 0.0]
    if t < 20.0:
        return [6 + 0.3 * (t - 10), 3.0, 3.0, 0.0], [0.3, 0.0, 0.0, 0.0]
    s = t - 20.0
    return [9 + 0.3 * s, 3 + 0.3 * s, 3 + 0.3 * s, QUARTER], [0.3, 0.3, 0.3, 0.0]


@pytest.mark.parametrize("t", [0.0, 0.1, 2.5, 5.0, 9.9, 10.1, 15.0, 19.9, 20.1, 25.0, 29.9])
def test_polyline_is_the_papers(polyline: Reference, t: float) -> None:
    eta, eta_dot, nu = polyline.at(t)
    exp_eta, exp_dot = paper_polyline(t)
    np.testing.assert_allclose(eta, exp_eta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(eta_dot, exp_dot, rtol=0, atol=1e-12)
    # nu_d = J(psi_d)^T eta_d_dot: along the segment, no sway
    np.testing.assert_allclose(nu, rotation(exp_eta[3]).T @ exp_dot, atol=1e-12)
    assert abs(nu[1]) < 1e-12
    assert nu[0] == pytest.approx(0.3 * math.sqrt(2) if exp_eta[3] else 0.3, rel=1e-12)


def test_polyline_positions_continuous_headings_jump(polyline: Reference) -> None:
    assert polyline.duration == pytest.approx(30.0, abs=1e-9)
    for t_c, corner, before, after in [(10.0, (6, 3, 3), QUARTER, 0.0),
                                       (20.0, (9, 3, 3), 0.0, QUARTER)]:
        lo, hi = polyline.at(t_c - 1e-7)[0], polyline.at(t_c + 1e-7)[0]
        np.testing.assert_allclose(lo[:3], corner, atol=1e-6)
        np.testing.assert_allclose(hi[:3], corner, atol=1e-6)
        assert lo[3] == pytest.approx(before, abs=1e-15)
        assert hi[3] == pytest.approx(after, abs=1e-15)
        np.testing.assert_allclose(polyline.at(t_c)[0][:3], corner, atol=1e-12)
    np.testing.assert_allclose(polyline.at(0.0)[0], [3, 0, 0, QUARTER], atol=1e-15)


def test_polyline_eta_dot_is_the_derivative_away_from_corners(polyline: Reference) -> None:
    t = np.concatenate([np.linspace(0.5, 9.5, 10), np.linspace(10.5, 19.5, 10),
                        np.linspace(20.5, 29.5, 10)])
    np.testing.assert_allclose(polyline.window(t).eta_dot, finite_difference(polyline, t),
                               rtol=0, atol=1e-8)


def test_waypoints_hold_the_last_point(polyline: Reference) -> None:
    t = np.array([30.0, 30.1, 45.0, 1e4])
    w = polyline.window(t)
    np.testing.assert_allclose(w.eta, np.tile([12.0, 6.0, 6.0, QUARTER], (4, 1)), atol=1e-12)
    np.testing.assert_array_equal(w.eta_dot, 0.0)
    np.testing.assert_array_equal(w.nu, 0.0)


# ---------------------------------------------------------------------------------------------
# Windows
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("t0", "dt", "n"), [(0.0, 0.1, 10), (9.55, 0.1, 20), (3.0, 0.25, 0)])
def test_horizon_rows_and_times(polyline: Reference, t0: float, dt: float, n: int) -> None:
    h = polyline.horizon(t0, dt, n)
    assert h.t.shape == (n + 1,)
    assert h.eta.shape == h.eta_dot.shape == h.nu.shape == (n + 1, 4)
    np.testing.assert_allclose(h.t, [t0 + k * dt for k in range(n + 1)], rtol=0, atol=1e-12)
    for k in range(n + 1):
        eta, eta_dot, nu = polyline.at(h.t[k])
        np.testing.assert_array_equal(h.eta[k], eta)
        np.testing.assert_array_equal(h.eta_dot[k], eta_dot)
        np.testing.assert_array_equal(h.nu[k], nu)


def test_window_accepts_scalars_and_path_draws_positions(spiral: Reference) -> None:
    w = spiral.window(2.0)
    assert w.eta.shape == (1, 4)
    p = spiral.path(10.0, 11)
    assert p.shape == (11, 3)
    np.testing.assert_allclose(p[5], [np.sin(2.5), -np.cos(2.5), 0.5], atol=1e-14)


def test_body_velocity_is_j_transpose() -> None:
    rng = np.random.default_rng(3)
    eta, eta_dot = rng.uniform(-5, 5, (20, 4)), rng.uniform(-1, 1, (20, 4))
    nu = body_velocity(eta, eta_dot)
    for k in range(20):
        np.testing.assert_allclose(nu[k], rotation(eta[k, 3]).T @ eta_dot[k], atol=1e-15)


# ---------------------------------------------------------------------------------------------
# Waypoint variants and the lawnmower
# ---------------------------------------------------------------------------------------------


def test_lawnmower_corners_and_timing() -> None:
    cfg = LawnmowerReference()  # 4 lanes of 8 m, 2 m apart, at 1 m depth, 0.5 m/s
    corners = [(0, 0, 1), (8, 0, 1), (8, 2, 1), (0, 2, 1), (0, 4, 1), (8, 4, 1), (8, 6, 1),
               (0, 6, 1)]
    np.testing.assert_array_equal(lawnmower_points(cfg), corners)
    ref = make_reference(cfg)
    assert ref.duration == pytest.approx((4 * 8 + 3 * 2) / 0.5, rel=1e-12)
    knots = [0, 16, 20, 36, 40, 56, 60, 76]
    for t, c in zip(knots, corners, strict=True):
        np.testing.assert_allclose(ref.at(float(t))[0][:3], c, atol=1e-12)
    # heading along each leg: +x, +y, -x, +y, +x, +y, -x (no 2 pi jumps)
    mids = np.array(knots[:-1]) + 1.0
    np.testing.assert_allclose(ref.window(mids).eta[:, 3],
                               [0, np.pi / 2, np.pi, np.pi / 2, 0, np.pi / 2, np.pi], atol=1e-12)
    np.testing.assert_allclose(ref.window(mids).nu, np.tile([0.5, 0, 0, 0], (7, 1)), atol=1e-12)


def test_lawnmower_origin_spacing_and_one_lane() -> None:
    pts = lawnmower_points(LawnmowerReference(origin=(1.0, -1.0, 2.0), lane_length=3.0,
                                              lane_spacing=0.5, lanes=1))
    np.testing.assert_array_equal(pts, [(1.0, -1.0, 2.0), (4.0, -1.0, 2.0)])


def test_fixed_heading_mode() -> None:
    cfg = WaypointsReference(points=((0, 0, 0), (4, 0, 0), (4, 3, 0)), speeds=(1.0,),
                             heading_mode="fixed", heading=0.3)
    ref = make_reference(cfg)
    t = np.array([0.5, 2.0, 5.0, 6.5, 10.0])
    w = ref.window(t)
    np.testing.assert_array_equal(w.eta[:, 3], 0.3)
    np.testing.assert_array_equal(w.eta_dot[:, 3], 0.0)
    # the body velocity now has a sway part: J(0.3)^T (1, 0) then J(0.3)^T (0, 1)
    c, s = math.cos(0.3), math.sin(0.3)
    np.testing.assert_allclose(w.nu[1], [c, -s, 0, 0], atol=1e-14)
    np.testing.assert_allclose(w.nu[3], [s, c, 0, 0], atol=1e-14)
    np.testing.assert_array_equal(w.nu[4], 0.0)  # held at the end (t = 7 s)


def test_speed_per_segment_and_vertical_segment_keeps_heading() -> None:
    ref = Waypoints(np.array([(0, 0, 0), (2, 0, 0), (2, 0, 3), (2, 1, 3)], dtype=float),
                    np.array([1.0, 0.5, 0.25]))
    np.testing.assert_allclose(ref.t_knots, [0.0, 2.0, 8.0, 12.0], rtol=1e-15)
    np.testing.assert_allclose(ref.seg_heading, [0.0, 0.0, np.pi / 2], atol=1e-15)
    np.testing.assert_allclose(ref.at(5.0)[0], [2.0, 0.0, 1.5, 0.0], atol=1e-14)
    np.testing.assert_allclose(ref.at(5.0)[2], [0.0, 0.0, 0.5, 0.0], atol=1e-14)
    # a vertical leg after a northward one keeps heading pi/2, then turns to east (0)
    turned = Waypoints(np.array([(0, 0, 0), (0, 2, 0), (0, 2, 3), (1, 2, 3)], dtype=float),
                       np.array([1.0]))
    np.testing.assert_allclose(turned.seg_heading, [np.pi / 2, np.pi / 2, 0.0], atol=1e-15)
    first_vertical = Waypoints(np.array([(0, 0, 0), (0, 0, 1), (1, 1, 1)], dtype=float),
                               np.array([1.0]))
    np.testing.assert_allclose(first_vertical.seg_heading, [0.0, np.pi / 4], atol=1e-15)


def test_path_heading_turns_the_short_way(root: Path) -> None:
    ref = make_reference(config.load(str(root / "presets" / "sharp-turn.json")).reference)
    # 0 -> 90 deg left -> 135 deg left: 225 deg, not -135 deg (unwrapped, no 2 pi spin)
    np.testing.assert_allclose(ref.seg_heading, [0.0, np.pi / 2, 5 * np.pi / 4], atol=1e-12)
    assert np.all(np.abs(np.diff(ref.seg_heading)) <= np.pi)


@pytest.mark.parametrize("name", ["spiral", "polyline"])
def test_sample_grid_is_the_sample_at_grid_times_in_any_order(name: str,
                                                                request: pytest.FixtureRequest,
                                                                ) -> None:
    ref: Reference = request.getfixturevalue(name)
    dt, n = 0.1, 10
    first = {k: tuple(a.copy() for a in ref.sample_grid(k, n, dt)) for k in (0, 70, 63, 64)}
    for k in (64, 0, 63, 70, 5, 127, 128):  # again, in another order and across block edges
        eta, eta_dot = ref.sample_grid(k, n, dt)
        assert eta.shape == eta_dot.shape == (n + 1, 4) and not eta.flags.writeable
        e2, d2 = ref.sample(dt * np.arange(k, k + n + 1, dtype=float))
        np.testing.assert_allclose(eta, e2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(eta_dot, d2, rtol=0, atol=1e-12)
        if k in first:  # the same floats whatever was asked in between
            np.testing.assert_array_equal(eta, first[k][0])
            np.testing.assert_array_equal(eta_dot, first[k][1])


PRESETS = sorted(p.name for p in (Path(__file__).resolve().parents[1] / "presets").glob("*.json"))


@pytest.mark.parametrize("preset", PRESETS)
def test_at_period_is_at_bit_for_bit(preset: str, root: Path) -> None:
    """The records' reference, evaluated in blocks of periods, is the floats ``at`` gives at
    the simulator's clock t0 + k T: for each preset's path over its whole run and past its end
    (across block edges, in any order), and after a rebase of t0 (a live change of T)."""
    cfg = config.load(str(root / "presets" / preset))
    ref = make_reference(cfg.reference)
    period = cfg.inner_steps * cfg.sim.inner_dt
    n = round(cfg.sim.duration / period) + GRID_BLOCK + 3
    for t0, period_k, ks in ((0.0, period, [*range(n), 64, 0, 127, 63]),
                             (7.3 * period, 0.5 * period, [5, 130, 0, 64])):
        for k in ks:
            eta_d, nu_d = ref.at_period(t0, period_k, k)
            eta, _, nu = ref.at(t0 + k * period_k)
            assert np.array_equal(eta_d, eta) and np.array_equal(nu_d, nu), (preset, t0, k)
    # pose_at: at()'s floats, from the block at its times, evaluated elsewhere
    ref.at_period(0.0, period, 70)
    for t in (64 * period, 70 * period, 127 * period, 0.5 * period, 200 * period):
        eta_d, nu_d = ref.pose_at(t)
        eta, _, nu = ref.at(t)
        assert np.array_equal(eta_d, eta) and np.array_equal(nu_d, nu), (preset, t)
