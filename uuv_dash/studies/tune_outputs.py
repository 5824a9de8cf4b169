"""What a tuning study leaves in its folder: ``pareto.csv``, ``pareto.json``, a config per
Pareto trial and preset, and ``report.html``; and which tuned parameters matter for each
objective (:func:`importances`, Optuna's PED-ANOVA evaluator)."""

from __future__ import annotations

import csv
import io
import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uuv_dash.files import write_atomic
from uuv_dash.studies.space import Range
from uuv_dash.studies.trials import CONSTRAINTS, TrialResult, TuneSpec

if TYPE_CHECKING:
    import optuna

MIN_TRIALS_FOR_IMPORTANCE = 4
"""Fewer complete trials say nothing about which parameter matters."""


def importances(spec: TuneSpec, study: optuna.Study) -> dict[str, dict[str, float]]:
    """Objective -> tuned field -> its importance (summing to 1 per objective), from the
    study's complete trials by PED-ANOVA (which needs no model fit and no scikit-learn: it
    compares where the good trials' values lie with where all trials' lie); empty with fewer
    than :data:`MIN_TRIALS_FOR_IMPORTANCE` complete trials."""
    import optuna

    complete = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    if len(complete) < MIN_TRIALS_FOR_IMPORTANCE:
        return {}
    names = [r.field for r in spec.params]
    out: dict[str, dict[str, float]] = {}
    with warnings.catch_warnings():  # "computes the importances ... to achieve low target"
        warnings.simplefilter("ignore", UserWarning)
        for i, o in enumerate(spec.objectives):
            got = optuna.importance.get_param_importances(
                study, evaluator=optuna.importance.PedAnovaImportanceEvaluator(), params=names,
                target=lambda t, i=i: t.values[i])
            out[o] = {n: float(got.get(n, 0.0)) for n in names}
    return out


def importances_of(params: Sequence[Range], objectives: Sequence[str],
                   points: Sequence[tuple[dict[str, float], Sequence[float]]]
                   ) -> dict[str, dict[str, float]]:
    """:func:`importances` of trials held elsewhere (the dashboard's): ``points`` are
    ``(parameter values, objective values)``, put into an in-memory study first."""
    import optuna

    dists: dict[str, optuna.distributions.BaseDistribution] = {
        r.field: optuna.distributions.IntDistribution(int(r.lo), int(r.hi)) if r.integer
        else optuna.distributions.FloatDistribution(r.lo, r.hi, log=r.log) for r in params}
    study = optuna.create_study(directions=["minimize"] * len(objectives))
    for values, objective_values in points:
        inside = {r.field: values[r.field] for r in params
                  if r.field in values and r.lo <= values[r.field] <= r.hi}
        if len(inside) == len(dists):
            study.add_trial(optuna.trial.create_trial(params=inside, distributions=dists,
                                                      values=list(objective_values)))
    spec = TuneSpec(presets=(), params=tuple(params), objectives=tuple(objectives))
    return importances(spec, study)


def saved_configs(spec: TuneSpec, r: TrialResult) -> dict[str, str]:
    """The configs a trial leaves behind: its presets' (a scenario's is its preset's with the
    perturbation added, which is not part of the tuned config)."""
    return {p: r.configs[p] for p, _ in spec.presets if p in r.configs}


def config_name(number: int, preset: str) -> str:
    return f"trial-{number:04d}-{preset}.json"


def write_outputs(out: Path, spec: TuneSpec, results: Sequence[TrialResult],
                  front: Sequence[TrialResult], base: dict[str, Any] | None,
                  importance: dict[str, dict[str, float]] | None = None) -> None:
    """pareto.csv, pareto.json, a config per Pareto trial and preset, report.html."""
    names = [r.field for r in spec.params]
    presets = [n for n, _ in spec.presets]
    nominal = [f"nominal.{o}" for o in spec.objectives] if spec.scenarios else []
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trial", *spec.objectives, *nominal, *names])
    for r in front:
        w.writerow([r.number, *(repr(v) for v in r.values),
                    *(repr(v) for v in (r.nominal if nominal else ())),
                    *(repr(r.params[n]) for n in names)])
    write_atomic(out / "pareto.csv", buf.getvalue())
    for r in front:
        for preset, js in saved_configs(spec, r).items():
            write_atomic(out / config_name(r.number, preset), js)
    doc = {"study": spec.study_name, "objectives": list(spec.objectives),
           "constraints": list(CONSTRAINTS[: len(front[0].constraints)] if front else CONSTRAINTS),
           "params": [{"field": p.field, "lo": p.lo, "hi": p.hi, "log": p.log}
                      for p in spec.params],
           "presets": presets, "trials_complete": len(results),
           "scenarios": [n for n, _ in spec.scenarios], "aggregate": spec.aggregate,
           "baseline": base, "importance": importance or {},
           "pareto": [{"trial": r.number, "values": list(r.values), "nominal": list(r.nominal),
                       "params": r.params, "constraints": list(r.constraints),
                       "configs": {p: config_name(r.number, p)
                                   for p in saved_configs(spec, r)},
                       "metrics": r.metrics} for r in front]}
    write_atomic(out / "pareto.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    from uuv_dash.studies.report_tune import tune_html

    write_atomic(out / "report.html", tune_html(spec, results, front, base, importance))
