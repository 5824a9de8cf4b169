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
import contextlib
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.paper.objective import (
    BS_FACTOR,
    METHODS,
    OBJECTIVE,
    Outcome,
    Problem,
    evaluate_values,
    residuals,
)
from uuv_dash.paper.reproduce import PAPER_TABLES, SCENARIOS
from uuv_dash.paper.unknowns import (
    BY_NAME,
    UNKNOWNS,
    Values,
    assumed_values,
    calibrated,
    grid,
    values_of,
)
from uuv_dash.studies.batch import Engine, LocalEngine
from uuv_dash.studies.command import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    BadInputError,
    add_engine_options,
    bad_input,
    check_engine_options,
    engine_from_args,
)
from uuv_dash.vehicles import falcon_units

if TYPE_CHECKING:
    import optuna

OUT_BOTH = Path("calibrated")
"""Where ``calibrate`` writes by default (relative to the working directory; the shipped ones
are ``presets.CALIBRATED_DIR``)."""
OUT_SPIRAL = OUT_BOTH / "spiral-fit"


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
        progress: Callable[[int, Outcome], None] | None = None,
        engine: Engine | None = None) -> FitResult:
    """Minimise :func:`distance` over ``unknowns`` (names in :data:`UNKNOWNS`) in ``trials``
    trials, the first at ``start`` (default: today's assumptions), subject to every claim
    holding if ``problem.check_claims``.

    Two phases: TPE (multivariate, constrained) over the whole box for a fraction
    1 - ``refine`` of the trials, then CMA-ES on the continuous unknowns from TPE's best,
    with the choices held (TPE finds the basin; CMA-ES, which adapts a covariance, walks
    down the narrow valleys of correlated unknowns that TPE samples poorly); then up to
    ``rounds`` rounds of :func:`polish`. Trials are asked ``batch`` at a time and their runs
    spread over ``engine``'s workers if one is given, else over ``workers`` local processes
    (0: here). Unknowns not fitted are held at ``hold``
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
    pool = engine if engine is not None else LocalEngine(workers) if workers > 0 else None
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
        if pool is not None and pool is not engine:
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


def profiles(problem: Problem, values: Values, names: Sequence[str], n: int = 7,
             workers: int = 2, engine: Engine | None = None) -> list[Profile]:
    """One :class:`Profile` per named unknown on an ``n``-point grid (the objective only: the
    claims are not checked along a profile)."""
    plain = Problem(problem.fit_scenarios, problem.targets, check_claims=False)
    sets = [(name, x) for name in names for x in grid(BY_NAME[name], n)]
    pool = engine if engine is not None else LocalEngine(workers) if workers > 0 else None
    try:
        outs = evaluate_values(plain, [values | {name: x} for name, x in sets] + [values], pool)
    finally:
        if pool is not None and pool is not engine:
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
    add_engine_options(p, workers=2, workers_help="worker processes (default 2; 0: run every "
                                                  "simulation in this process)")
    p.add_argument("--unknowns", help="comma-separated names (default: all of them)")
    p.add_argument("--start", metavar="PRESET",
                   help="start from a calibrated preset's values (default: the assumptions)")
    p.add_argument("--out", help=f"folder for the calibrated presets (default: {OUT_BOTH} in "
                                 f"the working directory, or {OUT_SPIRAL} with --fit spiral)")
    p.add_argument("--profile", action="store_true",
                   help="also profile the objective along every fitted unknown")
    p.add_argument("--list", action="store_true", help="list the unknowns and exit")
    p.set_defaults(func=main)


def check_args(args: argparse.Namespace) -> tuple[list[str], Values]:
    """The unknowns to fit and the start's values; BadInputError naming the option."""
    names = [n.strip() for n in args.unknowns.split(",")] if args.unknowns else list(BY_NAME)
    bad = [n for n in names if n not in BY_NAME]
    if bad:
        raise BadInputError(f"--unknowns: unknown unknowns {', '.join(bad)} (see --list)")
    if args.trials < 1:
        raise BadInputError(f"--trials: must be >= 1, got {args.trials}")
    if not 0.0 <= args.refine < 1.0:
        raise BadInputError(f"--refine: must be in [0, 1), got {args.refine:g}")
    check_engine_options(args, minimum=0)
    if args.workers == 0 and (args.engine != "local" or args.scheduler):
        raise BadInputError("--workers: 0 (run here) needs the local engine")
    try:
        start_cfg = cfgmod.load(args.start) if args.start else None
    except cfgmod.ConfigError as err:
        raise BadInputError(f"{args.start}: {err}") from None
    if start_cfg is not None:
        check_paper_vehicle(start_cfg, args.start)
    return names, values_of(start_cfg) if start_cfg is not None else {}


def check_paper_vehicle(cfg: cfgmod.RunConfig, where: str) -> None:
    """Refuse (BadInputError naming ``thrusters.units``) a config that is not the paper's
    vehicle: the unknowns are the FALCON's (its 4-DOF derivatives and the ``alpha_deg``, ``lx``,
    ``ly`` that generate its five thrusters), fitted to the paper's five-thruster tables, so
    another layout's values cannot be read as a start. Any vehicle runs under ``tune``."""
    t = cfg.thrusters
    if cfg.units != falcon_units(t.alpha_deg, t.lx, t.ly, t.f_max):
        raise BadInputError(
            f"{where}: thrusters.units: calibration fits the paper's FALCON (five thrusters "
            f"from alpha_deg, lx, ly) to its Tables 2 and 3; this config has another layout "
            f"({len(cfg.units)} thrusters{', ' + cfg.vehicle.name if cfg.vehicle.name else ''})"
            f"; use tune for other vehicles")


def main(args: argparse.Namespace) -> int:
    if args.list:
        for u in UNKNOWNS:
            rng = "/".join(u.choices) if u.choices else f"{u.lo:g} .. {u.hi:g}"
            print(f"  {u.name:<15}{rng:<16} assumed {u.assumed!s:<7} {u.reason}")
        return 0
    try:
        names, start = check_args(args)
    except BadInputError as err:
        return bad_input(err)
    scenarios = ("spiral",) if args.fit == "spiral" else SCENARIOS
    out = Path(args.out or (OUT_SPIRAL if args.fit == "spiral" else OUT_BOTH))
    problem = Problem(scenarios)

    def progress(i: int, best: Outcome) -> None:
        if i % 100 == 0 or i >= args.trials:
            print(f"  trial {i}: best objective {best.objective:.4f}", flush=True)

    print(f"fitting {len(names)} unknowns to {fit_label(scenarios)} in {args.trials} trials")
    with (engine_from_args(args) if args.workers else contextlib.nullcontext()) as engine:
        try:
            # unknowns left out of --unknowns are held at the start's values
            result = fit(problem, names, args.trials, args.seed, engine=engine,
                         refine=args.refine, rounds=args.rounds, progress=progress,
                         start={n: x for n, x in start.items() if n in names}, hold=start)
            # both tables for the assumed and the fitted values: the unfitted one is a
            # prediction
            assumed, best = evaluate_values(Problem(SCENARIOS), [{}, result.best.values],
                                            engine)
            print(residual_text([("assumed", assumed), ("calibrated", best)], SCENARIOS))
            for s_set in dict.fromkeys((tuple(scenarios), SCENARIOS)):
                print(f"  {fit_label(s_set)}: {goal_summary(best, s_set)}")
            failed = [t for t, ok in zip(best.claim_texts, best.claims_passed, strict=True)
                      if not ok]
            print(f"claims: {len(best.claims_passed) - len(failed)}/{len(best.claims_passed)} "
                  "hold" + "".join(f"\n  FAIL {t}" for t in failed))
            if args.profile:
                print("profile (objective along each unknown, the others at the fit):")
                for pr in profiles(problem, result.best.values, names, engine=engine):
                    print(f"  {pr.name:<15} {pr.verdict:<18} width {pr.width:.2f}  "
                          f"max rise {pr.spread:.3f}")
        except KeyboardInterrupt:
            print("calibrate: interrupted; presets not written", file=sys.stderr)
            return EXIT_INTERRUPTED
    if failed:
        print("error: no set found on which every claim holds; presets not written",
              file=sys.stderr)
        return EXIT_FAILED
    for path in write_presets(result, out, problem):
        print(f"wrote {path}")
    return 0
