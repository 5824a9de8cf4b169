"""The uPlot live charts (uuv_dash.dashboard.uplots): specs and data on synthetic snapshots, and
the render loop's refresh of them (no browser)."""

from __future__ import annotations

import dataclasses
from contextlib import contextmanager

import numpy as np
import pytest
from test_dashboard_plots import N, run_view, snapshot

from uuv_dash.dashboard import uplots


def by_label(chart: uplots.Chart, data: tuple[np.ndarray, ...]) -> dict[str, np.ndarray]:
    """The chart's lines by label (``data``: x, the lines, the replay cursor)."""
    return {line.label: y for line, y in zip(chart.lines, data[1:-1], strict=True)}


def test_every_chart_has_one_array_per_series_of_the_window_length() -> None:
    snap = snapshot(ghost=run_view("pid"))
    for chart in uplots.live_charts(5):
        data = uplots.chart_data(chart, snap)
        assert len(data) == len(chart.series()) == len(chart.lines) + 2  # x ... cursor
        assert all(len(y) == N for y in data)
        assert np.isnan(data[-1]).all()  # a live run: no cursor drawn
        assert chart.series()[-1] == uplots.CURSOR_SERIES
        np.testing.assert_array_equal(data[0], snap.main.t)
    titles = [c.title for c in uplots.live_charts(5) if c.title]
    assert titles[:2] == ["Normalised thrust (|T| > 1: saturation)",
                          "Speed jump: command change per sample (band: limits)"]
    assert len(titles) == 5


@pytest.mark.parametrize("n", [4, 5, 8])
def test_thrust_takes_any_number_of_thrusters_with_the_saturation_lines(n: int) -> None:
    main = run_view()
    thrust = np.linspace(-1.5, 1.5, N)[:, None] * np.arange(1, n + 1) / n
    main = dataclasses.replace(main, thrust=thrust)
    snap = snapshot(main=main)
    assert uplots.n_thrusters(snap) == n
    [chart] = uplots.thrust_charts(n)
    got = by_label(chart, uplots.chart_data(chart, snap))
    for i in range(n):
        np.testing.assert_array_equal(got[f"T{i + 1}"], thrust[:, i])
        assert np.isnan(got[f"T{i + 1} (comparison)"]).all()  # no comparison: nothing drawn
        assert np.isnan(got[f"T{i + 1} preview"]).all()
        assert np.isnan(got[f"T{i + 1} baseline"]).all()
    assert (got["saturation (+-1)"] == 1.0).all() and (got["-1 saturation"] == -1.0).all()


def test_comparison_is_lock_step_and_capped_and_overlays_sample_the_window() -> None:
    ghost = run_view("backstepping", scale=30.0)
    preview = dataclasses.replace(run_view(n=4 * N), t=0.1 * np.arange(0, 4 * N))
    snap = snapshot(ghost=ghost)
    [chart] = uplots.thrust_charts(5)
    got = by_label(chart, uplots.chart_data(chart, snap, preview=preview, baseline=None))
    np.testing.assert_array_equal(got["T4 (comparison)"], np.clip(ghost.thrust[:, 3], -3, 3))
    assert got["T4 (comparison)"].max() == 3.0
    # The preview's run is sampled at the live window's times (t = 0.1 .. 5.0).
    expect = np.interp(snap.main.t, preview.t, preview.thrust[:, 2])
    np.testing.assert_allclose(got["T3 preview"], expect)
    assert np.isnan(got["T3 baseline"]).all()


def test_limit_bands_follow_the_config() -> None:
    snap = snapshot()
    lim = snap.cfg.limits
    for k, chart in enumerate(uplots.velocity_charts() + uplots.jump_charts()):
        data = uplots.chart_data(chart, snap)
        [(hi, lo)] = chart.bands
        i = k % 4
        los, his = (lim.nu_min, lim.nu_max) if chart.key == "velocity" else \
            (lim.dnu_min, lim.dnu_max)
        assert (data[hi + 1] == his[i]).all() and (data[lo + 1] == los[i]).all()
        assert chart.uplot_bands() == ({"series": (hi + 1, lo + 1), "fill": uplots.BAND_FILL},)


def test_the_legend_names_each_overlay_kind_once_and_overlays_do_not_autoscale() -> None:
    [chart] = uplots.thrust_charts(5)
    series = chart.series()[1:-1]
    assert chart.series()[-1]["class"] == uplots.NO_LEGEND  # the cursor
    shown = [s["label"] for s in series if s.get("class") != uplots.NO_LEGEND]
    assert shown == ["T1", "T2", "T3", "T4", "T5", "saturation (+-1)",
                     *uplots.OVERLAY_KINDS.values()]
    for s, line in zip(series, chart.lines, strict=True):
        assert (s.get("auto") is False) == (line.kind in uplots.OVERLAY_KINDS)
    assert all("dash" in s for s, line in zip(series, chart.lines, strict=True)
               if line.kind in ("ghost", "preview"))
    assert all(s["stroke"] == uplots.BASELINE_COLOR for s, line
               in zip(series, chart.lines, strict=True) if line.kind == "baseline")


def test_the_render_loop_refreshes_the_charts_with_the_scene_inside_one_atomic_block() -> None:
    from support import poll

    from uuv_dash.config import RunConfig
    from uuv_dash.dashboard.server import Dashboard

    dash = Dashboard(RunConfig(), port=0, playing=False)
    assert dash.plot_period == pytest.approx(dash.scene_period)  # refreshed with the scene
    dash.runner.start()
    try:
        poll("a first snapshot", lambda: dash.runner.snapshot().seq >= 0)
        atomic, depth, sent = dash.server.atomic, [0], []

        @contextmanager
        def counted():
            depth[0] += 1
            with atomic():
                yield
            depth[0] -= 1

        assert dash.charts is not None
        refresh = dash.charts.refresh
        dash.server.atomic = counted  # type: ignore[method-assign]
        dash.charts.refresh = lambda *a: (sent.append(depth[0]), refresh(*a))[1]  # type: ignore
        dash.server.get_clients = lambda: {0: object()}  # type: ignore[method-assign]
        dash._frame_cameras = lambda s: None  # type: ignore[method-assign]
        dash._next_plot, dash._last_status = 100.0, 100.0
        dash._tick(100.0)
        assert sent == [1]
        dash._tick(100.0 + dash.plot_period)
        assert sent == [1, 1]
        assert len(dash.charts.handles) == len(uplots.live_charts(5))
    finally:
        dash.stop()


def test_a_replay_cursor_is_a_vertical_line_at_now_and_leaves_every_line_as_drawn() -> None:
    main = dataclasses.replace(run_view(), now=19)  # t[19] = 2.0 s, the window goes on to 5 s
    snap = snapshot(main=main, ghost=run_view("pid"))
    for chart in uplots.live_charts(5):
        data = uplots.chart_data(chart, snap)
        x, lines, cursor = data[0], data[1:-1], data[-1]
        assert all(len(y) == N + 2 for y in data)
        # two more samples at the cursor's time, after its own
        np.testing.assert_array_equal(x, np.insert(main.t, 20, [2.0, 2.0]))
        assert (np.diff(x) >= 0).all()  # uPlot's x stays sorted
        live = uplots.chart_data(chart, snapshot(main=dataclasses.replace(main, now=None),
                                                 ghost=run_view("pid")))
        for y, before in zip(lines, live[1:-1], strict=True):
            np.testing.assert_array_equal(np.delete(y, [20, 21]), before)
            np.testing.assert_array_equal(y[20:22], [before[19], before[19]])
        # the cursor: only those two samples, from the lowest to the highest value of the
        # chart's run and limit lines
        assert np.isfinite(cursor).sum() == 2 and np.isfinite(cursor[20:22]).all()
        spanned = np.concatenate([y for ln, y in zip(chart.lines, live[1:-1], strict=True)
                                  if ln.kind in ("main", "const")])
        spanned = spanned[np.isfinite(spanned)]
        lo, hi = (spanned.min(), spanned.max()) if len(spanned) else (-1.0, 1.0)  # no force
        if lo == hi:  # a flat chart (the heading error here): a unit either side
            lo, hi = lo - 1.0, hi + 1.0
        np.testing.assert_array_equal(cursor[20:22], [lo, hi])


def test_a_cursor_on_a_chart_with_nothing_finite_spans_a_default_range() -> None:
    nan = np.full((N, 4), np.nan)
    main = dataclasses.replace(run_view(), nu_cmd=nan, nu=nan, now=0)
    [chart] = [c for c in uplots.velocity_charts()][:1]
    chart = dataclasses.replace(chart, lines=chart.lines[:2], bands=())  # command, actual
    data = uplots.chart_data(chart, snapshot(main=main))
    np.testing.assert_array_equal(data[-1][1:3], [-1.0, 1.0])
    assert data[0][0] == data[0][1] == data[0][2] == 0.1
