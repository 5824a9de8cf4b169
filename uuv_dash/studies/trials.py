"""What a tuning study is and what it yields: :class:`TuneSpec`, :class:`TrialResult`, the
objectives and constraints of one run's metrics, and the Pareto front. Read by the study's
driver (``tune``), its report (``report_tune``) and the dashboard's tuning panel."""

from __future__ import annotations

import hashlib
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
    scenarios: tuple[tuple[str, str], ...] = ()
    """Perturbed copies of the presets, ``(name, config JSON)``, drawn once for the study
    (``studies.scenarios``): every trial meets the same ones."""
    aggregate: str = "worst"
    """How an objective is taken over the presets and the scenarios: ``worst``, ``mean`` or
    ``cvar:ALPHA`` (the mean of the worst ALPHA fraction)."""

    @property
    def runs(self) -> tuple[tuple[str, str], ...]:
        """Every run of a trial: the presets, then the scenarios."""
        return self.presets + self.scenarios

    def signature(self) -> dict[str, Any]:
        """What a continued study must share with the one in storage."""
        sig: dict[str, Any] = {
            "presets": [n for n, _ in self.presets],
            "params": [[r.field, r.lo, r.hi, r.log] for r in self.params],
            "objectives": list(self.objectives), "controller": self.controller,
            "thrust_limit": self.thrust_limit}
        if self.scenarios:  # absent otherwise: studies stored before scenarios still resume
            sig["scenarios"] = [[n, hashlib.sha256(js.encode()).hexdigest()[:16]]
                                for n, js in self.scenarios]
            sig["aggregate"] = self.aggregate
        return sig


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
    nominal: tuple[float, ...] = ()
    """Objective values on the presets alone (worst preset each); equal to ``values`` when
    the study has no scenarios."""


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


def parse_aggregate(text: str) -> str:
    """``worst``, ``mean`` or ``cvar:ALPHA`` with 0 < ALPHA <= 1 (ValueError naming it)."""
    if text in ("worst", "mean"):
        return text
    head, _, alpha = text.partition(":")
    try:
        ok = head == "cvar" and 0.0 < float(alpha) <= 1.0
    except ValueError:
        ok = False
    if not ok:
        raise ValueError(f"--aggregate: worst, mean or cvar:ALPHA with 0 < ALPHA <= 1, "
                         f"got {text!r}")
    return text


def aggregate(values: Sequence[float], how: str) -> float:
    """``values`` (one per run, minimised) taken together: the largest (``worst``), the mean,
    or the mean of the ceil(ALPHA n) largest (``cvar:ALPHA``, the conditional value at risk)."""
    if how == "worst":
        return max(values)
    if how == "mean":
        return math.fsum(values) / len(values)
    k = max(1, math.ceil(float(how.partition(":")[2]) * len(values) - 1e-9))
    return math.fsum(sorted(values)[-k:]) / k


def score(spec: TuneSpec, metrics: dict[str, dict[str, Any] | None]
          ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """``(values, nominal, constraints)`` of one trial from its runs' metrics (run name ->
    metrics, None for a run without): ``nominal`` is each objective over the worst preset,
    ``values`` the same over presets and scenarios by ``spec.aggregate``; each constraint is
    the largest over every run (it must hold in every scenario)."""
    presets = [n for n, _ in spec.presets]
    runs = [n for n, _ in spec.runs]
    nominal = tuple(max(objective(o, metrics.get(p)) for p in presets) for o in spec.objectives)
    values = tuple(aggregate([objective(o, metrics.get(p)) for p in runs], spec.aggregate)
                   for o in spec.objectives) if spec.scenarios else nominal
    cons = tuple(max(col) for col in zip(*(constraint_values(metrics.get(p), spec.thrust_limit)
                                           for p in runs), strict=True))
    return values, nominal, cons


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
