"""Plotly figures of a snapshot: pure functions, testable without a server.

Each plot has a builder (``new_*``: the figure with all its traces and styling, empty) and a
frame function (``*_frame(snap)``: the snapshot's windows as a :class:`Frame`, trace key ->
data). The dashboard builds each figure once and streams frames into it a few times a second
(:class:`~uuv_dash.dashboard.stream.PlotStream`), so the trace list never changes shape; the
comparison run's traces always exist and are hidden when there is no comparison.
:func:`fill` writes a frame into a ``go.Figure`` instead (``fill_*``: the same per plot);
``*_figure(snap)`` is builder + frame, for tests and reports.

Data are float32 (half the bytes of float64, sent as plotly.js typed arrays). The comparison
run is drawn dashed everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from uuv_dash.config import DOF_NAMES
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.runner import Snapshot
from uuv_dash.dashboard.scene import thrust_colors

Array = np.ndarray
THRUSTERS = ("T1", "T2", "T3", "T4", "T5")
THRUSTER_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b")
DOF_UNITS = ("m/s", "m/s", "m/s", "rad/s")
CMD_COLOR, ACTUAL_COLOR, GHOST_COLOR = "#1f77b4", "#2ca02c", "#9467bd"
LIMIT_COLOR, BAND_FILL = "#d62728", "rgba(214, 39, 40, 0.06)"
ERROR_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")
ERROR_NAMES = ("e_x", "e_y", "e_z", "e_psi")


def f32(values: Array | list[float]) -> Array:
    """A float32 copy (what goes on the wire)."""
    return np.asarray(values, dtype=np.float32)


OVERLAY_POINTS = 1000
"""Most samples an overlay trace (a whole-run preview or baseline) is drawn with: a plot is a few
hundred pixels wide, and plotly.js's redraw time grows with the points of every trace."""


def decimate(t: Array, y: Array, n: int = OVERLAY_POINTS) -> tuple[Array, Array]:
    """(t, y) cut to at most ``n`` samples that keep every peak: the span is split into
    n // 2 - 1 buckets, each contributes its minimum and its maximum in time order, and the
    first and last samples are kept.

    Plain subsampling would drop a one-sample speed jump; this keeps each bucket's extremes, so
    the drawn envelope is the signal's. Short signals (``len(t) <= n``) are returned as given.

    Args:
        t: (k,) sample times (s), increasing.
        y: (k,) values.
        n: Most samples returned (>= 2).
    """
    k = len(t)
    if k <= n:
        return t, y
    size = -(-k // (n // 2 - 1))  # samples per bucket; the last bucket is padded with its end
    buckets = -(-k // size)
    padded = np.empty(buckets * size)
    padded[:k], padded[k:] = y, y[-1]
    # A gap (NaN) must not win a bucket: it is its bucket's neither min nor max.
    rows = padded.reshape(buckets, size)
    lo = np.where(np.isnan(rows), np.inf, rows).argmin(axis=1)
    hi = np.where(np.isnan(rows), -np.inf, rows).argmax(axis=1)
    base = np.arange(buckets) * size
    idx = np.minimum(np.sort(np.stack([base + lo, base + hi], axis=1), axis=1).ravel(), k - 1)
    idx = np.concatenate([[0], idx, [k - 1]])  # the drawn span is the signal's
    return t[idx], y[idx]


def _layout(fig: go.Figure, title: str, height: int) -> None:
    for trace in fig.data:
        trace.uid = trace.name
    fig.update_layout(
        title={"text": title, "font": {"size": 13}, "x": 0.01, "y": 0.99},
        height=height, margin={"l": 48, "r": 8, "t": 44, "b": 28},
        legend={"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0.0, "font": {"size": 10}},
        font={"size": 10}, template="plotly_white", showlegend=True,
        uirevision="keep",  # keep the user's zoom across refreshes
    )


def _ends(run: RunView) -> Array:
    """(2,) first and last sample time of the window (a short default before any step)."""
    return f32([run.t[0], run.t[-1]]) if len(run.t) else f32([0.0, 1.0])


@dataclass(frozen=True)
class Frame:
    """What one refresh writes into a plot built by a ``new_*`` builder.

    ``traces``: trace key (the builder's ``uid``) -> properties to set (``x``, ``y`` and any
    other: ``name``, ``visible``, ``marker``); ``layout``: a patch deep-merged into the layout.
    The same frame goes to a ``go.Figure`` (:func:`fill`) or to a
    :class:`~uuv_dash.dashboard.stream.PlotStream`, so both paths draw the same figure.
    """

    traces: dict[str, dict[str, Any]]
    layout: dict[str, Any] = field(default_factory=dict)


def fill(fig: go.Figure, frame: Frame) -> go.Figure:
    """Write ``frame`` into ``fig`` in place (plotly validates every property) and return it.

    A trace that is hidden and stays hidden is left alone: its data are not drawn.
    """
    index = {t.uid: i for i, t in enumerate(fig.data)}
    with fig.batch_update():
        for key, props in frame.traces.items():
            trace = fig.data[index[key]]
            if props.get("visible", True) is False and trace.visible is False:
                continue
            trace.update(props)
        if frame.layout:
            fig.update_layout(frame.layout)
    return fig


_HIDDEN = {"x": f32([]), "y": f32([]), "visible": False}


def _ghost(ghost: RunView | None, get: Callable[[RunView], Array], label: str
           ) -> dict[str, Any]:
    """A comparison trace's properties: ``get(ghost)`` over its time, or hidden and empty."""
    if ghost is None:
        return dict(_HIDDEN)
    return {"x": f32(ghost.t), "y": f32(get(ghost)), "visible": True,
            "name": f"{label} ({ghost.controller})"}


# --- (1) thrust ---------------------------------------------------------------------------------


def new_thrust() -> go.Figure:
    """Normalised thrust T1..T5 over time with the +-1 saturation lines, and the current demand."""
    fig = make_subplots(rows=1, cols=2, column_widths=[0.8, 0.2], shared_yaxes=True,
                        horizontal_spacing=0.02)
    for name, color in zip(THRUSTERS, THRUSTER_COLORS, strict=True):
        fig.add_trace(go.Scatter(name=name, mode="lines", line={"color": color, "width": 1.5}),
                      row=1, col=1)
    for name, color in zip(THRUSTERS, THRUSTER_COLORS, strict=True):
        fig.add_trace(go.Scatter(name=f"ghost {name}", mode="lines",
                                 line={"color": color, "width": 1, "dash": "dash"},
                                 showlegend=False, visible=False), row=1, col=1)
    for sign in (1, -1):
        fig.add_trace(go.Scatter(name=f"{sign:+d} saturation", mode="lines", showlegend=False,
                                 line={"color": LIMIT_COLOR, "width": 1, "dash": "dot"}),
                      row=1, col=1)
    fig.add_trace(go.Bar(name="demand now", x=list(THRUSTERS), showlegend=False), row=1, col=2)
    fig.add_trace(go.Scatter(name="ghost demand now", mode="markers", showlegend=False,
                             marker={"symbol": "diamond-open", "size": 9, "color": GHOST_COLOR},
                             visible=False), row=1, col=2)
    _layout(fig, "Normalised thrust (|T| > 1: saturation)", 260)
    fig.update_xaxes(title_text="t (s)", row=1, col=1)
    return fig


def thrust_frame(snap: Snapshot) -> Frame:
    """The data of :func:`new_thrust` for ``snap``."""
    main, ghost = snap.main, snap.ghost
    ends = _ends(main)
    # The axis follows the main run; a comparison far beyond saturation (backstepping demands
    # tens) would flatten it, so its share of the range is capped at +-3.
    peak = max(1.2, 1.05 * float(np.max(np.abs(main.thrust), initial=0.0)))
    traces: dict[str, dict[str, Any]] = {}
    t = f32(main.t)
    for i, name in enumerate(THRUSTERS):
        traces[name] = {"x": t, "y": f32(main.thrust[:, i])}
        traces[f"ghost {name}"] = _ghost(ghost, lambda g, i=i: g.thrust[:, i], name)
        if ghost is not None:
            ghost_peak = 1.05 * float(np.max(np.abs(ghost.thrust[:, i]), initial=0.0))
            peak = max(peak, min(ghost_peak, 3.0))
    traces["+1 saturation"] = {"x": ends, "y": f32([1.0, 1.0])}
    traces["-1 saturation"] = {"x": ends, "y": f32([-1.0, -1.0])}
    now = main.thrust_now
    colors = [f"rgb({r},{g},{b})" for r, g, b in thrust_colors(now)]
    traces["demand now"] = {"x": list(THRUSTERS), "y": f32(now), "marker": {"color": colors}}
    if ghost is not None:
        traces["ghost demand now"] = {"x": list(THRUSTERS), "y": f32(ghost.thrust_now),
                                      "visible": True,
                                      "name": f"demand now ({ghost.controller})"}
    else:
        traces["ghost demand now"] = {"x": list(THRUSTERS), "y": f32(np.zeros(5)),
                                      "visible": False}
    return Frame(traces, {"yaxis": {"range": [-peak, peak]}})


def fill_thrust(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_thrust`."""
    return fill(fig, thrust_frame(snap))


# --- (2) velocity: command and actual, with the limit band --------------------------------------


def _dof_rows() -> go.Figure:
    return make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.03)


def _finish_dof(fig: go.Figure, title: str, height: int) -> go.Figure:
    _layout(fig, title, height)
    fig.update_xaxes(title_text="t (s)", row=4, col=1)
    return fig


def _band(dof: str, row: int, fig: go.Figure) -> None:
    """The allowed band of one DOF: a closed rectangle over the window (one trace)."""
    fig.add_trace(go.Scatter(name=f"{dof} limits", mode="lines", showlegend=False, fill="toself",
                             fillcolor=BAND_FILL, hoverinfo="skip",
                             line={"color": LIMIT_COLOR, "width": 1, "dash": "dot"}),
                  row=row, col=1)


def band_xy(ends: Array, lo: float, hi: float) -> tuple[Array, Array]:
    """Rectangle [t0, t1] x [lo, hi] as a closed polygon (5 points)."""
    t0, t1 = float(ends[0]), float(ends[1])
    return f32([t0, t1, t1, t0, t0]), f32([lo, lo, hi, hi, lo])


def new_velocity() -> go.Figure:
    """Per DOF: commanded and actual velocity, and the allowed band [nu_min, nu_max]."""
    fig = _dof_rows()
    for i, (dof, unit) in enumerate(zip(DOF_NAMES, DOF_UNITS, strict=True)):
        row, first = i + 1, i == 0
        _band(dof, row, fig)
        # The command is drawn wide and pale under the actual velocity, so both stay visible
        # when the inner loop tracks it closely.
        fig.add_trace(go.Scatter(name=f"{dof} cmd", legendgroup="cmd", showlegend=first,
                                 mode="lines", opacity=0.55,
                                 line={"color": CMD_COLOR, "width": 4}),
                      row=row, col=1)
        fig.add_trace(go.Scatter(name=f"{dof}", legendgroup="act", showlegend=first,
                                 mode="lines", line={"color": ACTUAL_COLOR, "width": 1.5}),
                      row=row, col=1)
        fig.add_trace(go.Scatter(name=f"ghost {dof} cmd", mode="lines",
                                 showlegend=False, visible=False,
                                 line={"color": CMD_COLOR, "width": 1, "dash": "dash"}),
                      row=row, col=1)
        fig.add_trace(go.Scatter(name=f"ghost {dof}", mode="lines",
                                 showlegend=False, visible=False,
                                 line={"color": GHOST_COLOR, "width": 1, "dash": "dash"}),
                      row=row, col=1)
        fig.update_yaxes(title_text=f"{dof} ({unit})", row=row, col=1)
    return _finish_dof(fig, "Velocity: command vs actual (band: limits)", 420)


def _dof_frame(snap: Snapshot, signals: tuple[tuple[str, Callable], ...],
               limits: tuple[tuple[float, ...], tuple[float, ...]]) -> Frame:
    """Per-DOF rows: ``signals`` are (suffix, run -> (n, 4) array); limits (lo, hi)."""
    main, ghost = snap.main, snap.ghost
    ends = _ends(main)
    t = f32(main.t)
    traces: dict[str, dict[str, Any]] = {}
    for i, dof in enumerate(DOF_NAMES):
        x, y = band_xy(ends, limits[0][i], limits[1][i])
        traces[f"{dof} limits"] = {"x": x, "y": y}
        for suffix, get in signals:
            key = f"{dof} {suffix}".strip()
            traces[key] = {"x": t, "y": f32(get(main)[:, i])}
            traces[f"ghost {key}"] = _ghost(ghost, lambda g, get=get, i=i: get(g)[:, i], key)
    return Frame(traces)


def velocity_frame(snap: Snapshot) -> Frame:
    """The data of :func:`new_velocity` for ``snap``."""
    lim = snap.cfg.limits
    return _dof_frame(snap, (("cmd", lambda r: r.nu_cmd), ("", lambda r: r.nu)),
                      (lim.nu_min, lim.nu_max))


def fill_velocity(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_velocity`."""
    return fill(fig, velocity_frame(snap))


# --- (3) speed jump: command change per sample, with its limits ---------------------------------


def new_jump() -> go.Figure:
    """Per DOF: the command change per control sample and its limits dnu_min, dnu_max."""
    fig = _dof_rows()
    for i, (dof, unit) in enumerate(zip(DOF_NAMES, DOF_UNITS, strict=True)):
        row = i + 1
        _band(dof, row, fig)
        fig.add_trace(go.Scatter(name=f"{dof} jump", legendgroup="jump", showlegend=i == 0,
                                 mode="lines", line={"color": CMD_COLOR, "width": 1.5}),
                      row=row, col=1)
        fig.add_trace(go.Scatter(name=f"ghost {dof} jump", mode="lines", showlegend=False,
                                 visible=False,
                                 line={"color": GHOST_COLOR, "width": 1, "dash": "dash"}),
                      row=row, col=1)
        fig.update_yaxes(title_text=f"d{dof} ({unit})", row=row, col=1)
    return _finish_dof(fig, "Speed jump: command change per sample", 380)


def jump_frame(snap: Snapshot) -> Frame:
    """The data of :func:`new_jump` for ``snap``."""
    lim = snap.cfg.limits
    return _dof_frame(snap, (("jump", lambda r: r.dnu_cmd),), (lim.dnu_min, lim.dnu_max))


def fill_jump(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_jump`."""
    return fill(fig, jump_frame(snap))


# --- (4) tracking error ---------------------------------------------------------------------------


def new_error() -> go.Figure:
    """Tracking error eta_d - eta: position (m) above, heading (rad) below."""
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.05,
                        row_heights=[0.6, 0.4])
    for i, (name, color) in enumerate(zip(ERROR_NAMES, ERROR_COLORS, strict=True)):
        row = 1 if i < 3 else 2
        fig.add_trace(go.Scatter(name=name, mode="lines", line={"color": color, "width": 1.5}),
                      row=row, col=1)
        fig.add_trace(go.Scatter(name=f"ghost {name}", mode="lines",
                                 showlegend=False, visible=False,
                                 line={"color": color, "width": 1, "dash": "dash"}),
                      row=row, col=1)
    _layout(fig, "Tracking error (dashed: comparison)", 280)
    fig.update_yaxes(title_text="position (m)", row=1, col=1)
    fig.update_yaxes(title_text="heading (rad)", row=2, col=1)
    fig.update_xaxes(title_text="t (s)", row=2, col=1)
    return fig


def error_frame(snap: Snapshot) -> Frame:
    """The data of :func:`new_error` for ``snap``."""
    main, ghost = snap.main, snap.ghost
    t = f32(main.t)
    traces: dict[str, dict[str, Any]] = {}
    for i, name in enumerate(ERROR_NAMES):
        traces[name] = {"x": t, "y": f32(main.error[:, i])}
        traces[f"ghost {name}"] = _ghost(ghost, lambda g, i=i: g.error[:, i], name)
    return Frame(traces)


def fill_error(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_error`."""
    return fill(fig, error_frame(snap))


# --- (5) force: demanded vs delivered ----------------------------------------------------------

FORCE_NAMES = ("X", "Y", "Z", "N")
FORCE_UNITS = ("N", "N", "N", "N m")
DEMAND_COLOR, DELIVERED_COLOR = "#1f77b4", "#d62728"


def new_force() -> go.Figure:
    """Demanded (solid) and delivered (dotted) generalised force per DOF over time: they part
    when thrusters saturate or fail (docs/plant.md)."""
    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, vertical_spacing=0.04)
    for row, name in enumerate(FORCE_NAMES, start=1):
        fig.add_trace(go.Scatter(name=f"{name} demanded", mode="lines", legendgroup="demand",
                                 showlegend=False, line={"color": DEMAND_COLOR, "width": 1.5}),
                      row=row, col=1)
        fig.add_trace(go.Scatter(name=f"{name} delivered", mode="lines",
                                 legendgroup="delivered", showlegend=False,
                                 line={"color": DELIVERED_COLOR, "width": 1.5, "dash": "dot"}),
                      row=row, col=1)
        fig.update_yaxes(title_text=f"{name} ({FORCE_UNITS[row - 1]})", row=row, col=1)
    _layout(fig, "Force: demanded (solid) vs delivered by the thrusters (dotted)", 380)
    fig.update_xaxes(title_text="t (s)", row=4, col=1)
    return fig


def force_frame(snap: Snapshot) -> Frame:
    """The data of :func:`new_force` for ``snap`` (the main run)."""
    main = snap.main
    t = f32(main.t)
    traces: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(FORCE_NAMES):
        traces[f"{name} demanded"] = {"x": t, "y": f32(main.tau[:, j])}
        traces[f"{name} delivered"] = {"x": t, "y": f32(main.tau_delivered[:, j])}
    return Frame(traces)


# --- convenience -------------------------------------------------------------------------------

PLOTS: dict[str, tuple[Callable[[], go.Figure], Callable[[Snapshot], Frame]]] = {
    "thrust": (new_thrust, thrust_frame),
    "velocity": (new_velocity, velocity_frame),
    "jump": (new_jump, jump_frame),
    "error": (new_error, error_frame),
    "force": (new_force, force_frame),
}
"""Plot key -> (builder, frame of a snapshot), in display order."""


def thrust_figure(snap: Snapshot) -> go.Figure:
    return fill_thrust(new_thrust(), snap)


def velocity_figure(snap: Snapshot) -> go.Figure:
    return fill_velocity(new_velocity(), snap)


def jump_figure(snap: Snapshot) -> go.Figure:
    return fill_jump(new_jump(), snap)


def error_figure(snap: Snapshot) -> go.Figure:
    return fill_error(new_error(), snap)
