"""The scene's buffers follow the schema: the longest prediction the config allows fits its
fixed buffer, so raising a bound cannot silently freeze a drawing; the reference path is drawn
with exactly its own segments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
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


def test_the_reference_is_drawn_with_exactly_its_segments() -> None:
    """No padding to the longest path (every padded slot costs the page each frame), and a
    path of another length after a config change is drawn whole."""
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
            assert len(path) == reference_points(snap.cfg) and drawn.shape == (len(path) - 1, 2, 3)
            np.testing.assert_allclose(drawn[:, 0], path[:-1], rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(drawn[:, 1], path[1:], rtol=1e-6, atol=1e-6)
    finally:
        dash.stop()
