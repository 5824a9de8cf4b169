"""The live time-series plots on viser's uPlot charts: specs and data, pure and testable.

A live plot (thrust, speed jump, velocity, tracking error, force) is one or more uPlot charts
(one per degree of freedom where the plotly version had subplot rows). A chart is a list of
:class:`Line` s; every line is drawn over the main run's time window, which is the chart's one
x array (uPlot aligns all series on it):

* ``main``: a signal of the live run;
* ``ghost``: the same signal of the lock-step comparison run (dashed; NaN when there is none);
* ``preview`` / ``baseline``: the whole-run preview (dashed, the signal's colour) and the pinned
  baseline (grey), sampled at the window's times (NaN where there is none);
* ``const``: a limit line from the config (the +-1 saturation, the velocity and increment
  limits; a pair of them is filled as the allowed band);
* and last, on every chart, the replay's cursor (:data:`CURSOR_SERIES`): a vertical line at
  the replay's time, whose window then holds the periods around it (``RunView.now``).

The series list of a chart is fixed for a given number of thrusters, so a refresh only sends
new data (``uplot-react`` then calls ``setData``: no chart is rebuilt, the user's zoom stays).
NaN samples are not drawn (the canvas skips them), which is how a line that has nothing to show
stays empty without changing the series list.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uuv_dash.config import DOF_NAMES, RunConfig
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.runner import Snapshot

Array = np.ndarray
Get = Callable[[RunView], Array]
COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
          "#bcbd22", "#7f7f7f", "#d62728")
"""Thruster colours, cycled for vehicles with more thrusters."""
CMD_COLOR, ACTUAL_COLOR, GHOST_COLOR = "#1f77b4", "#2ca02c", "#9467bd"
LIMIT_COLOR, BAND_FILL = "#d62728", "rgba(214, 39, 40, 0.08)"
PREVIEW_DASH, GHOST_DASH, LIMIT_DASH = (6.0, 4.0), (3.0, 3.0), (2.0, 3.0)
BASELINE_COLOR = "#9e9e9e"
DOF_UNITS = ("m/s", "m/s", "m/s", "rad/s")
ERROR_NAMES = ("e_x", "e_y", "e_z", "e_psi")
FORCE_NAMES = ("X", "Y", "Z", "N")
FORCE_UNITS = ("N", "N", "N", "N m")
OVERLAY_KINDS = {"ghost": "comparison (dashed)", "preview": "whole-run preview (dashed)",
                 "baseline": "baseline (grey)"}
"""Line kinds drawn over the live run, with their legend labels."""
NO_LEGEND = "uuv-nolegend"
"""CSS class of a series kept out of the legend (:data:`LEGEND_CSS`)."""
LEGEND_CSS = f"<style>.uplot .u-legend tr.{NO_LEGEND} {{ display: none; }}</style>"
"""Put on the page once (``gui.add_html``): uPlot gives a series' ``class`` to its legend row."""
CURSOR_COLOR = "#212121"
CURSOR_SERIES: dict[str, Any] = {
    "label": "replay time", "stroke": CURSOR_COLOR, "width": 1.5, "points": {"show": False},
    "spanGaps": False, "auto": False, "class": NO_LEGEND}
"""Every chart's last series: the replay's cursor, a vertical line at the replay's time (NaN,
nothing drawn, beside a live run). uPlot has one x array per chart and no marker lines, so
the line is two samples at the cursor's time, from the bottom to the top of what the chart's
run and limits span; the other series repeat their value there, so they draw as before."""
GHOST_THRUST_CAP = 3.0
"""A comparison's thrust is drawn clipped to +-3: backstepping demands tens, which would
flatten the main run's traces (the axis follows the main run and the +-1 lines)."""


@dataclass(frozen=True)
class Line:
    """One series of a chart.

    ``kind``: ``main``, ``ghost``, ``preview``, ``baseline`` (``get`` of that run) or
    ``const`` (``value`` of the config).
    """

    label: str
    kind: str
    style: dict[str, Any]
    get: Get | None = None
    value: Callable[[RunConfig], float] | None = None


@dataclass(frozen=True)
class Chart:
    """One uPlot chart: its lines, a title (the first chart of a plot), the y label, the
    pairs of line indices filled as a band, its height (px), whether it shows the legend and
    the x axis."""

    key: str
    title: str | None
    ylabel: str
    lines: tuple[Line, ...]
    height: int
    bands: tuple[tuple[int, int], ...] = ()
    legend: bool = True
    xaxis: bool = True

    def series(self) -> tuple[dict[str, Any], ...]:
        """uPlot's series options: the x series first.

        The legend names each kind of overlay once (its first line, labelled by kind: the
        legend of a thrust chart with five thrusters would otherwise hold 20 more entries);
        the others carry :data:`NO_LEGEND`. Overlays do not take part in the y autoscale (the
        axis follows the live run and its limits, and NaN, "nothing to draw", would void it).
        """
        out: list[dict[str, Any]] = [{"label": "t (s)"}]
        named: set[str] = set()
        for line in self.lines:
            entry = {"label": line.label, "points": {"show": False}, "spanGaps": False,
                     **line.style}
            if line.kind in OVERLAY_KINDS:
                entry["auto"] = False
                if line.kind in named:
                    entry["class"] = NO_LEGEND
                else:
                    named.add(line.kind)
                    entry["label"] = OVERLAY_KINDS[line.kind]
            elif line.kind == "const" and "const" in named:
                entry["class"] = NO_LEGEND
            elif line.kind == "const":
                named.add("const")
            out.append(entry)
        out.append(CURSOR_SERIES)
        return tuple(out)

    def uplot_bands(self) -> tuple[dict[str, Any], ...] | None:
        if not self.bands:
            return None
        # uPlot's band series indices count the x series as 0.
        return tuple({"series": (hi + 1, lo + 1), "fill": BAND_FILL} for hi, lo in self.bands)

    def axes(self) -> tuple[dict[str, Any], ...]:
        x: dict[str, Any] = {"label": "t (s)", "size": 30, "labelSize": 14} if self.xaxis \
            else {"show": False}
        return (x, {"label": self.ylabel, "size": 46, "labelSize": 14})


def column(attr: str, i: int) -> Get:
    """The getter of column ``i`` of a run's ``attr`` history ((n, k) array)."""
    def get(run: RunView) -> Array:
        return getattr(run, attr)[:, i]
    return get


def _ghost_thrust(i: int) -> Get:
    def get(run: RunView) -> Array:
        return np.clip(run.thrust[:, i], -GHOST_THRUST_CAP, GHOST_THRUST_CAP)
    return get


def _line(color: str, width: float = 1.5, dash: Sequence[float] | None = None
          ) -> dict[str, Any]:
    style: dict[str, Any] = {"stroke": color, "width": width}
    if dash is not None:
        style["dash"] = tuple(dash)
    return style


def _shadows(label: str, get: Get, color: str, *, ghost: bool = True,
             ghost_color: str | None = None) -> list[Line]:
    """The comparison, preview and baseline lines of one signal."""
    out = []
    if ghost:
        out.append(Line(f"{label} (comparison)", "ghost",
                        _line(ghost_color or color, 1.0, GHOST_DASH), get))
    out.append(Line(f"{label} preview", "preview", _line(color, 1.5, PREVIEW_DASH), get))
    out.append(Line(f"{label} baseline", "baseline", _line(BASELINE_COLOR, 2.0), get))
    return out


def _limits(lo: Callable[[RunConfig], float], hi: Callable[[RunConfig], float],
            first: int) -> tuple[list[Line], tuple[int, int]]:
    """The (upper, lower) limit lines at indices ``first``, ``first + 1`` and their band."""
    style = _line(LIMIT_COLOR, 1.0, LIMIT_DASH)
    return ([Line("limits", "const", style, value=hi),
             Line("lower limit", "const", style, value=lo)], (first, first + 1))


# --- the plots ----------------------------------------------------------------------------------


def thrust_charts(n_thrusters: int, names: Sequence[str] = ()) -> tuple[Chart, ...]:
    """Normalised thrust of each thruster (``names``, the vehicle's; T1..Tn where not given)
    with the +-1 saturation lines."""
    lines: list[Line] = []
    shadows: list[Line] = []
    for i in range(n_thrusters):
        color = COLORS[i % len(COLORS)]
        name = names[i] if len(names) == n_thrusters else f"T{i + 1}"
        lines.append(Line(name, "main", _line(color), column("thrust", i)))
        shadows += _shadows(name, _ghost_thrust(i), color)
    sat = _line(LIMIT_COLOR, 1.0, LIMIT_DASH)
    lines += [Line("saturation (+-1)", "const", sat, value=lambda c: 1.0),
              Line("-1 saturation", "const", sat, value=lambda c: -1.0)]
    return (Chart("thrust", "Normalised thrust (|T| > 1: saturation)", "T (-)",
                  tuple(lines + shadows), 230),)


def _dof_charts(key: str, title: str, rows: Sequence[tuple[str, str]],
                signals: Callable[[int], list[Line]],
                limits: Callable[[int], tuple[Callable, Callable]] | None,
                height: int = 112) -> tuple[Chart, ...]:
    """One chart per row (a DOF): its signals, then the limit band if any."""
    charts = []
    for i, (name, unit) in enumerate(rows):
        lines = signals(i)
        bands: tuple[tuple[int, int], ...] = ()
        if limits is not None:
            extra, band = _limits(*limits(i), len(lines))
            lines += extra
            bands = (band,)
        last = i == len(rows) - 1
        charts.append(Chart(key, title if i == 0 else None, f"{name} ({unit})", tuple(lines),
                            height + (28 if i == 0 else 0) + (30 if last else 0), bands,
                            legend=i == 0, xaxis=last))
    return tuple(charts)


def jump_charts() -> tuple[Chart, ...]:
    """Per DOF: the command change per control sample and its limits dnu_min, dnu_max."""
    def signals(i: int) -> list[Line]:
        get = column("dnu_cmd", i)
        return [Line("jump", "main", _line(CMD_COLOR), get),
                *_shadows("jump", get, CMD_COLOR, ghost_color=GHOST_COLOR)]

    return _dof_charts("jump", "Speed jump: command change per sample (band: limits)",
                       [(f"d{d}", u) for d, u in zip(DOF_NAMES, DOF_UNITS, strict=True)],
                       signals, lambda i: (lambda c, i=i: c.limits.dnu_min[i],
                                           lambda c, i=i: c.limits.dnu_max[i]))


def velocity_charts() -> tuple[Chart, ...]:
    """Per DOF: commanded (wide, pale) and actual velocity, and the band [nu_min, nu_max]."""
    def signals(i: int) -> list[Line]:
        cmd, act = column("nu_cmd", i), column("nu", i)
        return [Line("command", "main", _line("rgba(31, 119, 180, 0.45)", 4.0), cmd),
                Line("actual", "main", _line(ACTUAL_COLOR), act),
                Line("command (comparison)", "ghost", _line(CMD_COLOR, 1.0, GHOST_DASH), cmd),
                *_shadows("actual", act, ACTUAL_COLOR, ghost_color=GHOST_COLOR)]

    return _dof_charts("velocity", "Velocity: command vs actual (band: limits)",
                       list(zip(DOF_NAMES, DOF_UNITS, strict=True)), signals,
                       lambda i: (lambda c, i=i: c.limits.nu_min[i],
                                  lambda c, i=i: c.limits.nu_max[i]))


def error_charts() -> tuple[Chart, ...]:
    """Tracking error eta_d - eta: position (m), then heading (rad)."""
    pos: list[Line] = []
    shadows: list[Line] = []
    for i, name in enumerate(ERROR_NAMES[:3]):
        get = column("error", i)
        pos.append(Line(name, "main", _line(COLORS[i]), get))
        shadows += _shadows(name, get, COLORS[i])
    psi = column("error", 3)
    heading = [Line("e_psi", "main", _line(COLORS[3]), psi), *_shadows("e_psi", psi, COLORS[3])]
    return (Chart("error", "Tracking error (dashed: comparison, preview)", "position (m)",
                  tuple(pos + shadows), 170, xaxis=False),
            Chart("error", None, "heading (rad)", tuple(heading), 130, legend=False))


def force_charts() -> tuple[Chart, ...]:
    """Demanded (solid) and delivered (dotted) generalised force per DOF: they part when
    thrusters saturate or fail (docs/plant.md)."""
    def signals(j: int) -> list[Line]:
        return [Line("demanded", "main", _line(CMD_COLOR), column("tau", j)),
                Line("delivered", "main", _line(LIMIT_COLOR, 1.5, (2.0, 2.0)),
                     column("tau_delivered", j))]

    return _dof_charts("force", "Force: demanded (solid) vs delivered (dotted)",
                       list(zip(FORCE_NAMES, FORCE_UNITS, strict=True)), signals, None,
                       height=100)


def live_charts(n_thrusters: int, names: Sequence[str] = ()) -> tuple[Chart, ...]:
    """Every live chart in display order: thrust and speed jump first (in view at 1500 x 950)."""
    return (*thrust_charts(n_thrusters, names), *jump_charts(), *velocity_charts(), *error_charts(),
            *force_charts())


# --- data ----------------------------------------------------------------------------------------


def _at(run: RunView | None, get: Get, t: Array) -> Array:
    """``get(run)`` sampled at times ``t`` (NaN outside the run, or without one)."""
    if run is None or len(run.t) == 0 or len(t) == 0:
        return np.full(len(t), np.nan)
    try:
        y = np.asarray(get(run), dtype=float)
    except IndexError:  # a run of the vehicle before (fewer thrusters): nothing to draw
        return np.full(len(t), np.nan)
    if len(run.t) == len(t) and np.array_equal(run.t, t):  # lock-step: the same samples
        return y
    return np.interp(t, run.t, y, left=np.nan, right=np.nan)


def chart_data(chart: Chart, snap: Snapshot, preview: RunView | None = None,
               baseline: RunView | None = None) -> tuple[Array, ...]:
    """The chart's data: (t, one array per line, the cursor), float64 as viser sends them.

    Before the first step the window is the run's first second (so limit lines still show).
    """
    main = snap.main
    t = np.asarray(main.t, dtype=float)
    empty = len(t) == 0
    if empty:
        t = np.array([0.0, 1.0])
    runs = {"main": main, "ghost": snap.ghost, "preview": preview, "baseline": baseline}
    out = [t]
    for line in chart.lines:
        if line.kind == "const":
            assert line.value is not None
            out.append(np.full(len(t), float(line.value(snap.cfg))))
        elif empty and line.kind == "main":
            out.append(np.full(len(t), np.nan))
        else:
            assert line.get is not None
            run = runs[line.kind]
            y = (np.asarray(line.get(run), dtype=float) if line.kind == "main"
                 else _at(run, line.get, t))
            # A signal the history does not hold for this window is drawn as nothing, never
            # misaligned (uPlot takes every array as samples at the x array's times).
            out.append(y if len(y) == len(t) else np.full(len(t), np.nan))
    if main.now is None or empty:
        out.append(np.full(len(t), np.nan))
        return tuple(out)
    return _with_cursor(chart, out, main.now)


def _with_cursor(chart: Chart, data: list[Array], k: int) -> tuple[Array, ...]:
    """``data`` (x, then the chart's lines) with the cursor at sample ``k``: two more samples
    at ``x[k]`` after it, where every line repeats its value at ``k`` and the cursor spans the
    finite range of the chart's run and limit lines (its overlays do not count, as in the
    y autoscale)."""
    spanned = [y for line, y in zip(chart.lines, data[1:], strict=True)
               if line.kind in ("main", "const")]
    finite = np.concatenate([y[np.isfinite(y)] for y in spanned]) if spanned else np.zeros(0)
    lo, hi = (float(finite.min()), float(finite.max())) if len(finite) else (-1.0, 1.0)
    if hi <= lo:
        lo, hi = lo - 1.0, hi + 1.0
    out = [np.insert(y, k + 1, (y[k], y[k])) for y in data]
    cursor = np.full(len(out[0]), np.nan)
    cursor[k + 1:k + 3] = lo, hi
    out.append(cursor)
    return tuple(out)


def n_thrusters(snap: Snapshot) -> int:
    """Thrusters of the running vehicle (columns of the thrust history)."""
    thrust = np.asarray(snap.main.thrust)
    return int(thrust.shape[1]) if thrust.ndim == 2 else len(np.atleast_1d(snap.main.thrust_now))


def thruster_names(snap: Snapshot) -> tuple[str, ...]:
    """The running vehicle's thruster names (its config's units)."""
    return tuple(u.name for u in snap.cfg.units)


# --- on the page ------------------------------------------------------------------------------


class LiveCharts:
    """The live charts on a viser GUI (built inside ``container``, e.g. a tab), refreshed by
    the render loop. The thrust chart is rebuilt in place if the vehicle's number of
    thrusters changes (its series list changes); every other refresh sends data only."""

    def __init__(self, gui: Any, container: Any, snap: Snapshot) -> None:
        self.gui, self.container = gui, container
        self._n, self._names = n_thrusters(snap), thruster_names(snap)
        self.charts = list(live_charts(self._n, self._names))
        # Built inside the caller's ``with container`` block (a context is entered once).
        self.css = gui.add_html(LEGEND_CSS)
        self.handles = [self._add(chart, snap) for chart in self.charts]
        self._drawn: tuple[Any, ...] = ()

    def _add(self, chart: Chart, snap: Snapshot, order: float | None = None) -> Any:
        return self.gui.add_uplot(
            chart_data(chart, snap), chart.series(), title=chart.title,
            bands=chart.uplot_bands(), axes=chart.axes(), height=chart.height,
            legend={"show": chart.legend, "live": False}, scales={"x": {"time": False}},
            cursor={"drag": {"x": True, "y": False}}, padding=(6, 10, 0, 0), order=order)

    def refresh(self, snap: Snapshot, preview: RunView | None = None,
                baseline: RunView | None = None) -> bool:
        """Send every chart's data for ``snap`` (skipped if nothing changed); True if sent."""
        key = (snap.seq, id(preview), id(baseline))
        if key == self._drawn:
            return False
        self._drawn = key
        n, names = n_thrusters(snap), thruster_names(snap)
        if (n, names) != (self._n, self._names):
            self._rebuild_thrust(n, names, snap)
        for chart, handle in zip(self.charts, self.handles, strict=True):
            handle.data = chart_data(chart, snap, preview, baseline)
        return True

    def _rebuild_thrust(self, n: int, names: tuple[str, ...], snap: Snapshot) -> None:
        """Another vehicle: the thrust chart's series replaced in place, with its data in the
        same update (the caller's refresh). Not removed and added again: updates of the old
        chart still on their way would then reach the page after it is gone (an error)."""
        self._n, self._names = n, names
        chart = self.charts[0] = thrust_charts(n, names)[0]
        handle = self.handles[0]
        handle.series = chart.series()
        handle.bands = chart.uplot_bands()
