"""The status panel's markdown: time, pacing, solver timing against the control period, limits."""

from __future__ import annotations

import math

from uuv_dash.config import DOF_NAMES
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.runner import Snapshot


def _ms(seconds: float) -> str:
    return "–" if not math.isfinite(seconds) else f"{seconds * 1e3:.2f}"


def _verdict(run: RunView, period: float) -> str:
    """Is the whole outer step (p95) inside the control period?"""
    if not math.isfinite(run.step_p95):
        return "–"
    share = run.step_p95 / period
    return f"{share:.1%} of T: " + ("real-time OK" if share < 1.0 else "**too slow for T**")


def _binding(run: RunView) -> str:
    """Which limits held the command in the recent steps, e.g. "rate: u 12 %, r 3 %"."""
    parts = []
    for label, shares in (("abs", run.limits_binding[0]), ("rate", run.limits_binding[1])):
        hit = [f"{name} {share:.0%}" for name, share in zip(DOF_NAMES, shares, strict=True)
               if share > 0.0]
        if hit:
            parts.append(f"{label}: " + ", ".join(hit))
    return "; ".join(parts) or "none"


def _column(run: RunView, period: float) -> list[str]:
    thr = f"{run.peak_thrust:.2f} (T{run.peak_thruster + 1})"
    if run.peak_thrust > 1.0:
        thr += " **saturated**"
    status = run.status or "–"
    if run.not_solved or run.failures:
        status += f" ({run.not_solved} not solved, {run.failures} failures)"
    if run.halted:
        status = f"**stopped**: {run.halted}"
    return [
        f"{_ms(run.solve_p50)} / {_ms(run.solve_p95)} / {_ms(run.solve_max)}",
        f"{_ms(run.step_p50)} / {_ms(run.step_p95)}",
        _verdict(run, period),
        status,
        str(run.violations) if run.violations == 0 else f"**{run.violations}**",
        _binding(run),
        thr,
    ]


def _achieved(snap: Snapshot) -> str:
    """The real-time factor while playing; once stopped, the last one reached (or a dash)."""
    if snap.playing and snap.rtf > 0.0:
        return f"achieved {snap.rtf:.2f}x real time"
    if math.isfinite(snap.last_rtf):
        return f"last achieved {snap.last_rtf:.2f}x real time"
    return "achieved –"


ROWS = ("solve p50 / p95 / max (ms)", "step p50 / p95 (ms)", "p95 step vs period",
        "solver status", "limit violations", "limits holding the command (recent)",
        "peak thrust")


def status_markdown(snap: Snapshot) -> str:
    """Markdown for the status panel (sim time, RTF, timing, status, violations, peak thrust)."""
    period = snap.control_period
    state = "playing" if snap.playing else ("finished" if snap.done else "paused")
    if snap.compiling:
        state = "compiling numeric kernels (once after an install)"
    speed = "max" if snap.speed is None else f"x{snap.speed:g}"
    head = (f"**t = {snap.t:.1f} / {snap.cfg.sim.duration:g} s** — {state}, speed {speed}"
            f"{', loop' if snap.loop else ''}, {_achieved(snap)}  \n"
            f"preset *{snap.preset or '–'}*, control period T = {period * 1e3:g} ms, "
            f"Np = {snap.cfg.mpc.np}, Nc = {snap.cfg.mpc.nc}")
    if snap.halted:
        head += f"  \n**Paused: {snap.halted}.** Press Reset."
    runs = [snap.main] + ([snap.ghost] if snap.ghost is not None else [])
    cols = [_column(r, period) for r in runs]
    lines = ["| | " + " | ".join(r.controller for r in runs) + " |",
             "|---" * (len(runs) + 1) + "|"]
    for i, name in enumerate(ROWS):
        lines.append(f"| {name} | " + " | ".join(c[i] for c in cols) + " |")
    return head + "\n\n" + "\n".join(lines)
