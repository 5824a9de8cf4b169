"""Calibration of the paper's unknowns to its Tables 2 and 3 (system identification from
published results).

The paper gives the method but not the vehicle: the hydrodynamic derivatives, the thruster
geometry and the inner-loop gains under backstepping are not published. :data:`UNKNOWNS`
declares each with a physically plausible range and the reason for it; :func:`fit` searches
them with Optuna (TPE, ask-and-tell) for the smallest :func:`distance` of our peak normalised
thrust to the paper's tables, under the constraint that every claim of ``reproduce`` still
holds. ``f_max`` stays the brochure's 127.5 N: it is a normalisation, not an unknown.

One trial is a handful of closed-loop runs, each ``evaluate(config_json, controller)``: a JSON
config in, its metrics out (``batch.evaluate``), on the batch engine's worker processes
(:func:`evaluate_all`). The fitted
values are stored as presets (``presets/calibrated/``) with ``meta.calibration`` saying how.
docs/paper.md, "Calibration", has the ranges, the residuals and the caveats.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.paper.reproduce import PAPER_TABLES, SCENARIOS, TABLE_METRIC, Claim, Run, claims
from uuv_dash.presets import PRESET_DIR, load_preset
from uuv_dash.studies.batch import Engine, Job, LocalEngine, evaluate

if TYPE_CHECKING:
    import optuna

Tables = dict[str, dict[str, tuple[float, ...]]]
"""scenario -> method -> (T1..T5), the form of ``reproduce.PAPER_TABLES``."""
Values = dict[str, Any]
"""unknown name -> value."""

METHODS = ("backstepping", "mpc-smc")
MPC_TOL = 0.1
"""The goal for MPC-SMC entries: within 0.1 of the paper's (normalised thrust)."""
BS_FACTOR = 1.5
"""The goal for backstepping entries: within a factor of 1.5 of the paper's."""
SIGN_PENALTY = 4.0
"""Cost of a wrong sign, in squared goal units: as much as missing the goal twice over."""
CALIBRATED_DIR = PRESET_DIR / "calibrated"
OBJECTIVE = (f"mean over the fitted entries of r^2 + {SIGN_PENALTY:g} [wrong sign], "
             f"r = (ours - paper) / {MPC_TOL:g} for MPC-SMC, "
             f"r = ln(|ours| / |paper|) / ln {BS_FACTOR:g} for backstepping")


@dataclass(frozen=True)
class Unknown:
    """One unknown of the paper: a range (or choices), today's assumed value, and why."""

    name: str
    lo: float = 0.0
    hi: float = 0.0
    assumed: float | str = 0.0
    reason: str = ""
    log: bool = False
    choices: tuple[str, ...] = ()

    def suggest(self, trial: optuna.Trial) -> float | str:
        if self.choices:
            return trial.suggest_categorical(self.name, self.choices)
        return trial.suggest_float(self.name, self.lo, self.hi, log=self.log)


_ADDED = "hull of 60 kg and 1.0 x 0.6 x 0.5 m; +-50 % of the assumed value (docs/paper.md)"
_DAMP = "sized for about 1.5 m/s, 0.55 m/s and 2 rad/s at full thrust; +-50 % of the assumed"
_HOLD = ("how the 0.1 s command reaches the 0.01 s inner loop is not stated: a ramp "
         "(feed-forward of its rate) or a held step")
UNKNOWNS: tuple[Unknown, ...] = (
    Unknown("X_udot", -45.0, -15.0, -30.0, _ADDED),
    Unknown("Y_vdot", -75.0, -25.0, -50.0, _ADDED),
    Unknown("Z_wdot", -105.0, -35.0, -70.0, _ADDED),
    Unknown("N_rdot", -6.0, -2.0, -4.0, _ADDED),
    Unknown("X_u", 10.0, 30.0, 20.0, _DAMP),
    Unknown("Y_v", 15.0, 45.0, 30.0, _DAMP),
    Unknown("Z_w", 20.0, 60.0, 40.0, _DAMP),
    Unknown("N_r", 5.0, 15.0, 10.0, _DAMP),
    Unknown("X_uu", 75.0, 225.0, 150.0, _DAMP),
    Unknown("Y_vv", 125.0, 375.0, 250.0, _DAMP),
    Unknown("Z_ww", 175.0, 525.0, 350.0, _DAMP),
    Unknown("N_rr", 20.0, 60.0, 40.0, _DAMP),
    Unknown("alpha_deg", 30.0, 50.0, 45.0,
            "Fig. 6 is missing; 31 deg matches the brochure's 42/25 kgf forward/lateral ratio, "
            "45 deg is the symmetric reading"),
    Unknown("lx", 0.2, 0.5, 0.35, "thrusters inside the hull's 1.0 m length"),
    Unknown("ly", 0.1, 0.3, 0.22, "thrusters inside the hull's 0.6 m beam"),
    Unknown("bs_k", 4.0, 16.0, 12.0,
            "the paper prints k1 = k2 = k3 = 12, but its 'nearly 5 m/s' surge and 4 rad/s "
            "yaw rate are what about 5 gives on our law"),
    Unknown("bs_lam", 0.1, 2.0, 1.0, "the inner loop's Lambda under backstepping is not "
            "given (1/s)", log=True),
    Unknown("bs_k_ratio", 0.05, 2.0, 1.0, "the inner loop's K in surge and sway under "
            "backstepping, as a multiple of M (1/s); not given", log=True),
    Unknown("bs_kz_ratio", 0.05, 2.0, 1.0, "the same in heave, which alone drives T5",
            log=True),
    Unknown("bs_kr_ratio", 0.05, 2.0, 1.0, "the same in yaw, which alone tells T1 from T3 "
            "and T2 from T4", log=True),
    Unknown("bs_gamma_ratio", 0.02, 1.0, 0.25, "Gamma under backstepping as a multiple of "
            "K (1/s); not given, kept below K", log=True),
    Unknown("bs_hold", assumed="ramp", choices=("ramp", "step"), reason=_HOLD),
    Unknown("mpc_hold", assumed="ramp", choices=("ramp", "step"), reason=_HOLD),
)
BY_NAME = {u.name: u for u in UNKNOWNS}
_VECTOR = {"X_udot": ("vehicle.added_mass", 0), "Y_vdot": ("vehicle.added_mass", 1),
           "Z_wdot": ("vehicle.added_mass", 2), "N_rdot": ("vehicle.added_mass", 3),
           "X_u": ("vehicle.linear_damping", 0), "Y_v": ("vehicle.linear_damping", 1),
           "Z_w": ("vehicle.linear_damping", 2), "N_r": ("vehicle.linear_damping", 3),
           "X_uu": ("vehicle.quadratic_damping", 0), "Y_vv": ("vehicle.quadratic_damping", 1),
           "Z_ww": ("vehicle.quadratic_damping", 2), "N_rr": ("vehicle.quadratic_damping", 3)}


def assumed_values(names: Iterable[str] | None = None) -> Values:
    """Today's assumptions (the presets' values) of the named unknowns (default: all)."""
    return {n: BY_NAME[n].assumed for n in (names or BY_NAME)}


def _masses(base: cfgmod.RunConfig, v: Values) -> list[float]:
    """M per DOF (rigid body plus added mass) of the vehicle the unknowns ``v`` describe."""
    rigid = (base.vehicle.mass,) * 3 + (base.vehicle.iz,)
    return [r - float(v[n]) for r, n in zip(rigid, ("X_udot", "Y_vdot", "Z_wdot", "N_rdot"),
                                            strict=True)]


def _inner(lam: float, k: Sequence[float], gamma_ratio: float) -> dict[str, Any]:
    k = [round(x, 12) for x in k]
    return {"smc.lam": [round(lam, 12)] * 4, "smc.k": k,
            "smc.gamma": [round(gamma_ratio * x, 12) for x in k]}


def _common(base: cfgmod.RunConfig, values: Values) -> dict[str, Any]:
    """The dotted-path values of the MPC-SMC run (and of the vehicle under every controller).
    Its inner loop keeps the assumed Lambda = 1, K = M, Gamma = M / 4 per DOF with the fitted
    M: under MPC-SMC the inner loop's gains barely move the tables (a factor of 2 either way
    changes no entry by 0.01; the command's feed-forward does the work), so they are not
    fitted."""
    v = assumed_values() | values
    out: dict[str, Any] = {f"{path}[{i}]": float(v[name]) for name, (path, i) in _VECTOR.items()}
    out |= {f"thrusters.{n}": float(v[n]) for n in ("alpha_deg", "lx", "ly")}
    out["backstepping.k"] = [float(v["bs_k"])] * 3
    out["smc.command_hold"] = v["mpc_hold"]
    return out | _inner(1.0, _masses(base, v), 0.25)


def _backstepping_smc(base: cfgmod.RunConfig, values: Values) -> dict[str, Any]:
    """The inner loop under backstepping: Lambda, K = ratio * M per DOF (surge and sway one
    ratio, heave and yaw their own) and Gamma = ratio * K, and its command hold."""
    v = assumed_values() | values
    ratios = [float(v["bs_k_ratio"])] * 2 + [float(v["bs_kz_ratio"]), float(v["bs_kr_ratio"])]
    k = [r * m for r, m in zip(ratios, _masses(base, v), strict=True)]
    return _inner(float(v["bs_lam"]), k, float(v["bs_gamma_ratio"])) | {
        "smc.command_hold": v["bs_hold"]}


def apply(base: cfgmod.RunConfig, values: Values, controller: str) -> cfgmod.RunConfig:
    """The config a run of ``controller`` uses with the unknowns ``values`` written into
    ``base`` (unknowns not in ``values`` keep the assumed value); equal to
    ``for_controller(calibrated(base, values), controller)``."""
    out = _common(base, values) | {"controller": controller}
    if controller == "backstepping":
        out |= _backstepping_smc(base, values)
    return cfgmod.with_values(base, out)


def calibrated(base: cfgmod.RunConfig, values: Values) -> cfgmod.RunConfig:
    """``base`` with the unknowns written in for every controller: vehicle, thrusters and the
    MPC-SMC's hold directly, the backstepping's inner loop as its ``controller_overrides``."""
    overrides = [f"backstepping:{k}={json.dumps(x)}"
                 for k, x in _backstepping_smc(base, values).items()]
    return cfgmod.with_values(base, _common(base, values) | {"controller_overrides": overrides})


# ---------------------------------------------------------------------------------------------
# Evaluation: one closed-loop run per (config, controller), on a pool of processes
# ---------------------------------------------------------------------------------------------


def evaluate_all(jobs: Sequence[tuple[str, str]], engine: Engine | None
                 ) -> list[dict[str, Any] | None]:
    """The metrics of every (config_json, controller) job, in order (None for a run that
    failed): ``batch.evaluate`` on ``engine``'s workers, or here if there is none."""
    if engine is None or not jobs:
        results = [evaluate(c, k) for c, k in jobs]
    else:
        results = [{}] * len(jobs)
        for i, r in engine.imap([Job(c, k) for c, k in jobs]):
            results[i] = r
    return [_plain_floats(r["metrics"]) for r in results]


def _plain_floats(m: dict[str, Any] | None) -> dict[str, Any] | None:
    """``batch.evaluate``'s metrics with its JSON nulls (non-finite values) back as NaN, which
    the objective and the claims take as failures."""
    if m is None:
        return None
    return {k: math.nan if v is None else [math.nan if x is None else x for x in v]
            if isinstance(v, list) else v for k, v in m.items()}


# ---------------------------------------------------------------------------------------------
# Objective and constraint
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Residual:
    """One table entry: ours against the paper's, its normalised residual r and its sign."""

    scenario: str
    method: str
    thruster: int
    paper: float
    ours: float
    r: float
    sign_ok: bool

    @property
    def within_goal(self) -> bool:
        return self.sign_ok and abs(self.r) <= 1.0


def residuals(ours: Tables, paper: Tables, scenarios: Sequence[str]) -> list[Residual]:
    """Per entry of the ``scenarios``' tables: r = (ours - paper) / 0.1 for MPC-SMC (the goal
    is |r| <= 1: within 0.1), r = ln(|ours| / |paper|) / ln 1.5 for backstepping (|r| <= 1:
    within a factor of 1.5). A magnitude ratio rather than a difference for backstepping,
    whose entries span 0.07 to 3.9 and are saturated demands, not thrusts."""
    out = []
    for s in scenarios:
        for m in METHODS:
            for i, (p, o) in enumerate(zip(paper[s][m], ours[s][m], strict=True)):
                if not math.isfinite(o):
                    r = 1e3
                elif m == "mpc-smc":
                    r = (o - p) / MPC_TOL
                else:
                    r = math.log(max(abs(o), 1e-3) / abs(p)) / math.log(BS_FACTOR)
                out.append(Residual(s, m, i + 1, p, o, r, o * p > 0.0))
    return out


def distance(res: Sequence[Residual]) -> float:
    """The objective (:data:`OBJECTIVE`): sign-aware, so a wrong sign costs more than a wrong
    size; 0 only at the paper's numbers."""
    return sum(x.r**2 + SIGN_PENALTY * (not x.sign_ok) for x in res) / len(res)


@dataclass(frozen=True)
class Outcome:
    """One evaluated set of values: the tables, the claims (empty if not checked), and the
    objective on them."""

    values: Values
    tables: Tables
    objective: float
    residuals: tuple[Residual, ...]
    claims_passed: tuple[bool, ...] = ()
    claim_texts: tuple[str, ...] = ()
    violations: tuple[float, ...] = ()
    """Per claim, how far it fails relative to its threshold (0 where it holds)."""

    @property
    def checked(self) -> bool:
        return bool(self.claims_passed)

    @property
    def feasible(self) -> bool:
        return all(self.claims_passed)


Metrics = dict[tuple[str, str], dict[str, Any] | None]
"""(scenario, controller) -> the metrics of that run."""
SPIRAL_TABLE_S = 5.0
"""Table 2 covers the spiral's first 5 s, so a 5 s run gives it (the runs are causal)."""


@dataclass
class Problem:
    """What one fit evaluates: the scenarios whose tables enter the objective, the targets,
    and whether the claims are checked (they need every scenario's full 30 s runs)."""

    fit_scenarios: tuple[str, ...] = ("spiral",)
    targets: Tables = field(default_factory=lambda: PAPER_TABLES)
    check_claims: bool = True
    _bases: dict[str, cfgmod.RunConfig] = field(default_factory=dict, repr=False)

    def base(self, scenario: str) -> cfgmod.RunConfig:
        if scenario not in self._bases:
            self._bases[scenario] = load_preset(scenario)
        return self._bases[scenario]

    def _table_duration(self, scenario: str) -> float | None:
        return SPIRAL_TABLE_S if scenario == "spiral" else None

    def table_jobs(self, values: Values) -> list[tuple[str, str, float | None]]:
        """(scenario, controller, duration or None for the preset's) of the objective's runs."""
        return [(s, c, self._table_duration(s)) for s in self.fit_scenarios for c in METHODS]

    def claim_jobs(self, done: Metrics) -> list[tuple[str, str, float | None]]:
        """The full-length runs the claims need beyond the full-length ones in ``done``."""
        need = [(s, c) for s in SCENARIOS for c in METHODS] + [("spiral", "pid")]
        return [(s, c, None) for s, c in need
                if (s, c) not in done or self._table_duration(s) is not None]

    def run(self, batch: Sequence[tuple[Values, Sequence[tuple[str, str, float | None]]]],
            pool: Engine | None) -> list[Metrics]:
        """The metrics of each (values, jobs) of ``batch``, every run on the pool at once."""
        flat = []
        for values, jobs in batch:
            for s, c, duration in jobs:
                base = self.base(s) if duration is None else cfgmod.with_values(
                    self.base(s), {"sim.duration": duration})
                flat.append((cfgmod.dumps(apply(base, values, c)), c))
        results = iter(evaluate_all(flat, pool))
        return [{(s, c): next(results) for s, c, _ in jobs} for _, jobs in batch]

    def outcome(self, values: Values, tables_m: Metrics, full: Metrics | None) -> Outcome:
        """The outcome of ``values`` from its table runs and, if checked, its full runs."""
        tables: Tables = {}
        for (s, c), m in tables_m.items():  # a run that failed (None) has no table: NaN
            tables.setdefault(s, {})[c] = tuple(m[TABLE_METRIC[s]]) if m else (math.nan,) * 5
        res = residuals(tables, self.targets, self.fit_scenarios)
        if full is None:
            return Outcome(values, tables, distance(res), tuple(res))
        merged = {k: m for k, m in tables_m.items() if self._table_duration(k[0]) is None}
        merged |= full
        if any(m is None for m in merged.values()):
            return Outcome(values, tables, distance(res), tuple(res), (False,),
                           ("every run completes",), (1.0,))
        # the claims read the limits from the runs' configs; the unknowns do not change them
        runs = [Run(s, c, self.base(s), [], m) for (s, c), m in merged.items()]
        checked = claims(runs)
        return Outcome(values, tables, distance(res), tuple(res),
                       tuple(c.passed for c in checked), tuple(c.text for c in checked),
                       tuple(_violation(c) for c in checked))


def _violation(claim: Claim) -> float:
    """max(0, -margin), at least 0.01 for a failed claim (a margin of 0 fails some claims);
    1 for a claim whose number is not finite (a diverged run)."""
    if not math.isfinite(claim.margin):
        return 1.0
    return 0.0 if claim.passed else max(-claim.margin, 0.01)


def evaluate_values(problem: Problem, batch: Sequence[Values], pool: Engine | None,
                    check: Callable[[Outcome], bool] = lambda o: True) -> list[Outcome]:
    """The outcomes of several sets of values. Claims (if the problem checks them) only for
    the outcomes that ``check`` selects on their objective: the full runs cost several times
    the table runs, and a set that cannot become the best needs no feasibility verdict."""
    tables = problem.run([(v, problem.table_jobs(v)) for v in batch], pool)
    outs = [problem.outcome(v, m, None) for v, m in zip(batch, tables, strict=True)]
    if not problem.check_claims:
        return outs
    pick = [i for i, o in enumerate(outs) if check(o)]
    full = problem.run([(batch[i], problem.claim_jobs(tables[i])) for i in pick], pool)
    for i, m in zip(pick, full, strict=True):
        outs[i] = problem.outcome(batch[i], tables[i], m)
    return outs


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitResult:
    best: Outcome
    start: Outcome
    trials: int
    seed: int
    unknowns: tuple[str, ...]
    fit_scenarios: tuple[str, ...]


CHECK_MARGIN = 1.0
"""Claims are checked for every trial whose objective is within this factor of the best
feasible one so far (1: only for the trials that would become the best)."""
CLAIM_PENALTY = 10.0
"""Times the claims' total violation, added to what the refining CMA-ES is told (it has no
constraints): a claim failing by 10 % of its threshold costs as much as 1 in the objective."""


class _Search:
    """The ask-evaluate-tell loop shared by the two phases, keeping the best feasible outcome.

    Only a trial that would become the best has its claims checked (``CHECK_MARGIN``); TPE
    gets the failed claims as constraints, CMA-ES as a penalty."""

    def __init__(self, problem: Problem, pool: Engine | None, batch: int,
                 progress: Callable[[int, Outcome], None] | None) -> None:
        self.problem, self.pool, self.batch, self.progress = problem, pool, batch, progress
        self.best: Outcome | None = None
        self.first: Outcome | None = None
        self.done = 0

    def _candidate(self, o: Outcome) -> bool:
        return self.best is None or o.objective <= CHECK_MARGIN * self.best.objective

    def run(self, study: optuna.Study, unknowns: Sequence[str], fixed: Values, trials: int,
            penalise: bool) -> None:
        left = trials
        while left > 0:
            asked = [study.ask() for _ in range(min(self.batch, left))]
            values = [fixed | {n: BY_NAME[n].suggest(t) for n in unknowns} for t in asked]
            outs = evaluate_values(self.problem, values, self.pool, self._candidate)
            for trial, out in zip(asked, outs, strict=True):
                # Optuna 5's constraints (<= 0 feasible), one per claim; a trial whose claims
                # were not checked has none and counts as feasible: it was no candidate for
                # the best
                for i, v in enumerate(out.violations):
                    trial.set_constraint(f"claim {i + 1}", v)
                study.tell(trial, out.objective + (CLAIM_PENALTY * sum(out.violations)
                                                   if penalise else 0.0))
                self.first = self.first or out
                ok = out.feasible and (out.checked or not self.problem.check_claims)
                if ok and (self.best is None or out.objective < self.best.objective):
                    self.best = out
                self.done += 1
                left -= 1
                if self.progress is not None:
                    self.progress(self.done, self.best or out)


def polish(problem: Problem, best: Outcome, names: Sequence[str], rounds: int,
           pool: Engine | None, n: int = 9, tries: int = 3) -> tuple[Outcome, int]:
    """Coordinate search on the grid: one unknown at a time, move to the point of its
    ``n``-point grid (or choice) with the lowest objective on which every claim holds (the
    ``tries`` lowest are checked). Samplers seldom put an unknown exactly on a bound, where
    several of the fit's ended up (the thruster arms). Returns the outcome and the number of
    sets evaluated."""
    evaluated = 0
    for _ in range(rounds):
        moved = False
        for name in names:
            points = [x for x in grid(BY_NAME[name], n) if x != best.values[name]]
            outs = evaluate_values(problem, [best.values | {name: x} for x in points], pool,
                                   lambda o: False)
            better = sorted((o for o in outs if o.objective < best.objective),
                            key=lambda o: o.objective)[:tries]
            evaluated += len(points) + len(better)
            if problem.check_claims and better:
                better = [o for o in evaluate_values(problem, [o.values for o in better], pool)
                          if o.feasible]
            if better:
                best, moved = better[0], True
        if not moved:
            break
    return best, evaluated


def fit(problem: Problem, unknowns: Sequence[str], trials: int, seed: int = 0,
        start: Values | None = None, workers: int = 2, batch: int = 4, refine: float = 0.0,
        rounds: int = 0, hold: Values | None = None,
        progress: Callable[[int, Outcome], None] | None = None) -> FitResult:
    """Minimise :func:`distance` over ``unknowns`` (names in :data:`UNKNOWNS`) in ``trials``
    trials, the first at ``start`` (default: today's assumptions), subject to every claim
    holding if ``problem.check_claims``.

    Two phases: TPE (multivariate, constrained) over the whole box for a fraction
    1 - ``refine`` of the trials, then CMA-ES on the continuous unknowns from TPE's best,
    with the choices held (TPE finds the basin; CMA-ES, which adapts a covariance, walks
    down the narrow valleys of correlated unknowns that TPE samples poorly); then up to
    ``rounds`` rounds of :func:`polish`. Trials are asked ``batch`` at a time and their runs
    spread over ``workers`` processes (0: here). Unknowns not fitted are held at ``hold``
    (default: assumed). ``FitResult.trials`` counts every evaluated set, the polish's too."""
    import warnings

    import optuna  # here: the CLI and the presets' readers need no optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    start = assumed_values(unknowns) | (start or {})
    n_refine = round(refine * trials)
    sampler = optuna.samplers.TPESampler(
        seed=seed, multivariate=True, n_startup_trials=min(20, max(trials // 5, 1)),
        constant_liar=True)
    tpe = optuna.create_study(direction="minimize", sampler=sampler)
    tpe.enqueue_trial(start)
    pool = LocalEngine(workers) if workers > 0 else None
    search = _Search(problem, pool, batch, progress)
    try:
        with warnings.catch_warnings():
            # x0 and sigma0 are deprecated in optuna 5 but still the documented way to give
            # CMA-ES its start; multivariate TPE is "experimental"
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            hold = {n: x for n, x in (hold or {}).items() if n not in unknowns}
            search.run(tpe, unknowns, hold, trials - n_refine, penalise=False)
            floats = [n for n in unknowns if not BY_NAME[n].choices]
            if n_refine and floats and search.best is not None:
                here = search.best.values
                cma = optuna.create_study(direction="minimize",
                                          sampler=optuna.samplers.CmaEsSampler(
                                              x0={n: here[n] for n in floats}, sigma0=0.1,
                                              seed=seed))
                fixed = hold | {n: here[n] for n in unknowns if n not in floats}
                search.run(cma, floats, fixed, n_refine, penalise=True)
        best, extra = search.best or search.first, 0
        if rounds and best is not None:
            best, extra = polish(problem, best, unknowns, rounds, pool)
            if progress is not None:
                progress(search.done + extra, best)
    finally:
        if pool is not None:
            pool.close()
    assert search.first is not None and best is not None
    return FitResult(best, search.first, search.done + extra, seed, tuple(unknowns),
                     problem.fit_scenarios)


# ---------------------------------------------------------------------------------------------
# Which unknowns the tables determine: a profile of the objective per unknown
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Profile:
    """The objective along one unknown's range with the others held at the fit."""

    name: str
    points: tuple[float | str, ...]
    objective: tuple[float, ...]
    best: float
    """The objective at the fit."""

    @property
    def floor(self) -> float:
        """The lowest objective along the line (the fit's, if the fit is a minimum)."""
        return min(self.best, *self.objective)

    @property
    def spread(self) -> float:
        """How much this unknown alone can cost: max over the range minus the floor."""
        return max(self.objective) - self.floor

    @property
    def width(self) -> float:
        """Fraction of the grid whose objective stays within 10 % (or 0.1) of the floor: near
        1, the tables do not determine this unknown; small, they pin it down."""
        tol = max(0.1 * self.floor, 0.1)
        return sum(o <= self.floor + tol for o in self.objective) / len(self.objective)

    @property
    def verdict(self) -> str:
        if isinstance(self.points[0], str):  # a choice: does the other one cost?
            return "determined" if self.width < 1.0 else "not determined"
        if self.width >= 0.8:
            return "not determined"
        return "determined" if self.width <= 0.4 else "weakly determined"


def grid(u: Unknown, n: int) -> tuple[float | str, ...]:
    if u.choices:
        return u.choices
    if u.log:
        return tuple(u.lo * (u.hi / u.lo) ** (i / (n - 1)) for i in range(n))
    return tuple(u.lo + (u.hi - u.lo) * i / (n - 1) for i in range(n))


def profiles(problem: Problem, values: Values, names: Sequence[str], n: int = 7,
             workers: int = 2) -> list[Profile]:
    """One :class:`Profile` per named unknown on an ``n``-point grid (the objective only: the
    claims are not checked along a profile)."""
    plain = Problem(problem.fit_scenarios, problem.targets, check_claims=False)
    sets = [(name, x) for name in names for x in grid(BY_NAME[name], n)]
    pool = LocalEngine(workers) if workers > 0 else None
    try:
        outs = evaluate_values(plain, [values | {name: x} for name, x in sets] + [values], pool)
    finally:
        if pool is not None:
            pool.close()
    best = outs[-1].objective
    return [Profile(name, grid(BY_NAME[name], n),
                    tuple(o.objective for (nm, _), o in zip(sets, outs, strict=False)
                          if nm == name), best) for name in names]


# ---------------------------------------------------------------------------------------------
# Presets and text
# ---------------------------------------------------------------------------------------------


def fit_label(scenarios: Sequence[str]) -> str:
    return "+".join(scenarios)


def write_presets(result: FitResult, out_dir: Path, problem: Problem) -> list[Path]:
    """The fitted values as one preset per scenario in ``out_dir``, ``meta.calibration``
    recording the fit, its objective and its date."""
    stamp = datetime.now(UTC).replace(microsecond=0).isoformat()
    tables = "Table 2" if result.fit_scenarios == ("spiral",) else "Tables 2 and 3"
    paths = []
    for s in SCENARIOS:
        cfg = calibrated(problem.base(s), result.best.values)
        cfg = cfgmod.with_values(cfg, {
            "description": f"{cfg.description} Unknowns calibrated to the paper's {tables} "
                           f"(python -m uuv_dash calibrate).",
            "meta.preset": s,
            "meta.calibration.fit": fit_label(result.fit_scenarios),
            "meta.calibration.objective": OBJECTIVE,
            "meta.calibration.value": round(result.best.objective, 9),
            "meta.calibration.trials": result.trials,
            "meta.calibration.seed": result.seed,
            "meta.calibration.date": stamp,
            "meta.calibration.unknowns": list(result.unknowns)})
        # (the unknowns held, not fitted, are stored at their held values all the same)
        path = out_dir / f"{s}.json"
        write_atomic(path, cfgmod.dumps(cfg))
        paths.append(path)
    return paths


def values_of(cfg: cfgmod.RunConfig) -> Values:
    """The unknowns a calibrated preset holds, read back from its fields, so that a stored
    fit can be profiled or compared without refitting."""
    bs = cfgmod.for_controller(cfg, "backstepping")
    v: Values = {n: getattr(cfg.vehicle, path.split(".")[1])[i] for n, (path, i) in
                 _VECTOR.items()}
    mass = _masses(cfg, v)
    v |= {n: getattr(cfg.thrusters, n) for n in ("alpha_deg", "lx", "ly")}
    v |= {"bs_k": cfg.backstepping.k[0], "bs_lam": bs.smc.lam[0],
          "bs_k_ratio": bs.smc.k[0] / mass[0], "bs_kz_ratio": bs.smc.k[2] / mass[2],
          "bs_kr_ratio": bs.smc.k[3] / mass[3],
          "bs_gamma_ratio": bs.smc.gamma[0] / bs.smc.k[0] if bs.smc.k[0] else 0.0,
          "bs_hold": bs.smc.command_hold, "mpc_hold": cfg.smc.command_hold}
    return v


def residual_text(fits: Sequence[tuple[str, Outcome]], scenarios: Sequence[str]) -> str:
    """Per entry: the paper's value, each fit's value and its residual r (|r| <= 1: goal)."""
    head = f"  {'entry':<26}{'paper':>8}" + "".join(f"{lbl:>12}{'r':>7}" for lbl, _ in fits)
    lines = [head]
    for s in scenarios:
        for m in METHODS:
            for i in range(5):
                row = f"  {f'{s} {m} T{i + 1}':<26}{PAPER_TABLES[s][m][i]:>8.3f}"
                for _, o in fits:
                    x = residuals(o.tables, PAPER_TABLES, (s,))[METHODS.index(m) * 5 + i]
                    row += f"{x.ours:>12.3f}{x.r:>+6.1f}{' ' if x.sign_ok else '!'}"
                lines.append(row)
    lines.append("  (r: MPC-SMC (ours - paper) / 0.1, backstepping ln(ours / paper) / ln 1.5;"
                 " |r| <= 1 is the goal; ! marks a wrong sign)")
    return "\n".join(lines)


def goal_summary(o: Outcome, scenarios: Sequence[str]) -> str:
    """How many entries of ``scenarios``' tables reach each goal of the calibration."""
    res = residuals(o.tables, PAPER_TABLES, scenarios)
    mpc = [x for x in res if x.method == "mpc-smc"]
    bs = [x for x in res if x.method == "backstepping"]
    within2 = sum(x.sign_ok and abs(x.r) * math.log(BS_FACTOR) <= math.log(2.0) for x in bs)
    return (f"{sum(x.sign_ok for x in res)}/{len(res)} signs right; MPC-SMC within 0.1: "
            f"{sum(x.within_goal for x in mpc)}/{len(mpc)}; backstepping within x1.5: "
            f"{sum(x.within_goal for x in bs)}/{len(bs)}, within x2: {within2}/{len(bs)}")


# ---------------------------------------------------------------------------------------------
# Command line: python -m uuv_dash calibrate
# ---------------------------------------------------------------------------------------------


def add_parser(sub: Any) -> None:
    """Register the ``calibrate`` subcommand on the CLI's subparsers."""
    p = sub.add_parser("calibrate", help="fit the paper's unknowns to its Tables 2 and 3")
    p.add_argument("--fit", choices=("spiral", "both"), default="both",
                   help="spiral: Table 2 only (Table 3 is then a prediction); both: Tables 2 "
                        "and 3")
    p.add_argument("--trials", type=int, default=1200, help="Optuna trials in all")
    p.add_argument("--refine", type=float, default=0.25,
                   help="fraction of the trials for the CMA-ES refinement")
    p.add_argument("--rounds", type=int, default=2,
                   help="rounds of coordinate search on the grid after the samplers")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="worker processes (0: none)")
    p.add_argument("--unknowns", help="comma-separated names (default: all of them)")
    p.add_argument("--start", metavar="PRESET",
                   help="start from a calibrated preset's values (default: the assumptions)")
    p.add_argument("--out", help="folder for the calibrated presets (default: "
                                 "presets/calibrated, or presets/calibrated/spiral-fit)")
    p.add_argument("--profile", action="store_true",
                   help="also profile the objective along every fitted unknown")
    p.add_argument("--list", action="store_true", help="list the unknowns and exit")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.list:
        for u in UNKNOWNS:
            rng = "/".join(u.choices) if u.choices else f"{u.lo:g} .. {u.hi:g}"
            print(f"  {u.name:<15}{rng:<16} assumed {u.assumed!s:<7} {u.reason}")
        return 0
    names = [n.strip() for n in args.unknowns.split(",")] if args.unknowns else list(BY_NAME)
    bad = [n for n in names if n not in BY_NAME]
    if bad or args.trials < 1 or args.workers < 0 or not 0.0 <= args.refine < 1.0:
        why = (f"unknown unknowns {', '.join(bad)} (see --list)" if bad
               else "--trials must be >= 1, --workers >= 0 and --refine in [0, 1)")
        print(f"error: {why}", file=sys.stderr)
        return 2
    try:
        start = values_of(cfgmod.load(args.start)) if args.start else {}
    except cfgmod.ConfigError as err:
        print(f"error: {args.start}: {err}", file=sys.stderr)
        return 2
    scenarios = ("spiral",) if args.fit == "spiral" else SCENARIOS
    out = Path(args.out) if args.out else (CALIBRATED_DIR / "spiral-fit" if args.fit == "spiral"
                                           else CALIBRATED_DIR)
    problem = Problem(scenarios)

    def progress(i: int, best: Outcome) -> None:
        if i % 100 == 0 or i >= args.trials:
            print(f"  trial {i}: best objective {best.objective:.4f}", flush=True)

    print(f"fitting {len(names)} unknowns to {fit_label(scenarios)} in {args.trials} trials")
    # unknowns left out of --unknowns are held at the start's values
    result = fit(problem, names, args.trials, args.seed, workers=args.workers,
                 refine=args.refine, rounds=args.rounds, progress=progress,
                 start={n: x for n, x in start.items() if n in names}, hold=start)
    # both tables for the assumed and the fitted values: the unfitted one is a prediction
    assumed, best = evaluate_values(Problem(SCENARIOS), [{}, result.best.values], None)
    print(residual_text([("assumed", assumed), ("calibrated", best)], SCENARIOS))
    for s_set in dict.fromkeys((tuple(scenarios), SCENARIOS)):
        print(f"  {fit_label(s_set)}: {goal_summary(best, s_set)}")
    failed = [t for t, ok in zip(best.claim_texts, best.claims_passed, strict=True) if not ok]
    print(f"claims: {len(best.claims_passed) - len(failed)}/{len(best.claims_passed)} hold"
          + "".join(f"\n  FAIL {t}" for t in failed))
    if args.profile:
        print("profile (objective along each unknown, the others at the fit):")
        for pr in profiles(problem, result.best.values, names, workers=args.workers):
            print(f"  {pr.name:<15} {pr.verdict:<18} width {pr.width:.2f}  "
                  f"max rise {pr.spread:.3f}")
    if failed:
        print("error: no set found on which every claim holds; presets not written",
              file=sys.stderr)
        return 1
    for path in write_presets(result, out, problem):
        print(f"wrote {path}")
    return 0
