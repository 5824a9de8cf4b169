"""Robustness of one config: its success rate over perturbed plants, and which gains matter.

``python -m uuv_dash robust CONFIG --sample FIELD=LO:HI ... --samples N --out DIR`` runs N
perturbed copies of CONFIG (``studies.scenarios``: mass and damping mismatch, a current of some
speed and direction, a thruster fault, noise, any config field) on the batch engine and counts
a run a success when it meets every criterion (:class:`Criteria`): no divergence, no error,
no solver failure, no command-limit violation, peak |normalised thrust| at most 1, RMS position
error after 5 s at most a threshold. The success rate is reported with its 95 % Wilson score
interval (:func:`wilson`), the worst runs are saved as configs that re-run to the same metrics,
and ``report.html`` shows the rate, the failures' causes and each drawn field against the error.

``--sensitivity`` adds a one-at-a-time table: each tuned scalar (default: the MPC weights and
the SMC gains) moved by ``--step`` (a fraction of its value), both ways, and the change of the
objectives (:func:`sensitivity`).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.studies.batch import Engine, Job, ctrl_c
from uuv_dash.studies.command import (
    EXIT_INTERRUPTED,
    BadInputError,
    Progress,
    add_engine_options,
    bad_input,
    check_engine_options,
    engine_from_args,
    load_base,
)
from uuv_dash.studies.scenarios import Scenario, draw, parse_sample
from uuv_dash.studies.space import GROUPS, search_ranges
from uuv_dash.studies.sweep import flatten, parse_vary

Z95 = 1.959963984540054
"""The standard normal's 97.5 % quantile: a two-sided 95 % interval."""
OBJECTIVES = ("rms_position_error_after_5s_m", "peak_thrust_norm_abs")
"""What a sensitivity table reports: the RMS error after 5 s and the largest |thrust|."""
SENSITIVITY_GROUPS = ("MPC weights", "SMC gains")


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion ``successes / n``: ``(lo, hi)``.

    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n
    successes, which is where a robustness check usually is.
    """
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At 0 or n successes one end is exactly 0 or 1; the formula gets there only to rounding.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


@dataclass(frozen=True)
class Criteria:
    """What a successful run meets (``--criteria NAME=VALUE`` sets one)."""

    rms_after_5s_m: float = 0.1
    """RMS position error after the first 5 s (m)."""
    peak_thrust_norm: float = 1.0
    """Largest |normalised thrust| demanded of any thruster (above 1: saturated)."""
    solver_failures: int = 0
    """Control periods where the QP failed and the fallback command was used."""
    cmd_limit_violations: int = 0
    """Samples where the velocity command or its increment left the limits."""


def parse_criteria(items: Iterable[str]) -> Criteria:
    """``NAME=VALUE`` items over the defaults (BadInputError names an unknown or bad one)."""
    known = {f.name: f for f in fields(Criteria)}
    values: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        name = name.strip()
        if not sep or name not in known:
            raise BadInputError(f"--criteria {name or item!r}: expected NAME=VALUE with NAME one "
                                f"of {', '.join(known)}")
        try:
            value = float(raw)
        except ValueError:
            raise BadInputError(f"--criteria {name}: not a number: {raw!r}") from None
        if not math.isfinite(value) or value < 0:
            raise BadInputError(f"--criteria {name}: must be finite and >= 0, got {raw}")
        values[name] = int(value) if known[name].type in (int, "int") else value
    return Criteria(**values)


def peak_thrust(metrics: dict[str, Any]) -> float | None:
    """The largest |normalised thrust| of a run's ``peak_thrust_norm`` (None if unknown)."""
    peaks = metrics.get("peak_thrust_norm")
    if not peaks or any(p is None for p in peaks):
        return None
    return max(abs(p) for p in peaks)


def verdict(result: dict[str, Any], c: Criteria) -> list[str]:
    """Why a run (``batch.evaluate``'s result) fails ``c``: empty when it succeeds."""
    if result["status"] == "error":
        return [f"error: {result['error']}"]
    m = result["metrics"]
    why = ["diverged"] if result["status"] == "diverged" else []
    if m.get("solver_failures", 0) > c.solver_failures:
        why.append(f"solver failures {m['solver_failures']} > {c.solver_failures}")
    if (m.get("cmd_limit_violations") or 0) > c.cmd_limit_violations:
        why.append(f"command-limit violations {m['cmd_limit_violations']} > "
                   f"{c.cmd_limit_violations}")
    thrust = peak_thrust(m)
    if thrust is None or thrust > c.peak_thrust_norm:
        why.append("|thrust| not finite" if thrust is None
                   else f"|thrust| {thrust:.3g} > {c.peak_thrust_norm:g}")
    rms = m.get("rms_position_error_after_5s_m")
    if rms is None or rms > c.rms_after_5s_m:
        why.append("RMS error after 5 s not finite" if rms is None
                   else f"RMS error after 5 s {rms:.3g} m > {c.rms_after_5s_m:g} m")
    return why


def cause(reason: str) -> str:
    """A failure reason without its numbers: what the report counts."""
    for prefix in ("error", "diverged", "solver failures", "command-limit violations",
                   "|thrust|", "RMS error after 5 s"):
        if reason.startswith(prefix):
            return prefix
    return reason


def severity(row: dict[str, Any]) -> tuple[float, float]:
    """Sort key of the worst runs: errors and divergences first, then the criteria a run
    breaks, then its RMS error."""
    rms = row.get("rms_position_error_after_5s_m")
    hard = 2.0 if row["status"] != "ok" else float(len(row["reasons"]))
    return (-hard, -(rms if isinstance(rms, float) and math.isfinite(rms) else math.inf))


# --- the check --------------------------------------------------------------------------------


def run_scenarios(scenarios: Sequence[Scenario], engine: Engine, criteria: Criteria,
                  controller: str | None = None) -> Iterator[dict[str, Any]]:
    """One row per scenario as runs finish (any order): its drawn values, status, verdict
    (``success``, ``reasons``) and metrics flattened."""
    jobs = [Job(s.config_json, controller) for s in scenarios]
    for i, result in engine.imap(jobs):
        reasons = verdict(result, criteria)
        row: dict[str, Any] = {"run": i, **scenarios[i].values, "status": result["status"],
                               "success": not reasons, "reasons": reasons,
                               "error": result["error"]}
        flatten("", result["metrics"] or {}, row)
        row["peak_thrust_norm_abs"] = peak_thrust(result["metrics"] or {})
        yield row


def summary(rows: Sequence[dict[str, Any]], criteria: Criteria, worst: int = 3
            ) -> dict[str, Any]:
    """The success rate with its interval, the failures counted by cause, the worst runs."""
    n = len(rows)
    k = sum(r["success"] for r in rows)
    lo, hi = wilson(k, n)
    causes: dict[str, int] = {}
    for r in rows:
        for c in {cause(x) for x in r["reasons"]}:
            causes[c] = causes.get(c, 0) + 1
    ranked = sorted((r for r in rows if not r["success"]), key=severity)[:worst]
    return {"runs": n, "successes": k, "success_rate": k / n, "wilson_95": [lo, hi],
            "criteria": asdict(criteria), "failures_by_cause": causes,
            "worst": [r["run"] for r in ranked]}


# --- one-at-a-time sensitivity ----------------------------------------------------------------


def sensitivity_points(base: cfgmod.RunConfig, params: Sequence[str], step: float
                       ) -> list[tuple[str, float, dict[str, Any]]]:
    """``(scalar, signed step, assignment)`` for every tuned scalar moved by ``+-step`` of its
    value (a zero value is moved by ``step`` of its search range's width)."""
    if not 0.0 < step < 1.0:
        raise BadInputError(f"--step: a fraction in (0, 1), got {step:g}")
    out = []
    for r in search_ranges(params):
        value = float(cfgmod.get_path(base, r.field))
        delta = abs(value) * step if value != 0.0 else (r.hi - r.lo) * step
        for sign in (-1.0, 1.0):
            moved = value + sign * delta
            if r.integer:
                moved = float(round(moved))
            out.append((r.field, sign * step, {r.field: int(moved) if r.integer else moved}))
    return out


def sensitivity(base: cfgmod.RunConfig, params: Sequence[str], step: float, engine: Engine,
                controller: str | None = None) -> list[dict[str, Any]]:
    """Per tuned scalar: each objective at the base, moved down and up, and its elasticity
    ``(J+ - J-) / (2 step J0)`` (the relative change of J per relative change of the gain)."""
    points = sensitivity_points(base, params, step)
    jobs = [Job(cfgmod.dumps(base), controller)]
    for field, _, assign in points:
        try:
            jobs.append(Job(cfgmod.dumps(cfgmod.with_values(base, assign)), controller))
        except cfgmod.ConfigError as err:
            raise BadInputError(f"--sensitivity {field}: {err}") from None
    results: dict[int, dict[str, Any]] = dict(engine.imap(jobs))

    def objective(i: int, name: str) -> float | None:
        m = results[i]["metrics"] or {}
        return peak_thrust(m) if name == "peak_thrust_norm_abs" else m.get(name)

    table = []
    for j in range(0, len(points), 2):
        field = points[j][0]
        row: dict[str, Any] = {"field": field, "value": cfgmod.get_path(base, field),
                               "down": points[j][2][field], "up": points[j + 1][2][field]}
        for name in OBJECTIVES:
            j0, jm, jp = objective(0, name), objective(j + 1, name), objective(j + 2, name)
            row[f"{name}.base"], row[f"{name}.down"], row[f"{name}.up"] = j0, jm, jp
            ok = None not in (j0, jm, jp) and j0 != 0.0
            row[f"{name}.elasticity"] = (jp - jm) / (2 * step * j0) if ok else None  # type: ignore[operator]
        table.append(row)
    return table


# --- outputs ----------------------------------------------------------------------------------


def table_csv(rows: Sequence[dict[str, Any]]) -> str:
    """Rows as CSV: the union of their keys in first-seen order; lists as JSON."""
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow(["" if r.get(c) is None else json.dumps(r[c]) if isinstance(r.get(c), list)
                    else repr(r[c]) if isinstance(r.get(c), float) else r[c] for c in cols])
    return buf.getvalue()


def write_outputs(out: Path, name: str, scenarios: Sequence[Scenario],
                  rows: Sequence[dict[str, Any]], info: dict[str, Any],
                  sens: Sequence[dict[str, Any]] | None, complete: bool) -> None:
    """``summary.json``, ``runs.csv``, ``worst-K.json``, ``sensitivity.csv`` and ``report.html``."""
    out.mkdir(parents=True, exist_ok=True)
    doc = {"config": name, "complete": complete, **info}
    write_atomic(out / "summary.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    write_atomic(out / "runs.csv", table_csv(rows))
    for rank, i in enumerate(info["worst"], start=1):
        write_atomic(out / f"worst-{rank}.json", scenarios[i].config_json)
    if sens is not None:
        write_atomic(out / "sensitivity.csv", table_csv(sens))
    from uuv_dash.studies.report_robust import robust_html

    write_atomic(out / "report.html", robust_html(name, rows, info, sens))


# --- command line -----------------------------------------------------------------------------


def add_parser(sub: Any) -> None:
    """Register ``robust`` on the CLI's subparsers."""
    sp = sub.add_parser("robust", help="success rate of a config over perturbed plants",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                        allow_abbrev=False)
    sp.add_argument("config", help="config JSON file, or a preset name (e.g. spiral)")
    sp.add_argument("--sample", action="append", default=[], metavar="FIELD=LO:HI[:log]",
                    help="draw a field (or current.speed, current.direction, fault.thruster, "
                         "fault.at, fault.efficiency) from a range (repeatable)")
    sp.add_argument("--vary", action="append", default=[], metavar="FIELD=JSON_LIST",
                    help="every scenario at each of these values, e.g. "
                         "--vary 'faults.aware=[true,false]' (repeatable)")
    sp.add_argument("--current", type=float, metavar="SPEED",
                    help="a current of this speed (m/s) in a drawn direction in every scenario")
    sp.add_argument("--samples", type=int, default=100, metavar="N", help="scenarios to draw")
    sp.add_argument("--seed", type=int, default=0, help="seed of the draw")
    sp.add_argument("--criteria", action="append", default=[], metavar="NAME=VALUE",
                    help="success threshold, e.g. rms_after_5s_m=0.1 (repeatable; "
                         f"names: {', '.join(f.name for f in fields(Criteria))})")
    sp.add_argument("--worst", type=int, default=3, metavar="K",
                    help="save the K worst failures as configs (default 3)")
    sp.add_argument("--sensitivity", action="store_true",
                    help="also move each tuned field +-STEP and tabulate the objectives")
    sp.add_argument("--params", nargs="+", metavar="FIELD",
                    help="fields of the sensitivity table (default: the MPC weights, SMC gains)")
    sp.add_argument("--step", type=float, default=0.1, help="sensitivity step, a fraction")
    sp.add_argument("--controller", choices=cfgmod.CONTROLLER_NAMES, help="override the controller")
    sp.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=JSON",
                    help="override one field of the config (repeatable)")
    add_engine_options(sp)
    sp.add_argument("--out", default="robust", help="output folder (default ./robust)")
    sp.set_defaults(func=cmd_robust)


def cmd_robust(args: argparse.Namespace) -> int:
    try:
        check_engine_options(args)
        if args.worst < 0:
            raise BadInputError(f"--worst: must be >= 0, got {args.worst}")
        criteria = parse_criteria(args.criteria)
        name, base = load_base(args.config, args.set, args.controller)
        sample = [r for s in args.sample for r in parse_sample(s)]
        vary = [parse_vary(v) for v in args.vary]
        if not sample and not vary and args.current is None:
            raise BadInputError("nothing to perturb: give --sample FIELD=LO:HI, --vary or "
                                "--current")
        scenarios = draw(base, sample, args.samples, args.seed, vary, args.current)
        params = args.params or [p for g in SENSITIVITY_GROUPS for p in GROUPS[g]]
        if args.sensitivity:
            search_ranges(params)  # refuse a bad --params before any run
    except BadInputError as err:
        return bad_input(err)
    rows: list[dict[str, Any]] = []
    sens = None
    interrupted = False
    with engine_from_args(args) as engine, ctrl_c() as stop:
        try:
            with Progress(len(scenarios), f"robust {name}") as bar:
                for row in run_scenarios(scenarios, engine, criteria, args.controller):
                    rows.append(row)
                    bar.advance()
                    if stop.is_set():  # a Ctrl-C that Python dropped (see batch.ctrl_c)
                        raise KeyboardInterrupt
            if args.sensitivity:
                sens = sensitivity(base, params, args.step, engine, args.controller)
        except BadInputError as err:
            return bad_input(err)
        except KeyboardInterrupt:
            interrupted = True
    if not rows:
        print(f"robust {name}: interrupted before any run finished")
        return EXIT_INTERRUPTED
    rows.sort(key=lambda r: r["run"])
    info = summary(rows, criteria, args.worst)
    write_outputs(Path(args.out), name, scenarios, rows, info, sens, not interrupted)
    lo, hi = info["wilson_95"]
    print(f"robust {name}: {info['successes']}/{info['runs']} succeeded, "
          f"{100 * info['success_rate']:.1f} % (95 % interval {100 * lo:.1f}-{100 * hi:.1f} %)"
          + "".join(f"; {c}: {k}" for c, k in sorted(info["failures_by_cause"].items()))
          + f"; written to {args.out}")
    return EXIT_INTERRUPTED if interrupted else 0
