"""One-command reproduction of the paper: Tables 2 and 3, the qualitative claims, a report.

``python -m uuv_dash reproduce --out DIR`` runs the spiral and the polyline with MPC-SMC,
backstepping and PID, prints the paper's tables beside ours and one PASS/FAIL line per claim
with the number behind it, and writes ``report.html`` (figures), ``metrics.json`` and one CSV per
run. The paper's vehicle parameters are not published, so the numbers cannot match exactly; the
claims must hold (docs/paper.md, "Reproduction").
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.paper.runs import Claim, Run
from uuv_dash.presets import load_preset
from uuv_dash.records import records_csv
from uuv_dash.registry import CONTROLLERS
from uuv_dash.sim import Simulation

__all__ = ["PAPER_CONTROLLERS", "PAPER_TABLES", "SCENARIOS", "Claim", "Run", "claims",
           "reproduce", "run_all", "table_text"]
SCENARIOS = ("spiral", "polyline")
PAPER_CONTROLLERS = ("mpc-smc", "backstepping", "pid")
"""The paper's comparison (a statement about the paper; any registered controller can run)."""

# The paper's Table 2 (spiral, first 5 s) and Table 3 (polyline): signed normalised thrust at
# the peak |f_i| of T1..T5 (Table 3's lost decimal points restored: "1 774" = 1.774).
PAPER_TABLES: dict[str, dict[str, tuple[float, ...]]] = {
    "spiral": {"backstepping": (-3.921, 0.599, -2.367, -0.954, 0.069),
               "mpc-smc": (-0.809, -0.267, -0.970, 0.202, 0.041)},
    "polyline": {"backstepping": (-1.774, 1.868, 1.868, 1.774, 0.715),
                 "mpc-smc": (0.647, 0.885, 0.371, 0.968, 0.664)},
}
TABLE_METRIC = {"spiral": "peak_thrust_norm_first_5s", "polyline": "peak_thrust_norm"}
CONVERGED_M = 0.05


def run_all(duration: float | None = None, controllers: Sequence[str] = PAPER_CONTROLLERS,
            scenarios: Sequence[str] = SCENARIOS, folder: Path | None = None,
            files: Mapping[str, str] | None = None) -> list[Run]:
    """Every scenario (a preset name or path; with ``folder``, the name's file in that folder,
    e.g. the calibrated presets; with ``files``, the preset it maps the scenario to, e.g. the
    BlueROV2 Heavy's) under every controller (any registered one), from the presets' own
    configs with a calibration's per-controller overrides applied."""
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ValueError(f"unknown controller {unknown[0]!r} (known: {', '.join(CONTROLLERS)})")
    runs = []
    for scenario in scenarios:
        if files is not None:
            cfg = load_preset(files[scenario])
        else:
            cfg = load_preset(scenario if folder is None else str(folder / f"{scenario}.json"))
        if duration is not None:
            cfg = cfgmod.with_values(cfg, {"sim.duration": duration})
        for controller in controllers:
            run_cfg = cfgmod.for_controller(cfg, controller)
            records = Simulation(run_cfg).run()
            runs.append(Run(scenario, controller, run_cfg, records, metrics(records, run_cfg)))
    return runs


def find(runs: list[Run], scenario: str, controller: str) -> Run:
    return next(r for r in runs if r.scenario == scenario and r.controller == controller)


def claims(runs: list[Run]) -> list[Claim]:
    """The paper's qualitative claims (paper-notes §6), each with its measured evidence."""

    def m(s: str, c: str) -> dict[str, Any]:
        return find(runs, s, c).metrics

    out = []
    pid = m("spiral", "pid")["final_position_error_m"]
    out.append(Claim("PID still has tracking error on the spiral at the end (> 0.05 m)",
                     pid > CONVERGED_M, f"final error {pid:.3f} m", pid / CONVERGED_M - 1))
    for s in SCENARIOS:
        for c in ("backstepping", "mpc-smc"):
            e = m(s, c)["rms_position_error_after_5s_m"]
            out.append(Claim(f"{c} converges on the {s} (RMS error after 5 s < {CONVERGED_M} m)",
                             e < CONVERGED_M, f"{e:.4f} m", 1 - e / CONVERGED_M))
    lim = find(runs, "spiral", "backstepping").cfg.limits
    u = m("spiral", "backstepping")["max_abs_nu_cmd"][0]
    out.append(Claim("backstepping's surge command on the spiral exceeds the vehicle's limit",
                     u > lim.nu_max[0], f"max |u_c| {u:.2f} m/s vs {lim.nu_max[0]:g} m/s",
                     u / lim.nu_max[0] - 1))
    r = m("polyline", "backstepping")["max_abs_nu_cmd"][3]
    out.append(Claim("backstepping's yaw-rate command jumps past the limit at the polyline's "
                     "heading steps", r > lim.nu_max[3], f"max |r_c| {r:.2f} rad/s",
                     r / lim.nu_max[3] - 1))
    for s in SCENARIOS:
        v = m(s, "mpc-smc")["cmd_limit_violations"]
        out.append(Claim(f"every MPC-SMC velocity and increment stays inside Table 1 ({s})",
                         v == 0, f"{v} samples outside", 0.5 - v))
        peak = max(abs(x) for x in m(s, "mpc-smc")["peak_thrust_norm"])
        out.append(Claim(f"every MPC-SMC normalised thrust stays below 1 ({s})", peak < 1.0,
                         f"max |T| {peak:.3f}", 1 - peak))
        peaks = m(s, "backstepping")[TABLE_METRIC[s]]
        over = sum(abs(x) > 1.0 for x in peaks)
        out.append(Claim(f"several backstepping thrusts exceed 1 ({s})", over >= 2,
                         f"{over} of {len(peaks)} thrusters above 1", over - 1.5))
    return out


def table_text(runs: list[Run], scenario: str, calibrated: list[Run] | None = None) -> str:
    """Table 2 (spiral) or 3 (polyline): the paper's values beside ours, and with
    ``calibrated`` runs also theirs and their difference to the paper's."""
    number = 2 if scenario == "spiral" else 3
    span = " (first 5 s)" if scenario == "spiral" else ""
    width = 34 if calibrated else 22
    mine = find(runs, scenario, "mpc-smc").cfg
    n = len(mine.units)
    lines = [f"Table {number}: peak normalised thrust, {scenario}{span}"
             + (f" ({mine.name}: {n} thrusters; the paper's values are the FALCON's five)"
                if n != len(PAPER_TABLES[scenario]["mpc-smc"]) else ""),
             f"  {'method':<{width}}" + "".join(f"{u.name:>9}" for u in mine.units)]

    def row(label: str, values: tuple[float, ...] | list[float], fmt: str = ">9.3f") -> None:
        lines.append(f"  {label:<{width}}" + "".join(f"{v:{fmt}}" for v in values))

    for c in ("backstepping", "mpc-smc"):
        paper = PAPER_TABLES[scenario][c]
        ours = find(runs, scenario, c).metrics[TABLE_METRIC[scenario]]
        if len(ours) != len(paper):  # another vehicle: nothing of the paper's to set beside
            row(f"{c} (ours)", ours)
            continue
        row(f"{c} (paper)", paper)
        if calibrated is None:
            row(f"{c} (ours)", ours)
            continue
        fitted = find(calibrated, scenario, c).metrics[TABLE_METRIC[scenario]]
        row(f"{c} (assumed)", ours)
        row(f"{c} (calibrated)", fitted)
        row(f"{c} (calibrated - paper)", [f - p for f, p in zip(fitted, paper, strict=True)],
            ">+9.3f")
    return "\n".join(lines)


def reproduce(out_dir: str, quick: bool = False, calibrated: str | None = None,
              presets: Sequence[str] | None = None) -> int:
    """Run everything, print the tables and claims, write the report; 0 if every claim holds.

    With ``presets`` (two preset names or files, the spiral's and the polyline's), those run
    in place of the paper's presets: the reproduction of another vehicle (its tables have one
    column per thruster, without the paper's values, which are the FALCON's).

    With ``calibrated`` (a folder of calibrated presets, e.g. ``presets/calibrated``) the same
    runs from those presets too: the tables show paper / assumed / calibrated, the claims are
    checked for both sets, and the report holds both. The exit code then needs both sets'
    claims to hold."""
    # Here, not at the top: the report is the one module besides the dashboard that imports
    # plotly, and the core (this module included) must load without it.
    from uuv_dash.paper.report import build_report

    duration = 8.0 if quick else None
    fitted: list[Run] = []
    files = None
    if presets is not None:
        if len(presets) != len(SCENARIOS) or calibrated is not None:
            print("error: --presets: expected SPIRAL,POLYLINE (two presets), without "
                  "--calibrated", file=sys.stderr)
            return 2
        files = dict(zip(SCENARIOS, presets, strict=True))
        try:  # first, so that a bad name fails before the long runs
            for name in presets:
                load_preset(name)
        except cfgmod.ConfigError as err:
            print(f"error: --presets: {err}", file=sys.stderr)
            return 2
    if calibrated is not None:  # first, so that a bad folder fails before the long runs
        try:
            fitted = run_all(duration=duration, folder=Path(calibrated))
        except cfgmod.ConfigError as err:
            print(f"error: calibrated presets in {calibrated}: {err}", file=sys.stderr)
            return 2
    runs = run_all(duration=duration, files=files)
    checked = claims(runs)
    checked_fit = claims(fitted) if fitted else []
    out = Path(out_dir)
    tables = {s: table_text(runs, s, fitted or None) for s in SCENARIOS}
    for s in SCENARIOS:
        print(tables[s], end="\n\n")
    for label, group in (("", checked), (" (calibrated presets)", checked_fit)):
        if not group:
            continue
        print(f"Claims of the paper{label}:")
        for c in group:
            print(f"  {'PASS' if c.passed else 'FAIL'}  {c.text}: {c.measured}")
    doc = {
        "metrics": {f"{r.scenario}/{r.controller}": r.metrics for r in runs},
        "paper_tables": PAPER_TABLES,
        "claims": [{"text": c.text, "passed": c.passed, "measured": c.measured}
                   for c in checked],
        "configs": {s: cfgmod.to_dict(find(runs, s, "mpc-smc").cfg) for s in SCENARIOS},
    }
    if files is not None:
        doc["presets"] = files
    if fitted:
        doc["calibrated"] = {
            "metrics": {f"{r.scenario}/{r.controller}": r.metrics for r in fitted},
            "claims": [{"text": c.text, "passed": c.passed, "measured": c.measured}
                       for c in checked_fit],
            "configs": {f"{r.scenario}/{r.controller}": cfgmod.to_dict(r.cfg) for r in fitted},
        }
    write_atomic(out / "metrics.json", json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n")
    for r in runs:
        write_atomic(out / f"{r.scenario}-{r.controller}.csv", records_csv(r.records))
    for r in fitted:
        write_atomic(out / f"{r.scenario}-{r.controller}-calibrated.csv", records_csv(r.records))
    # The calibrated runs enter the report as scenarios of their own ("spiral-calibrated").
    shown = runs + [replace(r, scenario=f"{r.scenario}{CALIBRATED}") for r in fitted]
    claim_list = checked + [replace(c, text=f"[calibrated] {c.text}") for c in checked_fit]
    tables |= {f"{s}{CALIBRATED}": tables[s] for s in SCENARIOS if fitted}
    write_atomic(out / "report.html", build_report(shown, claim_list, tables))
    print(f"\nwrote {out / 'report.html'}, metrics.json and {len(shown)} CSV files")
    return 0 if all(c.passed for c in checked + checked_fit) else 1


CALIBRATED = "-calibrated"
"""Suffix of the calibrated runs' scenario names in the report."""
