"""What a calibration minimises: our tables against the paper's (:func:`residuals`,
:func:`distance`), under the constraint that every claim of ``reproduce`` still holds
(:class:`Problem`, :class:`Outcome`). One evaluation is a handful of closed-loop runs, each
``batch.evaluate(config_json, controller)`` on an engine's workers (:func:`evaluate_all`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.paper.reproduce import PAPER_TABLES, SCENARIOS, TABLE_METRIC, Claim, Run, claims
from uuv_dash.paper.unknowns import Values, apply
from uuv_dash.presets import load_preset
from uuv_dash.studies.batch import Engine, Job, evaluate

Tables = dict[str, dict[str, tuple[float, ...]]]
"""scenario -> method -> (T1..T5), the form of ``reproduce.PAPER_TABLES``."""

METHODS = ("backstepping", "mpc-smc")
MPC_TOL = 0.1
"""The goal for MPC-SMC entries: within 0.1 of the paper's (normalised thrust)."""
BS_FACTOR = 1.5
"""The goal for backstepping entries: within a factor of 1.5 of the paper's."""
SIGN_PENALTY = 4.0
"""Cost of a wrong sign, in squared goal units: as much as missing the goal twice over."""
OBJECTIVE = (f"mean over the fitted entries of r^2 + {SIGN_PENALTY:g} [wrong sign], "
             f"r = (ours - paper) / {MPC_TOL:g} for MPC-SMC, "
             f"r = ln(|ours| / |paper|) / ln {BS_FACTOR:g} for backstepping")



# ---------------------------------------------------------------------------------------------
# Evaluation: one closed-loop run per (config, controller), on a pool of processes
# ---------------------------------------------------------------------------------------------


def evaluate_all(jobs: Sequence[tuple[str, str]], engine: Engine | None
                 ) -> list[dict[str, Any] | None]:
    """The metrics of every (config_json, controller) job, in order (None for a run that
    failed or diverged: it has no table and fails the claims): ``batch.evaluate`` on
    ``engine``'s workers, or here if there is none."""
    if engine is None or not jobs:
        results = [evaluate(c, k) for c, k in jobs]
    else:
        results = [{}] * len(jobs)
        for i, r in engine.imap([Job(c, k) for c, k in jobs]):
            results[i] = r
    return [_plain_floats(r["metrics"]) if r["status"] == "ok" else None for r in results]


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
