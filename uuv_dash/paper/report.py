"""Self-contained HTML report of a reproduction: the paper's figures, tables, claims, configs.

With ``report_tune.py`` (sweeps and studies), the only modules outside ``dashboard/`` that import
plotly: reports are an output layer, the simulation core stays free of it. plotly.js is embedded
once, so the file works offline.
"""

from __future__ import annotations

import html
import json

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from uuv_dash import config as cfgmod
from uuv_dash.metrics import position_errors, stack
from uuv_dash.paper.runs import Claim, Run

COLOURS = {"mpc-smc": "#1f77b4", "backstepping": "#d62728", "pid": "#2ca02c"}
DASH = {"mpc-smc": "dash", "backstepping": "solid", "pid": "dashdot"}  # the paper's styles
OTHER_COLOUR = "#7f7f7f"  # a controller outside the paper's three
DOF = ("u (m/s)", "v (m/s)", "w (m/s)", "r (rad/s)")

# (id suffix, title): every figure the report must contain, per scenario.
FIGURES = (("3d", "3D trajectories"), ("error", "Tracking error"),
           ("velocity", "Velocity commands with limits"),
           ("dvelocity", "Velocity changes per sample with limits"),
           ("thrust", "Normalised thrust with the saturation lines"))


def _line(run: Run, x: np.ndarray, y: np.ndarray, show: bool) -> go.Scatter:
    return go.Scatter(x=x, y=y, mode="lines", name=run.controller, legendgroup=run.controller,
                      showlegend=show, line={"color": COLOURS.get(run.controller, OTHER_COLOUR),
                                             "dash": DASH.get(run.controller, "dot")})


def fig_3d(runs: list[Run]) -> go.Figure:
    fig = go.Figure()
    ref = stack(runs[0].records, "eta_d")
    fig.add_trace(go.Scatter3d(x=ref[:, 0], y=ref[:, 1], z=ref[:, 2], mode="lines",
                               name="reference", line={"color": "black", "width": 3}))
    for r in runs:
        eta = stack(r.records, "eta")
        fig.add_trace(go.Scatter3d(x=eta[:, 0], y=eta[:, 1], z=eta[:, 2], mode="lines",
                                   name=r.controller,
                                   line={"color": COLOURS.get(r.controller, OTHER_COLOUR)}))
    fig.update_layout(scene={"xaxis_title": "x (m)", "yaxis_title": "y (m)",
                             "zaxis_title": "z (m)", "aspectmode": "data"}, height=520)
    return fig


def fig_error(runs: list[Run]) -> go.Figure:
    fig = go.Figure([_line(r, stack(r.records, "t"), position_errors(r.records), True)
                     for r in runs])
    fig.update_layout(xaxis_title="time (s)", yaxis_title="position error (m)", height=360)
    return fig


def _limit_lines(fig: go.Figure, row: int, lo: float, hi: float) -> None:
    for v in (lo, hi):
        fig.add_hline(y=v, line={"color": "grey", "dash": "dot"}, row=row, col=1)


def fig_rows(runs: list[Run], field: str, titles: tuple[str, ...], lo: tuple, hi: tuple,
             t_end: float | None) -> go.Figure:
    """One subplot per column of record ``field`` (up to ``t_end``), with its limit lines."""
    n = len(titles)
    fig = make_subplots(rows=n, cols=1, shared_xaxes=True, subplot_titles=titles)
    for i in range(n):
        for r in runs:
            if r.controller == "pid":  # no velocity command; its thrust is not in the tables
                continue
            t = stack(r.records, "t")
            keep = t <= t_end if t_end else slice(None)
            fig.add_trace(_line(r, t[keep], stack(r.records, field)[keep, i], i == 0),
                          row=i + 1, col=1)
        _limit_lines(fig, i + 1, lo[i], hi[i])
    fig.update_layout(height=180 * n + 40, **{f"xaxis{n}_title": "time (s)"})
    return fig


def scenario_figures(runs: list[Run]) -> dict[str, go.Figure]:
    """The figures of one scenario, keyed by FIGURES' id suffixes."""
    lim = runs[0].cfg.limits
    n = len(runs[0].cfg.units)  # one thrust subplot per thruster, any vehicle
    # the paper zooms the spiral to 5 s (also a calibrated spiral, "spiral-calibrated")
    t_end = 5.0 if runs[0].scenario.startswith("spiral") else None
    return {
        "3d": fig_3d(runs), "error": fig_error(runs),
        "velocity": fig_rows(runs, "nu_cmd", DOF, lim.nu_min, lim.nu_max, None),
        "dvelocity": fig_rows(runs, "dnu_cmd", DOF, lim.dnu_min, lim.dnu_max, t_end),
        "thrust": fig_rows(runs, "thrust", tuple(u.name for u in runs[0].cfg.units),
                           (-1.0,) * n, (1.0,) * n, t_end),
    }


def _metrics_table(runs: list[Run]) -> str:
    keys = [k for k in runs[0].metrics if k != "controller"]
    head = "".join(f"<th>{html.escape(r.controller)}</th>" for r in runs)
    rows = []
    for k in keys:
        cells = "".join(f"<td>{html.escape(_fmt(r.metrics[k]))}</td>" for r in runs)
        rows.append(f"<tr><th>{html.escape(k)}</th>{cells}</tr>")
    return f"<table><tr><th>metric</th>{head}</tr>{''.join(rows)}</table>"


def _fmt(v: object) -> str:
    if isinstance(v, list):
        return " ".join(f"{x:+.3f}" for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{k} {x:.3f}" for k, x in v.items())
    if isinstance(v, float):
        return f"{v:.4f}"
    return "n/a" if v is None else str(v)


def build_report(runs: list[Run], claims: list[Claim], tables: dict[str, str]) -> str:
    """The whole report as one HTML document."""
    parts = ["<h1>uuv-dash: reproduction of the cascaded MPC-SMC paper</h1>",
             "<p>Spiral (Sec. IV.1) and polyline (Sec. IV.2) with MPC-SMC, backstepping and "
             "PID. The vehicle parameters are assumed (docs/paper.md), so numbers differ from "
             "the paper's; the claims are what must hold.</p>"]
    vehicles = sorted({f"{r.cfg.vehicle.name or 'falcon'} ({len(r.cfg.units)} thrusters, "
                       f"{r.cfg.plant.model} plant)" for r in runs})
    parts += [f"<p>Vehicle: {html.escape(', '.join(vehicles))}.</p>", "<h2>Claims</h2><ul>"]
    for c in claims:
        mark = "PASS" if c.passed else "FAIL"
        parts.append(f"<li class='{mark.lower()}'><b>{mark}</b> {html.escape(c.text)}: "
                     f"{html.escape(c.measured)}</li>")
    parts.append("</ul>")
    first = True
    for scenario in dict.fromkeys(r.scenario for r in runs):
        group = [r for r in runs if r.scenario == scenario]
        parts.append(f"<h2>{html.escape(scenario)}</h2><pre>{html.escape(tables[scenario])}"
                     f"</pre>{_metrics_table(group)}")
        for key, fig in scenario_figures(group).items():
            title = dict(FIGURES)[key]
            fig.update_layout(title=f"{scenario}: {title}", template="plotly_white")
            parts.append(fig.to_html(full_html=False, include_plotlyjs=first,
                                     div_id=f"fig-{scenario}-{key}"))
            first = False
        cfg_json = json.dumps(cfgmod.to_dict(group[0].cfg), indent=1)
        parts.append(f"<details><summary>config used ({html.escape(scenario)})</summary>"
                     f"<pre>{html.escape(cfg_json)}</pre></details>")
    style = ("body{font-family:sans-serif;max-width:1100px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;"
             "font-size:12px}.pass b{color:green}.fail b{color:red}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>uuv-dash reproduction"
            f"</title><style>{style}</style></head><body>{''.join(parts)}</body></html>")
