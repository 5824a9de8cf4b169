"""The scene's fixed buffers follow the schema: the longest prediction and reference path the
config allows fit, so raising a bound cannot silently freeze a drawing."""

from __future__ import annotations

import numpy as np

from uuv_dash.config import RunConfig, path_meta, with_values
from uuv_dash.dashboard import scene
from uuv_dash.dashboard.runner import reference_points
from uuv_dash.sim import Simulation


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


def test_the_longest_reference_path_fits() -> None:
    longest = with_values(RunConfig(), {"sim.duration": path_meta("sim.duration")["hi"]})
    assert reference_points(longest) == scene.REFERENCE_POINTS
    assert reference_points(RunConfig()) < scene.REFERENCE_POINTS
