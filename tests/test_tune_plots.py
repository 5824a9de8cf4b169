"""The Pareto front and constraint activity plots, without a server."""

from __future__ import annotations

import numpy as np

from uuv_dash import config
from uuv_dash.activity import ROW_LABELS
from uuv_dash.dashboard.tune_plots import (
    ACTIVITY_KEY,
    PARETO_KEYS,
    activity_data,
    new_activity,
    new_pareto,
    pareto_data,
)
from uuv_dash.dashboard.tuning import JobState, Trial, TuneRequest, front_indices


def _job(cfg: config.RunConfig, values: list[tuple[float, float]],
         feasible: list[bool]) -> JobState:
    request = TuneRequest(cfg, ("MPC weights",), len(values), 1, ("rms", "peak"))
    trials = tuple(Trial(i, cfg, v, f) for i, (v, f) in enumerate(zip(values, feasible,
                                                                     strict=True)))
    return JobState(1, "running", request, trials, front=front_indices(trials))


def test_pareto_figure_has_its_traces_and_title() -> None:
    fig = new_pareto(("RMS error after 5 s (m)", "peak thrust"))
    assert fig.layout.title.text == "Pareto front"
    assert tuple(t.uid for t in fig.data) == PARETO_KEYS
    assert fig.layout.xaxis.title.text == "RMS error after 5 s (m)"


def test_pareto_data_splits_feasible_and_orders_the_front(spiral_cfg: config.RunConfig) -> None:
    values = [(0.3, 0.5), (0.1, 0.9), (0.05, 0.2), (0.2, 0.95), (0.5, 0.4)]
    job = _job(spiral_cfg, values, [True, True, False, True, True])
    data = pareto_data(job, current=(0.25, 0.6), baseline=None, selected=1)
    assert data["feasible"]["x"].tolist() == [0.3, 0.1, 0.2, 0.5]
    assert data["feasible"]["text"] == ["0", "1", "3", "4"]
    assert data["infeasible"]["x"].tolist() == [0.05] and data["infeasible"]["text"] == ["2"]
    # the front (trials 1, 0, 4; trial 3 is dominated by 1) sorted by the first objective
    assert data["front"]["text"] == ["1", "0", "4"]
    assert data["front"]["x"].tolist() == [0.1, 0.3, 0.5]
    assert data["current"]["x"].tolist() == [0.25] and data["baseline"]["x"].size == 0
    assert data["selected"]["x"].tolist() == [0.1] and data["selected"]["y"].tolist() == [0.9]
    empty = pareto_data(JobState(0, "idle"))
    assert all(v["x"].size == 0 for v in empty.values())


def test_activity_figure_and_data() -> None:
    fig = new_activity(5)
    assert fig.layout.title.text == "Constraint activity"
    assert tuple(fig.data[0].y) == ROW_LABELS and fig.data[0].uid == ACTIVITY_KEY
    act = np.zeros((8, 3), dtype=np.int8)
    act[4, 0], act[0, 2] = 1, -1
    data = activity_data(act, 3)[ACTIVITY_KEY]
    assert data["z"].shape == (8, 3) and data["z"][4, 0] == 1.0 and data["z"][0, 2] == -1.0
    assert data["x"].tolist() == [0, 1, 2]
    blank = activity_data(None, 4)[ACTIVITY_KEY]
    assert blank["z"].shape == (8, 4) and not blank["z"].any()
