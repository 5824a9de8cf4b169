"""Self-contained HTML reports of sweeps and tuning studies (plotly, embedded once: offline).

A report module, like ``report.py``: the only place outside ``dashboard/`` besides it that
imports plotly; the CLI imports it only when it writes HTML.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import plotly.graph_objects as go
from plotly.subplots import make_subplots

if TYPE_CHECKING:
    from uuv_dash.studies.trials import TrialResult, TuneSpec

SWEEP_METRICS = ("rms_position_error_after_5s_m", "rms_position_error_m",
                 "final_position_error_m", "peak_thrust_norm_abs", "cmd_limit_violations",
                 "solver_failures")
"""Metrics a sweep report plots (``peak_thrust_norm_abs``: the largest |thrust| of a run)."""
INFEASIBLE = "#bbbbbb"


def _page(title: str, figures: Sequence[tuple[str, go.Figure]], intro: str = "") -> str:
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
             "</title></head><body style='font-family:sans-serif'>",
             f"<h1>{html.escape(title)}</h1>", intro]
    for n, (heading, fig) in enumerate(figures):
        parts.append(f"<h2>{html.escape(heading)}</h2>")
        parts.append(fig.to_html(full_html=False, include_plotlyjs="inline" if n == 0 else False))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    if isinstance(value, int | float):
        return float(value) if math.isfinite(value) else None
    return None


def _metric(row: dict[str, Any], name: str) -> float | None:
    if name == "peak_thrust_norm_abs":
        peaks = [_number(v) for k, v in row.items() if k.startswith("peak_thrust_norm[")]
        return max(abs(p) for p in peaks) if peaks and None not in peaks else None
    return _number(row.get(name))


def _axis(rows: Sequence[dict[str, Any]], field: str) -> tuple[list[Any], bool]:
    """The values of a varied field as plot coordinates: numbers, or labels for the rest."""
    values = [r.get(field) for r in rows]
    numeric = all(_number(v) is not None for v in values)
    return (values if numeric else [str(v) for v in values]), numeric


def sweep_html(rows: Sequence[dict[str, Any]], fields: Sequence[str], preset: str) -> str:
    """The figures of :func:`sweep_figures`, with the runs that are not ``ok`` listed."""
    bad = [r for r in rows if r["status"] != "ok"]
    intro = f"<p>{len(rows)} runs of {html.escape(preset)}; {len(bad)} not ok.</p>"
    if bad:
        intro += "<ul>" + "".join(
            f"<li>run {r['run']}: {html.escape(str(r['status']))} "
            f"{html.escape(str(r.get('error') or ''))}</li>" for r in bad) + "</ul>"
    return _page(f"Sweep of {preset}", sweep_figures(rows, fields), intro)


def sweep_figures(rows: Sequence[dict[str, Any]], fields: Sequence[str]
                  ) -> list[tuple[str, go.Figure]]:
    """One varied field: each metric against it; two: a heatmap per metric; more: parallel
    coordinates. Only the ``ok`` runs are plotted."""
    ok = [r for r in rows if r["status"] == "ok"]
    metrics = [m for m in SWEEP_METRICS if any(_metric(r, m) is not None for r in ok)]
    figures: list[tuple[str, go.Figure]] = []
    if len(fields) == 1:
        x, _ = _axis(ok, fields[0])
        fig = make_subplots(rows=len(metrics) or 1, cols=1, shared_xaxes=True,
                            subplot_titles=metrics)
        for n, m in enumerate(metrics, start=1):
            fig.add_trace(go.Scatter(x=x, y=[_metric(r, m) for r in ok], mode="markers+lines",
                                     name=m), row=n, col=1)
        fig.update_xaxes(title_text=fields[0], row=len(metrics) or 1, col=1)
        fig.update_layout(height=260 * max(1, len(metrics)), showlegend=False)
        figures.append((f"Metrics against {fields[0]}", fig))
    elif len(fields) == 2:
        xs, _ = _axis(ok, fields[0])
        ys, _ = _axis(ok, fields[1])
        ux, uy = list(dict.fromkeys(xs)), list(dict.fromkeys(ys))
        for m in metrics:
            z: list[list[float | None]] = [[None] * len(ux) for _ in uy]
            for r, xv, yv in zip(ok, xs, ys, strict=True):
                z[uy.index(yv)][ux.index(xv)] = _metric(r, m)
            fig = go.Figure(go.Heatmap(x=[str(v) for v in ux], y=[str(v) for v in uy], z=z,
                                       colorbar={"title": m}))
            fig.update_layout(xaxis_title=fields[0], yaxis_title=fields[1], height=420)
            figures.append((m, fig))
    else:
        dims = [{"label": f, "values": _axis(ok, f)[0]} for f in fields
                if _axis(ok, f)[1]]
        dims += [{"label": m, "values": [_metric(r, m) for r in ok]} for m in metrics]
        colour = [_metric(r, metrics[0]) for r in ok] if metrics else None
        fig = go.Figure(go.Parcoords(dimensions=dims, line={"color": colour,
                                                            "colorscale": "Viridis"}))
        fig.update_layout(height=520)
        figures.append(("Parallel coordinates", fig))
    return figures


def tune_html(spec: TuneSpec, results: Sequence[TrialResult], front: Sequence[TrialResult],
              base: dict[str, Any] | None,
              importance: dict[str, dict[str, float]] | None = None) -> str:
    """The Pareto front (infeasible trials grey, today's defaults marked), parallel coordinates
    of the feasible trials, and each objective over the trials."""
    objectives = list(spec.objectives)
    on_front = {r.number for r in front}
    figures: list[tuple[str, go.Figure]] = []
    feasible = [r for r in results if r.feasible]
    infeasible = [r for r in results if not r.feasible]
    if len(objectives) >= 2:
        fig = go.Figure()
        for group, name, colour in ((infeasible, "infeasible", INFEASIBLE),
                                    ([r for r in feasible if r.number not in on_front],
                                     "feasible", "#1f77b4"),
                                    (list(front), "Pareto front", "#d62728")):
            fig.add_trace(go.Scatter(
                x=[r.values[0] for r in group], y=[r.values[1] for r in group], mode="markers",
                name=name, marker={"color": colour, "size": 9 if name == "Pareto front" else 7},
                text=[f"trial {r.number}" for r in group]))
        if base is not None:
            fig.add_trace(go.Scatter(x=[base["values"][0]], y=[base["values"][1]],
                                     mode="markers", name="defaults",
                                     marker={"symbol": "star", "size": 14, "color": "black"}))
        fig.update_layout(xaxis_title=objectives[0], yaxis_title=objectives[1], height=480,
                          xaxis_type="log")
        figures.append(("Pareto front", fig))
    if feasible:
        dims = [{"label": p.field, "values": [r.params[p.field] for r in feasible]}
                for p in spec.params]
        dims += [{"label": o, "values": [r.values[i] for r in feasible]}
                 for i, o in enumerate(objectives)]
        fig = go.Figure(go.Parcoords(dimensions=dims, line={
            "color": [r.values[0] for r in feasible], "colorscale": "Viridis"}))
        fig.update_layout(height=520)
        figures.append(("Parallel coordinates (feasible trials)", fig))
    if importance:
        fig = go.Figure([go.Bar(name=o, x=list(imp), y=list(imp.values()))
                         for o, imp in importance.items()])
        fig.update_layout(barmode="group", yaxis_title="importance (PED-ANOVA, sums to 1)",
                          height=380)
        figures.append(("Which parameters matter", fig))
    if spec.scenarios and feasible:
        figures.append((f"Nominal against {spec.aggregate} over the scenarios",
                        _nominal_figure(objectives, feasible, on_front)))
    fig = make_subplots(rows=len(objectives), cols=1, shared_xaxes=True,
                        subplot_titles=objectives)
    for i, _ in enumerate(objectives, start=1):
        for group, name, colour in ((infeasible, "infeasible", INFEASIBLE),
                                    (feasible, "feasible", "#1f77b4")):
            fig.add_trace(go.Scatter(x=[r.number for r in group],
                                     y=[r.values[i - 1] for r in group], mode="markers",
                                     name=name, marker={"color": colour}, showlegend=i == 1),
                          row=i, col=1)
        fig.update_yaxes(type="log", row=i, col=1)
    fig.update_xaxes(title_text="trial", row=len(objectives), col=1)
    fig.update_layout(height=260 * len(objectives))
    figures.append(("Objectives over the trials", fig))
    robust = (f" Each trial also ran on {len(spec.scenarios)} perturbed scenarios (the same for "
              f"every trial); its objectives are the {html.escape(spec.aggregate)} over presets "
              "and scenarios, and the constraints hold in every one."
              if spec.scenarios else "")
    intro = (f"<p>{len(results)} complete trials ({len(feasible)} feasible) on "
             f"{html.escape(', '.join(n for n, _ in spec.presets))}; {len(front)} on the Pareto "
             f"front. Constraints: no command-limit violation, no divergence, no solver failure"
             + (f", |thrust| &le; {spec.thrust_limit:g}" if spec.thrust_limit is not None
                else "") + "." + robust + "</p>")
    return _page(f"Tuning study {spec.study_name}", figures, intro)


def _nominal_figure(objectives: Sequence[str], feasible: Sequence[TrialResult],
                    on_front: set[int]) -> go.Figure:
    """Each objective of each feasible trial: nominal (x) against aggregated (y); the
    diagonal is a trial the scenarios do not hurt."""
    fig = make_subplots(rows=1, cols=len(objectives), subplot_titles=list(objectives))
    for i, _ in enumerate(objectives):
        xs = [r.nominal[i] for r in feasible]
        ys = [r.values[i] for r in feasible]
        fig.add_trace(go.Scatter(
            x=xs, y=ys, mode="markers", showlegend=False, text=[f"trial {r.number}"
                                                                for r in feasible],
            marker={"color": ["#d62728" if r.number in on_front else "#1f77b4"
                              for r in feasible]}), row=1, col=i + 1)
        lo, hi = min(xs + ys), max(xs + ys)
        fig.add_trace(go.Scatter(x=[lo, hi], y=[lo, hi], mode="lines", showlegend=False,
                                 line={"color": "#999", "dash": "dot"}), row=1, col=i + 1)
        fig.update_xaxes(title_text="nominal", row=1, col=i + 1)
        fig.update_yaxes(title_text="aggregated", row=1, col=i + 1)
    fig.update_layout(height=420)
    return fig
