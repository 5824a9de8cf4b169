"""Headless command line: ``python -m uuv_dash run PRESET.json``, ``reproduce``, ``sweep``,
``tune``.

Exit codes: 0 success, 2 bad input (unreadable file, bad ``--set``, invalid config: one line
naming the field, no traceback), 3 the simulation diverged (non-finite plant state).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.sim import Simulation, StepRecord

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3

CSV_COLUMNS = (
    ["t"] + [f"eta_{n}" for n in ("x", "y", "z", "psi")]
    + [f"eta_d_{n}" for n in ("x", "y", "z", "psi")]
    + [f"nu_{n}" for n in cfgmod.DOF_NAMES] + [f"nu_cmd_{n}" for n in cfgmod.DOF_NAMES]
    + [f"tau_{n}" for n in ("X", "Y", "Z", "N")] + [f"T{i}" for i in range(1, 6)]
    + [f"at_nu_limit_{n}" for n in cfgmod.DOF_NAMES]
    + [f"at_dnu_limit_{n}" for n in cfgmod.DOF_NAMES]
    + ["solve_time_ms", "status"]
)


def records_csv(records: Sequence[StepRecord]) -> str:
    """One row per control sample (columns ``CSV_COLUMNS``)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in records:
        nums = np.concatenate([[r.t], r.eta, r.eta_d, r.nu, r.nu_cmd, r.tau, r.thrust])
        writer.writerow([repr(float(v)) for v in nums] + [int(a) for a in r.limits_active.ravel()]
                        + [repr(r.solve_time_s * 1e3), r.status])
    return buf.getvalue()


def format_metrics(m: dict[str, Any]) -> str:
    """A readable metrics table."""
    lines = []
    for key, value in m.items():
        if isinstance(value, list):
            text = "  ".join(f"{v:+.3f}" for v in value)
        elif isinstance(value, dict):
            text = "  ".join(f"{k} {v:.3f}" for k, v in value.items())
        elif isinstance(value, float):
            text = f"{value:.4f}"
        else:
            text = "n/a" if value is None else str(value)
        lines.append(f"  {key:<30} {text}")
    return "\n".join(lines)


def load_config(path: str, assignments: Sequence[str] = (), controller: str | None = None
                ) -> cfgmod.RunConfig:
    """A config file with ``--set`` assignments and a controller override applied."""
    cfg = cfgmod.load(path)
    values: dict[str, Any] = dict(cfgmod.parse_assignment(a) for a in assignments)
    if controller is not None:
        values["controller"] = controller
    return cfgmod.with_values(cfg, values) if values else cfg


def cmd_run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.preset, args.set or (), args.controller)
    except cfgmod.ConfigError as err:
        print(f"error: {args.preset}: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    sim = Simulation(cfg)
    records = sim.run()
    m = metrics(records, cfg)
    title = cfg.name or args.preset
    print(f"{title}: {cfg.controller}, {m['duration_s']:.1f} s simulated")
    print(format_metrics(m))
    if args.json:
        doc = {"config": cfgmod.to_dict(cfg), "metrics": m}
        write_atomic(args.json, json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n")
    if args.csv:
        write_atomic(args.csv, records_csv(records))
    if sim.diverged:
        print(f"error: the simulation diverged at t = {sim.t:.2f} s (non-finite plant state)",
              file=sys.stderr)
        return EXIT_DIVERGED
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from uuv_dash.reproduce import reproduce

    return reproduce(args.out, quick=args.quick)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m uuv_dash", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate one config and print its metrics")
    run.add_argument("preset", help="config JSON file (e.g. presets/spiral.json)")
    run.add_argument("--controller", choices=cfgmod.CONTROLLERS, help="override the controller")
    run.add_argument("--set", action="append", metavar="SECTION.FIELD=JSON",
                     help="override one field, e.g. --set mpc.np=20 (repeatable)")
    run.add_argument("--json", metavar="OUT", help="write {config, metrics} as JSON")
    run.add_argument("--csv", metavar="OUT", help="write one row per control sample")
    run.set_defaults(func=cmd_run)
    rep = sub.add_parser("reproduce", help="reproduce the paper's tables, figures and claims")
    rep.add_argument("--out", default="reproduction", help="output folder")
    rep.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")
    rep.set_defaults(func=cmd_reproduce)
    from uuv_dash import sweep, tune  # their options and commands live in their modules

    sweep.add_parser(sub)
    tune.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.func(args))
