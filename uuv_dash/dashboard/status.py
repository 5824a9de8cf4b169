"""The status panel's markdown: time, pacing, solver timing against the control period, limits,
roll and pitch, and one row per thruster of the running vehicle."""

from __future__ import annotations

import math

import numpy as np

from uuv_dash.config import DOF_NAMES
from uuv_dash.dashboard.history import RunView
from uuv_dash.dashboard.runner import Snapshot
from uuv_dash.events import efficiency_at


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


def _attitude(run: RunView, six_dof: bool) -> str:
    """Roll and pitch now and their largest magnitudes since the reset (deg)."""
    if not six_dof:
        return "– (4-DOF plant)"
    now, peak = np.degrees(run.attitude_now), np.degrees(run.peak_attitude)
    return f"{now[0]:+.1f} / {now[1]:+.1f} (max {peak[0]:.1f} / {peak[1]:.1f})"


def _column(run: RunView, period: float, names: tuple[str, ...], six_dof: bool) -> list[str]:
    name = names[run.peak_thruster] if run.peak_thruster < len(names) else "–"
    thr = f"{run.peak_thrust:.2f} ({name})"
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
        _attitude(run, six_dof),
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
        "peak thrust", "roll / pitch now (deg)")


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
    names = tuple(u.name for u in snap.cfg.units)
    six_dof = snap.cfg.plant.model == "6dof"
    cols = [_column(r, period, names, six_dof) for r in runs]
    lines = ["| | " + " | ".join(r.controller for r in runs) + " |",
             "|---" * (len(runs) + 1) + "|"]
    for i, name in enumerate(ROWS):
        lines.append(f"| {name} | " + " | ".join(c[i] for c in cols) + " |")
    return head + "\n\n" + "\n".join(lines) + "\n\n" + thruster_table(snap)


def thruster_table(snap: Snapshot) -> str:
    """One row per thruster of the running vehicle: its demanded normalised thrust now (the
    comparison's beside it), its limits in N and its efficiency now (faults)."""
    units = snap.cfg.units
    health = efficiency_at(snap.cfg.faults, snap.t)
    now = snap.main.thrust_now
    ghost = snap.ghost.thrust_now if snap.ghost is not None else None
    head = "| thruster | demand now |" + (" comparison |" if ghost is not None else "") + \
        " limits (N) | efficiency |"
    lines = [head, "|---" * (4 + (ghost is not None)) + "|"]
    for i, u in enumerate(units):
        if i >= len(now):  # the snapshot of the vehicle before: the next one matches
            break
        cells = [u.name, _thrust(now[i])]
        if ghost is not None:
            cells.append(_thrust(ghost[i]) if i < len(ghost) else "–")
        e = float(health[i])
        cells += [f"{u.f_min:g} .. {u.f_max:g}",
                  "**dead**" if e == 0.0 else (f"**{e:.0%}**" if e < 1.0 else "100%")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _thrust(value: float) -> str:
    text = f"{value:+.2f}"
    return f"**{text}**" if abs(value) > 1.0 else text
