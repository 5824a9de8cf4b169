"""Figures of merit of a run: the paper's Tables 2/3 form and our own.

All functions take the records of one run (``sim.StepRecord``, one per control period) and the
config that produced them. ``metrics`` returns a JSON-ready dict; its keys are documented in
``docs/metrics.md`` and used by the CLI, the reproduction report and the tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from uuv_dash.config import LimitsConfig, RunConfig
from uuv_dash.period import signed_peak
from uuv_dash.registry import CONTROLLERS
from uuv_dash.runlog import Records, StepRecord
from uuv_dash.vehicle import ssa

Array = np.ndarray
LIMIT_TOL = 1e-9


def stack(records: Sequence[StepRecord], name: str) -> Array:
    """One field of every record as an array, shape (n, ...): from a run's arrays
    (``Records.column``, the same floats) or record by record."""
    if isinstance(records, Records):
        return records.column(name)
    return np.array([getattr(r, name) for r in records], dtype=float)


def statuses(records: Sequence[StepRecord]) -> list[str]:
    """Every record's status."""
    return records.statuses() if isinstance(records, Records) else [r.status for r in records]


def limit_violations(nu_cmd: Array, dnu_cmd: Array, limits: LimitsConfig,
                     tol: float = LIMIT_TOL) -> Array:
    """Per control sample (n,), True where the command or its change left the limits.

    A command outside [nu_min, nu_max] is not a violation while it is returning at the full
    allowed rate from a previous command that was outside too (a start outside the band, or
    limits tightened mid-run): no controller could do better, and the MPC does exactly that.
    """
    lo, hi = np.asarray(limits.nu_min) - tol, np.asarray(limits.nu_max) + tol
    dmin, dmax = np.asarray(limits.dnu_min), np.asarray(limits.dnu_max)
    prev = nu_cmd - dnu_cmd
    above = (nu_cmd > hi) & ~((prev > hi) & (dnu_cmd <= dmin + tol))
    below = (nu_cmd < lo) & ~((prev < lo) & (dnu_cmd >= dmax - tol))
    rate = (dnu_cmd < dmin - tol) | (dnu_cmd > dmax + tol)
    return (above | below | rate).any(axis=1)


def position_errors(records: Sequence[StepRecord]) -> Array:
    """Distance (m) to the reference point at the end of every control period, shape (n,)."""
    return np.linalg.norm(stack(records, "eta")[:, :3] - stack(records, "eta_d")[:, :3], axis=1)


def _rms(x: Array) -> float | None:
    """RMS of ``x``; None for an empty window (a run shorter than it), JSON's null."""
    return float(np.sqrt(np.mean(x**2))) if len(x) else None


def _round(x: Any) -> Any:
    """Plain floats/lists for JSON."""
    if isinstance(x, np.ndarray):
        return [float(v) for v in x]
    return float(x)


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None, so strict JSON can carry it."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _peak_angle(records: Sequence[StepRecord], i: int) -> float:
    """The largest |roll| (i = 0) or |pitch| (1) over every inner step, rad."""
    if isinstance(records, Records) and not records.six_dof:
        return 0.0
    peaks = [r.roll_pitch[i] for r in records if r.roll_pitch is not None]
    return float(max(peaks)) if peaks else 0.0


def metrics(records: Sequence[StepRecord], cfg: RunConfig, controller: str | None = None
            ) -> dict[str, Any]:
    """The metrics of one run (see module docstring); vectors are per DOF or per thruster."""
    controller = controller or cfg.controller
    if not records:
        raise ValueError("no records: the run did not advance")
    t = stack(records, "t")
    thrust = stack(records, "thrust")
    early = t <= 5.0 + 1e-9
    err = position_errors(records)
    head = ssa(stack(records, "eta")[:, 3] - stack(records, "eta_d")[:, 3])
    solve_ms = stack(records, "solve_time_s") * 1e3
    status = statuses(records)
    has_cmd = CONTROLLERS[controller].has_velocity_command
    out: dict[str, Any] = {
        "controller": controller,
        "duration_s": float(t[-1]),
        "peak_thrust_norm": _round(signed_peak(thrust)),
        "peak_thrust_norm_first_5s": _round(signed_peak(thrust[early])),
        "saturated_fraction": _round(stack(records, "sat_steps").sum(axis=0)
                                     / (len(records) * cfg.inner_steps)),
        "final_position_error_m": float(err[-1]),
        "rms_position_error_m": _rms(err),
        "rms_position_error_after_5s_m": _rms(err[t > 5.0 + 1e-9]),
        "final_heading_error_rad": float(abs(head[-1])),
        "solve_time_ms": {"p50": float(np.percentile(solve_ms, 50)),
                          "p95": float(np.percentile(solve_ms, 95)),
                          "max": float(solve_ms.max())},
        "solver_failures": int(sum(s.startswith("fallback") for s in status)),
        "delivered_tau_error_rms": _round(np.sqrt(stack(records, "tau_error_sq").sum(axis=0)
                                                  / (len(records) * cfg.inner_steps))),
        "peak_delivered_thrust_norm": _round(signed_peak(stack(records, "thrust_delivered"))),
        "diverged": status[-1] == "diverged",
        # the 6-DOF plant's roll and pitch (0 on the 4-DOF plant, which has neither)
        "max_abs_roll_rad": _peak_angle(records, 0),
        "max_abs_pitch_rad": _peak_angle(records, 1),
    }
    if has_cmd:
        nu_cmd, dnu = stack(records, "nu_cmd"), stack(records, "dnu_cmd")
        out["max_abs_nu_cmd"] = _round(np.abs(nu_cmd).max(axis=0))
        out["max_abs_dnu_cmd"] = _round(np.abs(dnu).max(axis=0))
        out["cmd_limit_violations"] = int(limit_violations(nu_cmd, dnu, cfg.limits).sum())
    else:  # a force-level PID issues no velocity command to limit
        out["max_abs_nu_cmd"] = None
        out["max_abs_dnu_cmd"] = None
        out["cmd_limit_violations"] = None
    return out
