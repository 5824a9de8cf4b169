"""The page's tuning tools without a browser: TuneUi driven by its render-loop tick."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import poll

from uuv_dash import config
from uuv_dash.dashboard.tuning import Trial, TuneRequest

PRESETS = Path(__file__).resolve().parents[1] / "presets"


def fake_tuner(request: TuneRequest, on_trial: Callable[[Trial], None],
               stop: threading.Event) -> None:
    """Trials that scale R u; trial 2 is infeasible, trial 3 dominated by trial 1."""
    values = [(0.3, 0.5), (0.1, 0.6), (0.05, 0.1), (0.2, 0.9), (0.5, 0.2), (0.4, 0.45)]
    for i in range(request.trials):
        cfg = config.with_values(request.base, {"mpc.r[0]": 2.0 + i})
        on_trial(Trial(i, cfg, values[i % 6], i != 2))


@pytest.fixture
def dash() -> Iterator[Any]:
    from uuv_dash.dashboard.server import Dashboard

    cfg = config.load(str(PRESETS / "spiral.json"))
    # The plotly stream path: its overlays are TuneUi's (the uPlot charts draw their own,
    # tests/test_uplots.py).
    d = Dashboard(cfg, preset="spiral", presets_dir=PRESETS, port=0, playing=False,
                  tuner=fake_tuner, plot_path="stream")
    d.runner.start()  # no render loop: the test ticks the tuning tools itself
    yield d
    d.stop()


def tick_until(dash: Any, what: str, pred: Callable[[], Any]) -> Any:
    def once() -> Any:
        dash.tune.tick(dash.runner.snapshot(), 0.0)
        return pred()

    return poll(what, once)


def test_preview_baseline_and_overlays(dash: Any) -> None:
    ui, stream = dash.tune, dash.live["thrust"].stream
    first = tick_until(dash, "the first preview", ui.preview.latest)
    tick_until(dash, "the table", lambda: "| metric | preview |" in ui.table.content)
    assert f"{abs(first.metrics['peak_thrust_norm'][0]):.3f}" in ui.table.content
    trace = stream.trace("preview T1")
    assert trace["visible"] is True and trace["line"]["dash"] == "dash"
    assert stream.trace("baseline T1")["visible"] is False
    ui._on_pin(None)
    base = tick_until(dash, "the baseline", ui.baseline.get)
    assert base is first
    dash.runner.propose({"mpc.r[0]": 1.0})
    current = tick_until(dash, "the new preview", lambda: (p := ui.preview.latest())
                         and p.cfg.mpc.r[0] == 1.0 and not ui.preview.pending and p)
    tick_until(dash, "baseline columns", lambda: "| baseline | current | change |"
               in ui.table.content)
    assert stream.trace("baseline T1")["visible"] is True
    assert stream.trace("baseline T1")["y"] != stream.trace("preview T1")["y"]
    assert current.metrics["peak_thrust_norm"] != base.metrics["peak_thrust_norm"]
    assert ui.preview_path.visible and ui.baseline_path.visible
    ui.baseline.clear()
    tick_until(dash, "no baseline column", lambda: "change" not in ui.table.content)
    assert stream.trace("baseline T1")["visible"] is False and not ui.baseline_path.visible


def test_a_long_runs_preview_is_drawn_thinned_with_its_peaks(dash: Any) -> None:
    import base64

    from uuv_dash.dashboard.plots import OVERLAY_POINTS

    ui, stream = dash.tune, dash.live["thrust"].stream
    dash.runner.propose({"sim.duration": 150.0})  # 1 500 control periods of 0.1 s
    p = tick_until(dash, "the 150 s preview", lambda: (p := ui.preview.latest())
                   and p.cfg.sim.duration == 150.0 and not ui.preview.pending and p)
    tick_until(dash, "the overlay drawn", lambda: stream.trace("preview T1")["visible"])
    run_t1 = p.run.thrust[:, 0]
    assert len(run_t1) == round(150.0 / p.cfg.mpc.sample_time) > OVERLAY_POINTS
    spec = stream.trace("preview T1")["y"]
    drawn = np.frombuffer(base64.b64decode(spec["bdata"]), np.float32)
    assert len(drawn) <= OVERLAY_POINTS
    assert drawn.max() == np.float32(run_t1.max()) and drawn.min() == np.float32(run_t1.min())


def test_tuning_job_pareto_plot_and_load_selected(dash: Any) -> None:
    ui = dash.tune
    tick_until(dash, "the live config's preview", ui.preview.latest)
    ui.trials.value = 6
    ui._on_start(None)
    ui.job.join(10.0)
    st = ui.job.state()
    assert st.state == "finished" and st.front == (0, 1, 4, 5)
    assert ui.job.start(ui.request()) == "" and ui.job.state().job == 2  # a new job, once ended
    ui.job.join(10.0)
    tick_until(dash, "the front in the dropdown", lambda: len(ui.pareto_configs.options) == 4)
    # sorted by the objectives: trial 1 (0.1, 0.6) first, then 0, 5 and 4
    assert [o.split(":")[0] for o in ui.pareto_configs.options] == [
        "trial 1", "trial 0", "trial 5", "trial 4"]
    pareto = ui.pareto_plot.stream
    assert len(pareto.trace("feasible")["text"]) == 5 and pareto.trace("infeasible")["text"] == [
        "2"]
    current = pareto.trace("current")  # the live config's own preview, marked
    assert current["x"] != [] and current["y"] != []
    ui.pareto_configs.value = ui.pareto_configs.options[1]
    index = ui.selected_trial()
    trial = ui.job.state().trials[index]
    assert trial.number == 0
    ui._on_load_selected(None)
    snap = poll("the trial running", lambda: (s := dash.runner.snapshot()).cfg == trial.cfg and s)
    assert snap.cfg.mpc.r[0] == 2.0


def test_constraint_activity_follows_the_plan(dash: Any) -> None:
    ui = dash.tune
    dash.runner.propose({"limits.dnu_min": [-0.05] * 4, "limits.dnu_max": [0.05] * 4})
    dash.runner.step(3)
    snap = poll("3 steps", lambda: (s := dash.runner.snapshot()).main.steps == 3 and s)
    ui.tick(snap, 0.0)
    z = ui.activity_plot.stream.trace("activity")["z"]
    assert snap.main.activity is not None and np.count_nonzero(snap.main.activity)
    assert z["shape"] == "8, 5"
