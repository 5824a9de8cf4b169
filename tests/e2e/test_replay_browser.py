"""Replay and comparison with a recording, in headless Chromium: the time slider moves the
vehicle and the plots' cursor (a vertical line at the replay's time, in a window around it),
Play advances it, and a recording opened from the page's file chooser is drawn as the ghost
beside the live run. Every page is watched for page and console errors from before its first
navigation (``tests/e2e/conftest.py``): any fails the test."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import extra, poll
from test_browser import (
    LOAD_MS,
    PATIENCE,
    PRESETS,
    VIEWPORT,
    choose_file,
    control_id,
    start_dashboard,
)

from uuv_dash import config
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.presets import load_preset
from uuv_dash.recording.writer import record_run
from uuv_dash.sim import Simulation

pytestmark = [pytest.mark.e2e, pytest.mark.xdist_group("browser")]

THRUST_TITLE = "Normalised thrust"
PLOTLY_SERIES = """(ghost) => {
  // The plotly thrust plot: the right end of its window (the last time of its T1 trace) and
  // how many samples it draws of T1, or of the ghost's T1 (plots.py: the thrusters' traces,
  // then the comparison's in the same order; a ghost trace is renamed after its run).
  for (const gd of document.querySelectorAll('.js-plotly-plot')) {
    if (!gd._fullData || !gd.data || !gd.data.length || gd.data[0].name !== 'T1') continue;
    const x = gd._fullData[0].x || [];
    let n = 0;
    while (n < gd.data.length && /^T[0-9]+$/.test(gd.data[n].name || '')) n += 1;
    const line = gd._fullData[ghost ? n : 0];
    if (!line) return null;
    return {end: x.length ? x[x.length - 1] : null,
            drawn: line.visible === true ? (line.x || []).length : 0};
  }
  return null;
}"""
UPLOT_SERIES = """([title, index]) => {
  // The uPlot chart titled ``title...``: the right end of its window (its x, data[0]), how
  // many finite samples its series ``index`` draws, and where its last series, the replay's
  // cursor, is drawn: the times of its finite samples (uplots.CURSOR_SERIES).
  const charts = Object.values((window.__viserTestpoints || {}).uplots || {});
  for (const {chart} of charts) {
    const t = chart.root.querySelector('.u-title');
    if (!t || !t.textContent.startsWith(title)) continue;
    const x = Array.from(chart.data[0] || []), y = Array.from(chart.data[index] || []);
    const cursor = Array.from(chart.data[chart.data.length - 1] || []);
    return {end: x.length ? x[x.length - 1] : null,
            drawn: y.filter(Number.isFinite).length,
            cursor: x.filter((_, i) => Number.isFinite(cursor[i]))};
  }
  return null;
}"""


def thrust_plot(page: Any, dash: Any, line: str = "T1") -> dict[str, Any] | None:
    """The page's thrust plot: the right end of its window (``end``) and the samples it draws
    of ``line`` (``T1``, or ``T1 (comparison)``: the ghost's), read from the uPlot charts when
    the dashboard has them (by the labels of its own chart spec), else from plotly's."""
    charts = getattr(dash, "charts", None)
    if charts is not None:
        spec = next(c for c in charts.charts if (c.title or "").startswith(THRUST_TITLE))
        index = 1 + [ln.label for ln in spec.lines].index(line)
        return page.evaluate(UPLOT_SERIES, [THRUST_TITLE, index])  # type: ignore[no-any-return]
    return page.evaluate(PLOTLY_SERIES, line != "T1")  # type: ignore[no-any-return]


def plot_end(page: Any, dash: Any) -> float | None:
    got = thrust_plot(page, dash)
    return None if got is None or not got["drawn"] else got["end"]


def plot_cursor(page: Any, dash: Any) -> float | None:
    """The time at which the page's thrust chart draws the replay's cursor (None: none). It
    is one vertical line: two samples at one time."""
    got = thrust_plot(page, dash)
    if got is None or not got["cursor"]:
        return None
    first, last = got["cursor"][0], got["cursor"][-1]
    assert len(got["cursor"]) == 2 and first == last, got["cursor"]
    return float(first)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cfg = config.with_values(load_preset("spiral", PRESETS), {"sim.duration": 8.0})
    records = Simulation(cfg).run()
    path = tmp_path_factory.mktemp("replay") / "spiral.mcap"
    record_run(path, cfg, records, json_safe(metrics(records, cfg)))
    return path


def _start(replay: Path | None) -> Any:
    return start_dashboard(replay=str(replay) if replay else None)


@pytest.fixture
def page(contexts: Any) -> Any:
    """A page in a watched context (its errors fail the test), not yet navigated."""
    context = contexts(viewport=VIEWPORT)
    context.set_default_timeout(PATIENCE * 1000)
    return context.new_page()


def _open(page: Any, dash: Any) -> None:
    page.goto(f"http://127.0.0.1:{dash.port}", timeout=LOAD_MS)
    page.get_by_text("Replay time", exact=True).first.wait_for(timeout=LOAD_MS)
    poll("the browser to register", lambda: len(dash.server.get_clients()) == 1)


def test_the_time_slider_moves_the_vehicle_and_the_plots(page: Any, recording: Path) -> None:
    from uuv_dash.dashboard.scene import to_display

    dash = _start(recording)
    try:
        _open(page, dash)
        data = dash.recordings.data
        assert dash.recordings.mode == "replay" and not dash.runner.snapshot().playing
        poll("the plots at the replay's start",
             lambda: (end := plot_end(page, dash)) is None or end <= 0.11)
        thumb = page.locator(f'[id="{control_id(page, "Replay time")}"] [role=slider]')
        thumb.focus()
        for _ in range(25):
            page.keyboard.press("ArrowRight")  # 25 steps of the 0.1 s period: t = 2.5 s
        poll("the replay at 2.5 s", lambda: abs(dash.recordings.clock.t - 2.5) < 1e-6)
        k = data.index(2.5)
        want = to_display(data.arrays["eta"][k, :3])
        poll("the vehicle at the recorded pose of 2.5 s",
             lambda: np.allclose(dash.scene.vehicle.frame.position, want, atol=1e-6))
        # The plots show the whole (8 s) recording around the cursor, which is at 2.5 s.
        poll("the plots' cursor at 2.5 s",
             lambda: (at := plot_cursor(page, dash)) is not None and abs(at - 2.5) < 1e-4)
        assert plot_end(page, dash) == pytest.approx(data.duration)
        # back: the vehicle returns; Play then advances the replay and the plots with it
        thumb.focus()
        for _ in range(10):
            page.keyboard.press("ArrowLeft")
        poll("the replay at 1.5 s", lambda: abs(dash.recordings.clock.t - 1.5) < 1e-6)
        want = to_display(data.arrays["eta"][data.index(1.5), :3])
        poll("the vehicle back at 1.5 s",
             lambda: np.allclose(dash.scene.vehicle.frame.position, want, atol=1e-6))
        poll("the plots' cursor back at 1.5 s",
             lambda: (at := plot_cursor(page, dash)) is not None and abs(at - 1.5) < 1e-4)
        page.get_by_role("button", name="Play replay", exact=True).click()
        poll("the replay to play on", lambda: dash.recordings.clock.t > 2.0)
        poll("the plots' cursor to follow", lambda: (plot_cursor(page, dash) or 0.0) > 2.0)
        page.get_by_role("button", name="Pause replay", exact=True).click()
        poll("the replay to pause", lambda: not dash.recordings.clock.playing)
        assert not dash.runner.snapshot().playing  # the live run waited meanwhile
        page.get_by_role("button", name="Back to live", exact=True).click()
        poll("the live run playing again", lambda: dash.runner.snapshot().playing)
    finally:
        dash.stop()


def test_a_recording_opened_in_the_page_as_the_comparison_ghost(page: Any,
                                                               recording: Path) -> None:
    dash = _start(None)
    try:
        _open(page, dash)
        assert dash.recordings.mode == "live"
        poll("no ghost yet", lambda: (g := thrust_plot(page, dash, "T1 (comparison)")) is not None
             and not g["drawn"])
        choose_file(page, "Open recording", {"name": recording.name,
                                             "mimeType": "application/octet-stream",
                                             "buffer": recording.read_bytes()})
        poll("the recording open", lambda: dash.recordings.mode == "replay")
        # The ghost is drawn at the live run's times: the live run from t = 0 again, so that
        # its window meets the 8 s recording (a slow page load leaves it well past 8 s).
        run_id = dash.runner.snapshot().run_id
        dash.runner.reset()
        poll("the live run back at the start", lambda: dash.runner.snapshot().run_id > run_id)
        page.get_by_role("button", name="Compare with recording", exact=True).click()
        poll("the comparison mode", lambda: dash.recordings.mode == "compare")
        poll("the live run playing", lambda: dash.runner.snapshot().playing)
        poll("the recording drawn as the ghost in the plots",
             lambda: (g := thrust_plot(page, dash, "T1 (comparison)")) is not None
             and g["drawn"] > 0)
        drawn = dash.recordings.present(dash.runner.snapshot(), 0.0)  # what the page draws
        assert drawn.ghost is not None and drawn.ghost.controller == "recording (mpc-smc)"
        assert dash.scene.ghost.frame.visible
    finally:
        dash.stop()


def test_a_bad_recording_from_the_page_is_refused_and_the_run_goes_on(
        page: Any, recording: Path) -> None:
    expect = extra("playwright.sync_api").expect
    dash = _start(None)
    try:
        _open(page, dash)
        before = dash.runner.snapshot()
        data = recording.read_bytes()
        choose_file(page, "Open recording", {"name": "cut.mcap",
                                             "mimeType": "application/octet-stream",
                                             "buffer": data[: len(data) // 2]})
        expect(page.get_by_text("Recording rejected: cut.mcap").first).to_be_visible()
        expect(page.get_by_text(re.compile(r"cut\.mcap: not a readable uuv-dash recording"))
               .first).to_be_visible()
        poll("the live run going on", lambda: dash.runner.snapshot().t > before.t + 0.5)
        assert dash.recordings.mode == "live" and dash.recordings.data is None
        assert dash.runner.snapshot().run_id == before.run_id
    finally:
        dash.stop()
