"""Plotly figures of a snapshot: pure functions, testable without a server.

Each plot has a builder (``new_*``: the figure with all its traces, empty) and a filler
(``fill_*``: writes a snapshot's windows into those traces in place, inside one
``batch_update``). The dashboard builds each figure once and refills it a few times a second,
so the trace list never changes shape; the comparison run's traces always exist and are hidden
when there is no comparison. ``*_figure(snap)`` is builder + filler, for tests and reports.

Data are sent as float32 (half the bytes of float64; plotly serialises numpy arrays as typed
arrays). The comparison run is drawn dashed everywhere.
"""

from __future__ import annotations

from collections.abc import Callable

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


class _Traces:
    """Key -> trace index of a figure built once (so fillers address traces by key).

    The key is the trace's ``uid``, which :func:`_layout` sets to its name at build time; the
    display name may change later (the comparison traces carry the controller's name).
    """

    def __init__(self, fig: go.Figure) -> None:
        self.fig = fig
        self.index = {t.uid: i for i, t in enumerate(fig.data)}

    def set(self, key: str, x: Array, y: Array, **props: object) -> None:
        trace = self.fig.data[self.index[key]]
        trace.x, trace.y = x, y
        for k, v in props.items():
            setattr(trace, k, v)

    def ghost(self, key: str, ghost: RunView | None, get: Callable[[RunView], Array],
              label: str) -> None:
        """Fill a comparison trace from ``get(ghost)``, or hide and empty it (once) if none."""
        if ghost is not None:
            self.set(key, f32(ghost.t), f32(get(ghost)), visible=True,
                     name=f"{label} ({ghost.controller})")
        elif self.fig.data[self.index[key]].visible is not False:
            self.set(key, f32([]), f32([]), visible=False)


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


def fill_thrust(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_thrust`."""
    tr = _Traces(fig)
    main, ghost = snap.main, snap.ghost
    ends = _ends(main)
    # The axis follows the main run; a comparison far beyond saturation (backstepping demands
    # tens) would flatten it, so its share of the range is capped at +-3.
    peak = max(1.2, 1.05 * float(np.max(np.abs(main.thrust), initial=0.0)))
    with fig.batch_update():
        t = f32(main.t)
        for i, name in enumerate(THRUSTERS):
            tr.set(name, t, f32(main.thrust[:, i]))
            tr.ghost(f"ghost {name}", ghost, lambda g, i=i: g.thrust[:, i], name)
            if ghost is not None:
                ghost_peak = 1.05 * float(np.max(np.abs(ghost.thrust[:, i]), initial=0.0))
                peak = max(peak, min(ghost_peak, 3.0))
        tr.set("+1 saturation", ends, f32([1.0, 1.0]))
        tr.set("-1 saturation", ends, f32([-1.0, -1.0]))
        now = main.thrust_now
        colors = [f"rgb({r},{g},{b})" for r, g, b in thrust_colors(now)]
        tr.set("demand now", list(THRUSTERS), f32(now), marker={"color": colors})
        if ghost is not None:
            tr.set("ghost demand now", list(THRUSTERS), f32(ghost.thrust_now), visible=True,
                   name=f"demand now ({ghost.controller})")
        elif fig.data[tr.index["ghost demand now"]].visible is not False:
            tr.set("ghost demand now", list(THRUSTERS), f32(np.zeros(5)), visible=False)
        fig.update_yaxes(range=[-peak, peak], row=1, col=1)
    return fig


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


def _fill_dof(fig: go.Figure, snap: Snapshot, signals: tuple[tuple[str, Callable], ...],
              limits: tuple[tuple[float, ...], tuple[float, ...]]) -> go.Figure:
    """Fill per-DOF rows: ``signals`` are (suffix, run -> (n, 4) array); limits (lo, hi)."""
    tr = _Traces(fig)
    main, ghost = snap.main, snap.ghost
    ends = _ends(main)
    t = f32(main.t)
    with fig.batch_update():
        for i, dof in enumerate(DOF_NAMES):
            tr.set(f"{dof} limits", *band_xy(ends, limits[0][i], limits[1][i]))
            for suffix, get in signals:
                key = f"{dof} {suffix}".strip()
                tr.set(key, t, f32(get(main)[:, i]))
                tr.ghost(f"ghost {key}", ghost, lambda g, get=get, i=i: get(g)[:, i], key)
    return fig


def fill_velocity(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_velocity`."""
    lim = snap.cfg.limits
    return _fill_dof(fig, snap, (("cmd", lambda r: r.nu_cmd), ("", lambda r: r.nu)),
                     (lim.nu_min, lim.nu_max))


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


def fill_jump(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_jump`."""
    lim = snap.cfg.limits
    return _fill_dof(fig, snap, (("jump", lambda r: r.dnu_cmd),),
                     (lim.dnu_min, lim.dnu_max))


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


def fill_error(fig: go.Figure, snap: Snapshot) -> go.Figure:
    """Write ``snap`` into a figure from :func:`new_error`."""
    tr = _Traces(fig)
    main, ghost = snap.main, snap.ghost
    with fig.batch_update():
        for i, name in enumerate(ERROR_NAMES):
            tr.set(name, f32(main.t), f32(main.error[:, i]))
            tr.ghost(f"ghost {name}", ghost, lambda g, i=i: g.error[:, i], name)
    return fig


# --- convenience -------------------------------------------------------------------------------

PLOTS: dict[str, tuple[Callable[[], go.Figure], Callable[[go.Figure, Snapshot], go.Figure]]] = {
    "thrust": (new_thrust, fill_thrust),
    "velocity": (new_velocity, fill_velocity),
    "jump": (new_jump, fill_jump),
    "error": (new_error, fill_error),
}
"""Plot key -> (builder, filler), in display order."""


def thrust_figure(snap: Snapshot) -> go.Figure:
    return fill_thrust(new_thrust(), snap)


def velocity_figure(snap: Snapshot) -> go.Figure:
    return fill_velocity(new_velocity(), snap)


def jump_figure(snap: Snapshot) -> go.Figure:
    return fill_jump(new_jump(), snap)


def error_figure(snap: Snapshot) -> go.Figure:
    return fill_error(new_error(), snap)
