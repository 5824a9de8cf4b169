"""The HTML report of a robustness check (plotly, embedded once: offline).

A report module beside ``report_tune``: the CLI imports it only when it writes the report.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from typing import Any

import plotly.graph_objects as go

from uuv_dash.studies.report_tune import _page
from uuv_dash.studies.scenarios import DERIVED

SUCCESS, FAILURE = "#1f77b4", "#d62728"


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) \
        and math.isfinite(v) else None


def drawn_fields(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The fields a check drew: the keys before ``status`` in its rows."""
    if not rows:
        return []
    keys = list(rows[0])
    return keys[1:keys.index("status")]


def robust_html(name: str, rows: Sequence[dict[str, Any]], info: dict[str, Any],
                sens: Sequence[dict[str, Any]] | None) -> str:
    """The success rate with its interval, the failures by cause, each drawn field against the
    RMS error and the peak thrust (successes blue, failures red), the worst runs, and the
    sensitivity table when there is one."""
    lo, hi = info["wilson_95"]
    rate = info["success_rate"]
    crit = ", ".join(f"{k} &le; {v:g}" for k, v in info["criteria"].items())
    intro = (f"<p><b>{info['successes']} of {info['runs']}</b> perturbed runs of "
             f"{html.escape(name)} succeeded: <b>{100 * rate:.1f} %</b> (95 % Wilson interval "
             f"{100 * lo:.1f}&ndash;{100 * hi:.1f} %). A success has no divergence or error and "
             f"meets {crit}.</p>")
    causes = info["failures_by_cause"]
    if causes:
        intro += "<p>Failures by cause (a run may have several): " + ", ".join(
            f"{html.escape(c)}: {k}" for c, k in sorted(causes.items())) + "</p>"
    if info["worst"]:
        by_run = {r["run"]: r for r in rows}
        intro += "<p>Worst runs (saved as worst-K.json):</p><ol>" + "".join(
            f"<li>run {i}: {html.escape('; '.join(by_run[i]['reasons']))}</li>"
            for i in info["worst"]) + "</ol>"
    figures: list[tuple[str, go.Figure]] = []
    fig = go.Figure(go.Bar(x=["success rate"], y=[rate], marker={"color": SUCCESS},
                           error_y={"type": "data", "symmetric": False, "array": [hi - rate],
                                    "arrayminus": [rate - lo]}))
    fig.update_layout(yaxis={"range": [0, 1.05], "title": "fraction"}, height=320)
    figures.append(("Success rate and its 95 % interval", fig))
    for field in drawn_fields(rows):
        for metric, label in (("rms_position_error_after_5s_m", "RMS error after 5 s (m)"),
                              ("peak_thrust_norm_abs", "peak |thrust|")):
            fig = go.Figure()
            for ok, colour in ((True, SUCCESS), (False, FAILURE)):
                group = [r for r in rows if r["success"] is ok]
                fig.add_trace(go.Scatter(
                    x=[r.get(field) for r in group], y=[_num(r.get(metric)) for r in group],
                    mode="markers", name="success" if ok else "failure",
                    marker={"color": colour, "size": 7},
                    text=[f"run {r['run']}" for r in group]))
            unit = " (derived)" if field in DERIVED else ""
            fig.update_layout(xaxis_title=field + unit, yaxis_title=label, height=340)
            figures.append((f"{label} against {field}", fig))
    if sens:
        objectives = sorted({k.rsplit(".", 1)[0] for k in sens[0] if k.endswith(".elasticity")})
        header = ["field", "value", "down", "up"] + [f"{o} {p}" for o in objectives
                                                    for p in ("down", "base", "up", "elasticity")]
        cells = [[r["field"] for r in sens], [r["value"] for r in sens],
                 [r["down"] for r in sens], [r["up"] for r in sens]]
        for o in objectives:
            for p in ("down", "base", "up", "elasticity"):
                cells.append([_fmt(r[f"{o}.{p}"]) for r in sens])
        fig = go.Figure(go.Table(header={"values": header}, cells={"values": cells}))
        fig.update_layout(height=120 + 28 * len(sens))
        figures.append(("One-at-a-time sensitivity", fig))
        for o in objectives:
            fig = go.Figure(go.Bar(x=[r["field"] for r in sens],
                                   y=[_num(r[f"{o}.elasticity"]) for r in sens]))
            fig.update_layout(yaxis_title=f"elasticity of {o}", height=340)
            figures.append((f"Which gains matter: {o}", fig))
    return _page(f"Robustness of {name}", figures, intro)


def _fmt(v: Any) -> str:
    return "" if v is None else f"{v:.4g}" if isinstance(v, float) else str(v)
