"""Tuning in the page, in real headless Chromium: the whole-run preview table, the pinned
baseline, a tuning job with its Pareto front and Load selected, the constraint activity plot.

As in test_browser.py: a fresh in-process dashboard per test, conditions polled (the server's
state or the page's own plotly data), never a fixed sleep.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pagewatch import CHROMIUM
from support import PATIENCE, extra, poll, type_into
from test_browser import PRESETS, control_id, registered_page, start_dashboard
from test_view import chart_lines

from uuv_dash import config
from uuv_dash.config import to_dict
from uuv_dash.presets import load_preset

extra("playwright.sync_api")
pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Chromium at {CHROMIUM}"),
]

THRUST = "Normalised thrust (|T| > 1: saturation)"
PLOT_JS = """(title) => {
  for (const gd of document.querySelectorAll('.js-plotly-plot')) {
    const t = gd.layout && gd.layout.title && gd.layout.title.text;
    if (t !== title) continue;
    // _fullData: the traces as plotly.js drew them (typed arrays decoded)
    return (gd._fullData || []).map(tr => {
      const flat = (v) => v == null ? [] : Array.from(v).flatMap(r =>
        (r != null && typeof r === 'object') ? Array.from(r) : [r]);
      return {uid: tr.uid, visible: tr.visible, n: flat(tr.x).length,
              nonzero: flat(tr.z).filter(v => v !== 0 && v != null).length};
    });
  }
  return null;
}"""


@pytest.fixture
def dash() -> Iterator[Any]:
    # The paper's 30 s run: what the preview covers.
    d = start_dashboard(load_preset("spiral", PRESETS))
    yield d
    d.stop()


@pytest.fixture
def page(contexts: Any, dash: Any) -> Any:
    return registered_page(contexts, dash, accept_downloads=True)


def plot(page: Any, title: str, dash: Any) -> dict[str, dict[str, Any]] | None:
    """The lines of the page's live chart titled ``title``: label -> {n, finite, sum}."""
    return chart_lines(page, dash, title)


def plotly_plot(page: Any, title: str, live: Any) -> dict[str, dict[str, Any]] | None:
    """The traces of the page's plotly plot titled ``title``, by the keys of its stream
    ``live`` (the page has them in the stream's order): key -> {visible, n, nonzero}."""
    traces = page.evaluate(PLOT_JS, title)
    if traces is None or len(traces) != len(live.stream.keys):
        return None
    return dict(zip(live.stream.keys, traces, strict=True))


def open_folder(page: Any, name: str) -> None:
    page.get_by_text(name, exact=True).first.click()


def show_tab(page: Any, name: str) -> None:
    """Bring a tab of the right panel to the front (only the front one is in the page)."""
    page.get_by_role("tab", name=name).click()


def fill_number(page: Any, label: str, value: float) -> None:
    box = page.locator(f'[id="{control_id(page, label)}"]')
    type_into(box, f"{value:g}", paste=True)
    box.press("Enter")


def table_text(page: Any) -> str:
    """The rows of the whole-run preview table as the page shows them."""
    table = page.locator("table").filter(has_text="peak abs thrust T1").first
    return table.inner_text()


def without_meta(cfg: config.RunConfig) -> dict[str, Any]:
    data = to_dict(cfg)
    data.pop("meta")
    return data


def test_changing_r_u_changes_the_preview_table(page: Any, dash: Any) -> None:
    show_tab(page, "Status and preview")
    poll("the first preview", lambda: page.get_by_text("peak abs thrust T1").count())
    before = table_text(page)
    open_folder(page, "MPC exact values")
    fill_number(page, "R u =", 2.0)
    poll("R u = 2 to be accepted", lambda: dash.runner.latest_config().mpc.r[0] == 2.0)
    after = poll("the table to show the new preview",
                 lambda: (text := table_text(page)) != before and not dash.tune.preview.pending
                 and text)
    preview = dash.tune.preview.latest()
    assert preview.cfg.mpc.r[0] == 2.0
    peak = abs(preview.metrics["peak_thrust_norm"][0])
    assert f"{peak:.3f}" in after
    show_tab(page, "Live plots")
    # The dashed preview over the whole live window (sampled at its times), no baseline yet.
    lines = poll("the dashed preview in the thrust plot",
                 lambda: (p := plot(page, THRUST, dash)) and p["T1 preview"]["n"] > 10
                 and p["T1 preview"]["finite"] == p["T1 preview"]["n"] and p)
    assert lines["T1 baseline"]["finite"] == 0


def test_pin_baseline_then_change_then_clear(page: Any, dash: Any, tmp_path: Path) -> None:
    show_tab(page, "Status and preview")
    poll("the first preview", lambda: page.get_by_text("peak abs thrust T1").count())
    page.get_by_role("button", name="Pin baseline", exact=True).click()
    pinned = poll("a baseline", dash.tune.baseline.get)
    assert pinned.cfg.mpc.r[0] == 20.0
    open_folder(page, "MPC exact values")
    fill_number(page, "R u =", 1.0)
    poll("the preview of R u = 1", lambda: (p := dash.tune.preview.latest()) is not None
         and p.cfg.mpc.r[0] == 1.0)
    poll("baseline / current / change columns",
         lambda: page.get_by_text("change", exact=True).count())
    row = page.locator("tr").filter(has_text="peak abs thrust T1").first
    cells = poll("the T1 row", lambda: (c := row.locator("td").all_inner_texts()) and len(c) == 4
                 and c)
    base, current = dash.tune.baseline.get(), dash.tune.preview.latest()
    assert cells[1] == f"{abs(base.metrics['peak_thrust_norm'][0]):.3f}"
    assert cells[2] == f"{abs(current.metrics['peak_thrust_norm'][0]):.3f}"
    assert cells[1] != cells[2]
    show_tab(page, "Live plots")
    title = THRUST
    lines = poll("grey baseline lines in the page",
                 lambda: (p := plot(page, title, dash)) and p["T1 baseline"]["n"] > 10
                 and p["T1 baseline"]["finite"] == p["T1 baseline"]["n"] and p)
    assert lines["T1 baseline"]["sum"] != lines["T1 preview"]["sum"]
    with page.expect_download() as info:
        page.get_by_role("button", name="Export baseline", exact=True).click()
    path = tmp_path / "baseline.json"
    info.value.save_as(path)
    assert info.value.suggested_filename.startswith("spiral-baseline")
    assert without_meta(config.loads(path.read_bytes())) == without_meta(pinned.cfg)
    page.get_by_role("button", name="Clear baseline", exact=True).click()
    poll("the baseline gone", lambda: dash.tune.baseline.get() is None)
    poll("the baseline lines empty", lambda: (p := plot(page, title, dash))
         and p["T1 baseline"]["finite"] == 0)
    show_tab(page, "Status and preview")
    poll("a single preview column", lambda: page.get_by_text("change", exact=True).count() == 0)


def differing(a: config.RunConfig, b: config.RunConfig) -> dict[str, tuple[Any, Any]]:
    """The leaves (dotted paths) whose values differ between two configs, meta aside."""
    def flat(obj: Any, path: str = "") -> dict[str, Any]:
        if isinstance(obj, dict):
            return {k: v for key, val in obj.items() for k, v in flat(val, f"{path}{key}.").items()}
        return {path.rstrip("."): obj}

    fa, fb = flat(without_meta(a)), flat(without_meta(b))
    return {k: (fa.get(k), fb.get(k)) for k in sorted(fa.keys() | fb.keys())
            if fa.get(k) != fb.get(k)}


def test_tuning_fills_the_pareto_front_and_load_selected_applies_a_trial(
        page: Any, dash: Any, tmp_path: Path) -> None:
    dash.runner.pause()  # the page acts faster without a playing scene to render
    open_folder(page, "Tune")
    fill_number(page, "Trials", 6)
    fill_number(page, "Workers", 1)
    poll("6 trials, 1 worker", lambda: dash.tune.trials.value == 6
         and dash.tune.workers.value == 1)
    # The job is held open after its trials until the second click has been refused: on a
    # quiet machine six trials finish in about 3 s, sooner than a click can reach the server,
    # and a finished job rightly takes a new start.
    gate = threading.Event()
    real = dash.tune.job._tuner

    def held(request: Any, on_trial: Any, stop: Any) -> None:
        real(request, on_trial, stop)
        gate.wait(PATIENCE)

    dash.tune.job._tuner = held
    page.get_by_role("button", name="Start tuning", exact=True).click()
    poll("the job to start", lambda: dash.tune.job.state().job == 1)
    before = dash.runner.snapshot()
    dash.runner.play()  # the live simulation keeps running beside the tuner
    page.get_by_role("button", name="Start tuning", exact=True).click()  # while it runs
    poll("the refusal", lambda: page.get_by_text("Tuning refused").count())
    assert page.get_by_text(re.compile("a tuning job is already running")).count()
    assert dash.tune.job.state().job == 1
    gate.set()
    st = poll("6 finished trials", lambda: (s := dash.tune.job.state()).state == "finished"
              and s, timeout=300.0)
    assert len(st.trials) == 6 and st.front
    after = dash.runner.snapshot()  # moved on (or looped back to the start)
    assert (after.run_id, after.t) > (before.run_id, before.t)
    dash.runner.pause()
    show_tab(page, "Status and preview")  # the second status line: the run's status there
    poll("the status line", lambda: page.get_by_text("tuning finished: 6 / 6 trials").count() >= 2)
    poll("points on the Pareto front in the page",
         lambda: (p := plotly_plot(page, "Pareto front", dash.tune.pareto_plot))
         and p["feasible"]["n"] + p["infeasible"]["n"] == 6 and p["front"]["n"] == len(st.front))
    assert page.get_by_text(re.compile(r"tuning finished: 6 / 6 trials")).count()
    # The last option: unless the front has one point, not the one the dropdown starts on.
    want = dash.tune.job.state().trials[sorted(st.front, key=lambda i: st.trials[i].values)[-1]]
    control = page.locator(f'[id="{control_id(page, "Pareto configs")}"]')
    control.click()
    page.get_by_role("option", name=re.compile(f"^trial {want.number}:")).click()
    # What the page shows is what it chose; wait until the server has the same. A starved page
    # once sent an option other than the one clicked (likely the one beside it: the list moved
    # under the pointer), and the default choice alone satisfied a wait for "a selection".
    poll("the page's choice at the server", lambda: (v := control.input_value())
         .startswith("trial ") and v == str(dash.tune.pareto_configs.value))
    trial = dash.tune.job.state().trials[dash.tune.selected_trial()]
    # A starved page has been seen to lose a click (no event reached the server): click
    # again, at most twice more, only when the trial is not running a third of the patience on.
    for attempt in range(3):
        run_before = dash.runner.snapshot().run_id
        page.get_by_role("button", name="Load selected", exact=True).click()
        try:
            poll("the trial's config running", lambda: without_meta(dash.runner.snapshot().cfg)
                 == without_meta(trial.cfg), timeout=PATIENCE / 3)
            break
        except AssertionError:
            if attempt == 2:
                snap = dash.runner.snapshot()
                raise AssertionError(
                    f"trial {trial.number} not running after 3 clicks: run {run_before} -> "
                    f"{snap.run_id} (a load restarts the run), selection "
                    f"{dash.tune.pareto_configs.value!r}, fields that differ: "
                    f"{differing(snap.cfg, trial.cfg)}") from None
    with page.expect_download() as info:
        page.get_by_role("button", name="Export config", exact=True).click()
    path = tmp_path / "exported.json"
    info.value.save_as(path)
    assert without_meta(config.loads(path.read_bytes())) == without_meta(trial.cfg)


def test_tight_rate_limits_make_constraint_activity_cells_active(page: Any, dash: Any) -> None:
    def activity() -> dict[str, dict[str, Any]] | None:
        return plotly_plot(page, "Constraint activity", dash.tune.activity_plot)

    show_tab(page, "Status and preview")
    poll("the Constraint activity plot", activity)
    dash.runner.pause()  # a software-rendered page scrolls the panel slowly while it plays
    open_folder(page, "Limits")
    open_folder(page, "Limits exact values")
    page.get_by_text("du min =").first.wait_for()
    dash.runner.play()
    fill_number(page, "du min =", -0.05)
    fill_number(page, "du max =", 0.05)
    poll("du limited to +-0.05", lambda: (lim := dash.runner.snapshot().cfg.limits)
         .dnu_min[0] == -0.05 and lim.dnu_max[0] == 0.05)
    dash.runner.reset()  # from the start, where the spiral asks for the largest speed change
    traces = poll("active cells in the page's heatmap",
                  lambda: (p := activity()) and p["activity"]["nonzero"] and p)
    assert traces["activity"]["nonzero"] > 0
