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
