"""What a tuning study is and what it yields: :class:`TuneSpec`, :class:`TrialResult`, the
objectives and constraints of one run's metrics, and the Pareto front. Read by the study's
driver (``tune``), its report (``report_tune``) and the dashboard's tuning panel."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeVar

from uuv_dash.studies.space import Range

DEFAULT_OBJECTIVES = ("rms_position_error_after_5s_m", "peak_thrust_norm")
OBJECTIVE_METRICS = (
    "peak_thrust_norm", "peak_thrust_norm_first_5s", "saturated_fraction",
    "final_position_error_m", "rms_position_error_m", "rms_position_error_after_5s_m",
    "final_heading_error_rad", "solver_failures", "max_abs_nu_cmd", "max_abs_dnu_cmd",
    "cmd_limit_violations", "peak_delivered_thrust_norm", "delivered_tau_error_rms",
    "max_abs_roll_rad", "max_abs_pitch_rad",
)
"""Metrics an objective can be (vectors count by their largest |element|): the reproducible
numeric ones (``docs/metrics.md``); solver times are wall-clock and cannot be."""
CONSTRAINTS = ("cmd_limit_violations", "diverged", "solver_failures", "thrust_over_limit")
FAILED = 1e12
"""Objective and constraint value of a run without metrics (refused config, crash)."""


@dataclass(frozen=True)
class TuneSpec:
    """What a study tunes. ``presets`` are ``(name, config JSON)``; a trial's config for a
    preset is that JSON with the trial's parameter values set."""

    presets: tuple[tuple[str, str], ...]
    params: tuple[Range, ...]
    objectives: tuple[str, ...] = DEFAULT_OBJECTIVES
    controller: str | None = None
    sampler: str = "tpe"
    seed: int | None = 0
    thrust_limit: float | None = 1.0
    """Constraint max |normalised thrust| <= this; None drops the constraint."""
    storage: str | None = None
    """An Optuna storage URL (``sqlite:///path.db``); None keeps the study in memory."""
    study_name: str = "tune"

    def signature(self) -> dict[str, Any]:
        """What a continued study must share with the one in storage."""
        return {"presets": [n for n, _ in self.presets],
                "params": [[r.field, r.lo, r.hi, r.log] for r in self.params],
                "objectives": list(self.objectives), "controller": self.controller,
                "thrust_limit": self.thrust_limit}


@dataclass(frozen=True)
class TrialResult:
    """One finished trial, as ``on_trial`` receives it and ``pareto.json`` lists it."""

    number: int
    params: dict[str, float]
    values: tuple[float, ...]
    """Objective values (worst preset each), in ``spec.objectives`` order."""
    constraints: tuple[float, ...]
    """In ``CONSTRAINTS`` order (the last only with a thrust limit); feasible iff all <= 0."""
    feasible: bool
    configs: dict[str, str] = field(repr=False)
    """Preset name -> the config JSON that was run (re-runs to the same metrics)."""
    metrics: dict[str, dict[str, Any] | None] = field(repr=False)
    statuses: dict[str, str] = field(default_factory=dict)


def objective(name: str, m: dict[str, Any] | None) -> float:
    """The value of metric ``name`` as an objective: vectors by their largest |element|; a
    missing value (a run without metrics, a diverged run's NaN) is ``FAILED``."""
    value = None if m is None else m.get(name)
    if isinstance(value, list):
        finite = [abs(v) for v in value if v is not None]
        value = max(finite) if len(finite) == len(value) and finite else None
    if value is None or isinstance(value, bool) or not math.isfinite(float(value)):
        return FAILED
    return float(value)


def constraint_values(m: dict[str, Any] | None, thrust_limit: float | None) -> list[float]:
    """The constraints of one run, feasible iff every value <= 0."""
    if m is None:
        return [FAILED] * (len(CONSTRAINTS) - (thrust_limit is None))
    out = [float(m.get("cmd_limit_violations") or 0), 1.0 if m["diverged"] else 0.0,
           float(m["solver_failures"])]
    if thrust_limit is not None:
        out.append(min(objective("peak_thrust_norm", m) - thrust_limit, FAILED))
    return out


class Scored(Protocol):
    """What the Pareto front reads of a trial: a ``TrialResult``, or the dashboard's own."""

    @property
    def number(self) -> int: ...
    @property
    def values(self) -> tuple[float, ...]: ...
    @property
    def feasible(self) -> bool: ...


T = TypeVar("T", bound=Scored)


def pareto_front(results: Sequence[T]) -> list[T]:
    """The feasible trials no other feasible trial dominates, by trial number."""
    ok = [r for r in results if r.feasible]

    def dominates(a: T, b: T) -> bool:
        return all(x <= y for x, y in zip(a.values, b.values, strict=True)) and a.values != b.values

    return sorted((r for r in ok if not any(dominates(o, r) for o in ok)),
                  key=lambda r: r.number)
