"""The tuning plots: ``Pareto front`` and ``Constraint activity``. Pure functions, no server.

Each plot has a builder (``new_*``: the styled figure, traces empty, built once) and a data
function (``*_data``: trace key -> the properties that change), the shape the dashboard's
streaming path sends (``uuv_dash.dashboard.stream``): layout and styling serialised once, then
data only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import plotly.graph_objects as go

from uuv_dash.activity import ROW_LABELS
from uuv_dash.dashboard.tuning import JobState

Array = np.ndarray
FEASIBLE_COLOR, INFEASIBLE_COLOR, FRONT_COLOR = "#1f77b4", "#b0b0b0", "#d62728"
CURRENT_COLOR, BASELINE_COLOR = "#2ca02c", "#7f7f7f"
ACTIVITY_COLORS = ((0.0, "#2166ac"), (1 / 3, "#2166ac"), (1 / 3, "#f7f7f7"), (2 / 3, "#f7f7f7"),
                   (2 / 3, "#b2182b"), (1.0, "#b2182b"))
"""at lower (blue) / inactive (white) / at upper (red), for z in {-1, 0, +1}."""
PARETO_KEYS = ("infeasible", "feasible", "front", "baseline", "current", "selected")
ACTIVITY_KEY = "activity"


def _style(fig: go.Figure, title: str, height: int) -> go.Figure:
    for trace in fig.data:
        trace.uid = trace.name
    fig.update_layout(
        title={"text": title, "font": {"size": 13}, "x": 0.01, "y": 0.99}, height=height,
        margin={"l": 56, "r": 8, "t": 44, "b": 36}, font={"size": 10}, template="plotly_white",
        legend={"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0.0, "font": {"size": 10}},
        uirevision="keep")
    return fig


def new_pareto(objectives: Sequence[str] = ("objective 1", "objective 2")) -> go.Figure:
    """``Pareto front``: every finished trial in the plane of the first two objectives."""
    marker = {"size": 8, "line": {"width": 0}}
    fig = go.Figure([
        go.Scatter(name="infeasible", mode="markers", x=[], y=[],
                   marker={**marker, "color": INFEASIBLE_COLOR}, hovertemplate="trial %{text}"),
        go.Scatter(name="feasible", mode="markers", x=[], y=[],
                   marker={**marker, "color": FEASIBLE_COLOR}, hovertemplate="trial %{text}"),
        go.Scatter(name="front", mode="lines+markers", x=[], y=[],
                   line={"color": FRONT_COLOR, "width": 1.5, "shape": "hv"},
                   marker={"size": 10, "color": FRONT_COLOR, "symbol": "circle-open"},
                   hovertemplate="trial %{text}"),
        go.Scatter(name="baseline", mode="markers", x=[], y=[],
                   marker={"size": 13, "color": BASELINE_COLOR, "symbol": "diamond"}),
        go.Scatter(name="current", mode="markers", x=[], y=[],
                   marker={"size": 15, "color": CURRENT_COLOR, "symbol": "star"}),
        go.Scatter(name="selected", mode="markers", x=[], y=[], showlegend=False,
                   marker={"size": 18, "color": "rgba(0,0,0,0)",
                           "line": {"width": 2, "color": "#000000"}}),
    ])
    _style(fig, "Pareto front", 320)
    fig.update_xaxes(title={"text": objectives[0]})
    fig.update_yaxes(title={"text": objectives[1] if len(objectives) > 1 else ""})
    return fig


def _xy(values: Array) -> tuple[Array, Array]:
    """(x, y) of (n, k) objective values: the first two (or the only one against the trial)."""
    if values.shape[1] >= 2:
        return values[:, 0], values[:, 1]
    return np.arange(len(values), dtype=float), values[:, 0]


def pareto_data(job: JobState, current: Sequence[float] | None = None,
                baseline: Sequence[float] | None = None, selected: int | None = None
                ) -> dict[str, dict[str, Any]]:
    """The Pareto plot's traces: trials split by feasibility, the front as a staircase (in x),
    and markers for the current config, the baseline and the selected trial (objective values
    in the job's order, or None where unknown)."""
    trials = job.trials
    k = len(job.request.objectives) if job.request is not None else 2
    values = np.array([t.values for t in trials], dtype=float).reshape(len(trials), k)
    numbers = np.array([t.number for t in trials])
    feasible = np.array([t.feasible for t in trials], dtype=bool)
    x, y = _xy(values)
    front = np.array(job.front, dtype=int)
    order = front[np.argsort(x[front])] if len(front) else front

    def points(mask: Array) -> dict[str, Any]:
        return {"x": x[mask], "y": y[mask], "text": [str(n) for n in numbers[mask]]}

    def marker(vals: Sequence[float] | None) -> dict[str, Any]:
        if vals is None or len(trials) == 0 or len(vals) != k:
            return {"x": np.zeros(0), "y": np.zeros(0)}
        px, py = _xy(np.asarray(vals, dtype=float).reshape(1, k))
        if k == 1:
            px = np.array([-1.0])
        return {"x": px, "y": py}

    sel = {"x": np.zeros(0), "y": np.zeros(0)}
    if selected is not None and 0 <= selected < len(trials):
        sel = {"x": x[selected:selected + 1], "y": y[selected:selected + 1]}
    return {"infeasible": points(~feasible), "feasible": points(feasible),
            "front": {"x": x[order], "y": y[order], "text": [str(n) for n in numbers[order]]},
            "baseline": marker(baseline), "current": marker(current), "selected": sel}


def new_activity(nc: int = 5) -> go.Figure:
    """``Constraint activity``: rows are each DOF's velocity and rate limit, columns the steps
    of the current MPC plan (k = 0 is the command being applied)."""
    fig = go.Figure([go.Heatmap(
        name=ACTIVITY_KEY, z=np.zeros((8, nc)), x=np.arange(nc), y=list(ROW_LABELS),
        zmin=-1.0, zmax=1.0, colorscale=[list(c) for c in ACTIVITY_COLORS], xgap=1, ygap=1,
        colorbar={"tickvals": [-1, 0, 1], "ticktext": ["at lower", "inactive", "at upper"],
                  "thickness": 10, "len": 0.9},
        hovertemplate="%{y}, step %{x}: %{z}<extra></extra>")])
    _style(fig, "Constraint activity", 260)
    fig.update_layout(showlegend=False)
    fig.update_xaxes(title={"text": "plan step k"}, dtick=1)
    fig.update_yaxes(autorange="reversed")
    return fig


def activity_data(activity: Array | None, nc: int) -> dict[str, dict[str, Any]]:
    """The heatmap's data: ``activity`` (8, Nc) in {-1, 0, +1}, or an all-inactive grid of
    ``nc`` columns before the first MPC step (and for the baselines, which have no plan)."""
    z = np.zeros((8, nc)) if activity is None else np.asarray(activity, dtype=float)
    return {ACTIVITY_KEY: {"z": z.astype(np.float32), "x": np.arange(z.shape[1])}}
