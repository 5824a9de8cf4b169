"""Framing the 3D view (uuv_dash.dashboard.camera): the whole path and the vehicle in view."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uuv_dash.dashboard import camera

PRESETS = Path(__file__).resolve().parents[1] / "presets"


@pytest.mark.parametrize("aspect", [0.5, 0.73, 1.0, 2.0])
@pytest.mark.parametrize("fov", [np.radians(30.0), np.radians(50.0), np.radians(75.0)])
def test_the_framed_box_fits_the_view_and_is_not_tiny(fov: float, aspect: float) -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(200, 3)) * np.array([40.0, 8.0, 2.0]) + np.array([100.0, -5.0, -3.0])
    position, look_at = camera.frame(pts, fov, aspect)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    assert np.all(lo <= look_at) and np.all(look_at <= hi)
    corners = camera.box_corners(pts)
    assert camera.fits(corners, position, look_at, fov, aspect)
    assert camera.fits(pts, position, look_at, fov, aspect)
    # Not framed from afar: the box's projection spans a good part of the narrower side.
    ndc = camera.project(corners, position, look_at, fov, aspect)
    assert max(np.ptp(ndc[:, 0]), np.ptp(ndc[:, 1])) > 0.5


def test_fits_detects_points_outside_and_behind() -> None:
    position, look_at = np.array([0.0, -10.0, 0.0]), np.zeros(3)
    fov = np.radians(50.0)
    assert camera.fits(np.zeros((1, 3)), position, look_at, fov, 1.0)
    assert not camera.fits(np.array([[0.0, -20.0, 0.0]]), position, look_at, fov, 1.0)  # behind
    # tan(25 deg) * 10 m = 4.66 m is the edge of the view at the target's depth.
    assert camera.fits(np.array([[4.6, 0.0, 0.0]]), position, look_at, fov, 1.0)
    assert not camera.fits(np.array([[4.7, 0.0, 0.0]]), position, look_at, fov, 1.0)
    assert not camera.fits(np.array([[0.0, 0.0, 4.7]]), position, look_at, fov, 1.0)
    # A narrow canvas narrows the horizontal view only.
    assert not camera.fits(np.array([[3.0, 0.0, 0.0]]), position, look_at, fov, 0.5)
    assert camera.fits(np.array([[0.0, 0.0, 3.0]]), position, look_at, fov, 0.5)


def test_a_point_path_is_framed_at_a_minimum_size() -> None:
    position, look_at = camera.frame(np.zeros((1, 3)))
    assert np.linalg.norm(position - look_at) > 2.0


def test_a_flat_path_with_the_vehicle_off_it_is_targeted_inside_the_path_box() -> None:
    # A polyline at 5 m depth (a flat box: zero height) and the vehicle 5 m above it, as at
    # the start of the polyline presets: the target stays inside the path's box, and the
    # path and the vehicle are both in view.
    path = np.array([[0.0, 0.0, -5.0], [60.0, 0.0, -5.0], [60.0, 40.0, -5.0], [0.0, 40.0, -5.0]])
    vehicle = np.array([[-10.0, -4.0, 0.0]])
    fov, aspect = np.radians(50.0), 1.4
    points = np.vstack([path, vehicle])
    _, centre = camera.frame(points, fov, aspect)
    assert centre[2] != -5.0  # centred on both, the target leaves the flat path's box
    position, look_at = camera.frame(points, fov, aspect, centre_on=path)
    assert np.all(path.min(axis=0) <= look_at) and np.all(look_at <= path.max(axis=0))
    assert camera.fits(camera.box_corners(path), position, look_at, fov, aspect)
    assert camera.fits(points, position, look_at, fov, aspect)
