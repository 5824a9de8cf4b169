"""The scene's buffers follow the schema: the longest prediction the config allows fits its
fixed buffer, so raising a bound cannot silently freeze a drawing; the reference path is drawn
with exactly its own segments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import poll

from uuv_dash.config import RunConfig, load, path_meta, with_values
from uuv_dash.dashboard import scene
from uuv_dash.dashboard.runner import REFERENCE_POINTS_MAX, reference_points
from uuv_dash.sim import Simulation

PRESETS = Path(__file__).resolve().parents[1] / "presets"


def test_the_longest_prediction_fits() -> None:
    np_max = int(path_meta("mpc.np")["hi"])
    assert np_max + 1 == scene.PREDICTION_POINTS
    cfg = with_values(RunConfig(), {"mpc.np": np_max, "mpc.nc": 2, "sim.duration": 0.1})
    predicted = Simulation(cfg).step().predicted
    assert predicted is not None and predicted.shape == (scene.PREDICTION_POINTS, 4)
    dashed = scene.polyline_segments(predicted[:, :3], scene.PREDICTION_POINTS, dashed=True)
    # every other one of the Np segments is drawn: (p0, p1), (p2, p3), ..., (p98, p99), none cut
    np.testing.assert_allclose(dashed[0], predicted[0:2, :3], rtol=1e-6)
    np.testing.assert_allclose(dashed[np_max // 2 - 1], predicted[-3:-1, :3], rtol=1e-6)


def test_the_longest_reference_path_fits_the_points_bound() -> None:
    longest = with_values(RunConfig(), {"sim.duration": path_meta("sim.duration")["hi"]})
    assert reference_points(longest) == REFERENCE_POINTS_MAX
    assert reference_points(RunConfig()) < REFERENCE_POINTS_MAX


def distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(n,) distance of each point (n, 3) to the polyline through ``vertices`` (m, 3)."""
    a, b = vertices[:-1], vertices[1:]
    ab = b - a
    u = np.clip(np.einsum("nmk,mk->nm", points[:, None] - a, ab)
                / np.maximum(np.einsum("mk,mk->m", ab, ab), 1e-300), 0.0, 1.0)
    return np.linalg.norm(points[:, None] - (a + u[..., None] * ab), axis=2).min(axis=1)


@pytest.mark.parametrize("tol", [0.002, 0.05])
def test_simplify_keeps_every_point_within_tolerance_and_the_corners(tol: float) -> None:
    t = np.linspace(0.0, 30.0, 600)
    spiral = np.stack([np.sin(0.5 * t), -np.cos(0.5 * t), 0.1 * t], axis=1)
    kept = scene.simplify(spiral, tol)
    assert kept[0] == 0 and kept[-1] == 599 and np.all(np.diff(kept) > 0)
    assert distance_to_polyline(spiral, spiral[kept]).max() <= tol
    assert len(kept) < (200 if tol < 0.01 else 40)  # fewer segments, or there is no point
    # an L: three vertices, whatever the sampling of its straight legs
    leg = np.linspace(0.0, 1.0, 50)[:, None]
    ell = np.vstack([leg * [1.0, 0.0, 0.0], [1.0, 0.0, 0.0] + leg[1:] * [0.0, 2.0, 0.0]])
    assert scene.simplify(ell, tol).tolist() == [0, 49, 98]


def test_the_reference_is_drawn_unpadded_within_tolerance_of_its_path() -> None:
    """No padding to the longest path (every segment costs the page each frame, drawn or not),
    and a path of another length after a config change is drawn whole."""
    from uuv_dash.dashboard.server import Dashboard

    dash = Dashboard(load(str(PRESETS / "spiral.json")), preset="spiral", presets_dir=PRESETS,
                     port=0, playing=False)
    dash.runner.start()  # no render loop: the test updates the scene itself
    try:
        for duration in (30.0, 120.0):
            dash.runner.propose({"sim.duration": duration})
            snap = poll(f"the {duration:g} s path", lambda d=duration: (
                s := dash.runner.snapshot()).cfg.sim.duration == d and s)
            dash.scene.update(snap)
            path = scene.to_display(snap.reference_path)
            drawn = dash.scene.reference.points
            assert len(path) == reference_points(snap.cfg)
            assert drawn.shape[0] < len(path) / 3
            np.testing.assert_array_equal(drawn[1:, 0], drawn[:-1, 1])  # one connected line
            vertices = np.vstack([drawn[:, 0], drawn[-1:, 1]])
            np.testing.assert_allclose(vertices[[0, -1]], path[[0, -1]], atol=1e-6)
            assert distance_to_polyline(path, vertices).max() <= scene.REFERENCE_TOLERANCE + 1e-6
    finally:
        dash.stop()


def test_the_surface_grid_is_lines_at_z0_a_metre_apart_darker_every_five() -> None:
    """The sea-surface grid, drawn as line segments (viser's grid plane shades every pixel it
    covers): 41 lines each way over the 40 m square, on z = 0, one colour per line."""
    segments, colors = scene.surface_grid()
    assert segments.shape == colors.shape == (82, 2, 3) and colors.dtype == np.uint8
    assert np.all(segments[..., 2] == 0.0) and np.abs(segments).max() == 20.0
    for axis in (0, 1):  # lines along x (y constant), then along y (x constant)
        lines = segments[41 * axis: 41 * (axis + 1)]
        across = lines[:, 0, 1 - axis]
        np.testing.assert_array_equal(lines[:, 1, 1 - axis], across)  # axis-aligned
        np.testing.assert_array_equal(across, np.arange(-20.0, 21.0))
        np.testing.assert_array_equal(lines[:, :, axis], [[-20.0, 20.0]] * 41)  # whole width
        dark = colors[41 * axis: 41 * (axis + 1), 0, 0] == scene.SECTION_GREY[0]
        np.testing.assert_array_equal(across[dark], np.arange(-20.0, 21.0, 5.0))
    np.testing.assert_array_equal(colors[:, 0], colors[:, 1])
    assert set(map(tuple, colors[:, 0])) == {scene.CELL_GREY, scene.SECTION_GREY}
