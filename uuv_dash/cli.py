"""Command line: ``python -m uuv_dash run PRESET``, ``reproduce``, ``sweep``, ``tune`` and ``dash``
(the dashboard).

Exit codes: 0 success, 2 bad input (unreadable file, bad ``--set``, invalid config: one line
naming the field, no traceback), 3 the simulation diverged (``divergence``: the plant state is
not finite or blew up).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.dashboard.runner import SPEEDS  # the runner imports neither viser nor plotly
from uuv_dash.files import write_atomic
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.paper.reproduce import reproduce
from uuv_dash.presets import CALIBRATED_DIR, load_preset
from uuv_dash.records import CSV_COLUMNS, arrays_csv, records_csv
from uuv_dash.registry import PluginError
from uuv_dash.sim import Simulation

__all__ = ["CSV_COLUMNS", "build_parser", "main", "records_csv"]

EXIT_BAD_INPUT = 2
EXIT_DIVERGED = 3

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
    cfg = load_preset(path)
    values: dict[str, Any] = dict(cfgmod.parse_assignment(a) for a in assignments)
    if controller is not None:
        values["controller"] = controller
    cfg = cfgmod.with_values(cfg, values) if values else cfg
    return cfgmod.for_controller(cfg)  # a calibrated preset's values for this controller


def cmd_run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.preset, args.set or (), args.controller)
    except cfgmod.ConfigError as err:
        print(f"error: {args.preset}: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    sim = Simulation(cfg)
    records = sim.run()
    m = metrics(records, cfg)
    if args.record:
        from uuv_dash.recording.writer import record_run

        record_run(args.record, cfg, records, json_safe(m), timings=not args.reproducible)
    title = cfg.name or args.preset
    print(f"{title}: {cfg.controller}, {m['duration_s']:.1f} s simulated")
    print(format_metrics(m))
    if args.json:
        doc = {"config": cfgmod.to_dict(cfg), "metrics": m}
        write_atomic(args.json, json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n")
    if args.csv:
        write_atomic(args.csv, records_csv(records))
    if sim.diverged:
        print(f"error: the simulation diverged at t = {sim.t:.2f} s ({sim.divergence})",
              file=sys.stderr)
        return EXIT_DIVERGED
    return 0


def cmd_read(args: argparse.Namespace) -> int:
    from uuv_dash.recording.reader import RecordingError, read_recording

    try:
        rec = read_recording(args.recording)
    except (RecordingError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    t = rec.arrays["t"]
    end = f"{t[-1]:.2f}" if len(t) else "0"
    changes = len(rec.configs) - 1
    print(f"{args.recording}: {len(rec)} control periods to t = {end} s, {changes} live "
          f"change(s), metrics {'at the end' if rec.metrics is not None else 'missing'}")
    if args.csv:
        write_atomic(args.csv, arrays_csv(rec.arrays))
    if args.config:
        write_atomic(args.config, json.dumps(rec.config, indent=2) + "\n")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    presets = [p.strip() for p in args.presets.split(",")] if args.presets else None
    return reproduce(args.out, quick=args.quick, calibrated=args.calibrated, presets=presets)


def cmd_dash(args: argparse.Namespace) -> int:
    # Imported here: the dashboard (viser, plotly) is the optional top layer; the headless
    # commands must load without it.
    from uuv_dash.dashboard.app import run as run_dashboard

    return run_dashboard(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m uuv_dash", description=__doc__,
                                     allow_abbrev=False)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate one config and print its metrics")
    run.add_argument("preset", help="a shipped preset's name (spiral, polyline, ...) or a config "
                                    "JSON file")
    run.add_argument("--controller", choices=cfgmod.CONTROLLER_NAMES,
                     help="override the controller")
    run.add_argument("--set", action="append", metavar="SECTION.FIELD=JSON",
                     help="override one field, e.g. --set mpc.np=20 (repeatable)")
    run.add_argument("--json", metavar="OUT", help="write {config, metrics} as JSON")
    run.add_argument("--csv", metavar="OUT", help="write one row per control sample")
    run.add_argument("--record", metavar="OUT.mcap",
                     help="write the run as an MCAP recording (Foxglove, PlotJuggler, Rerun)")
    run.add_argument("--reproducible", action="store_true",
                     help="leave the measured solver times out of the recording, so that the "
                          "same run gives the same bytes")
    run.set_defaults(func=cmd_run)
    read = sub.add_parser("read", help="read a recording back: summary, CSV, config, metrics")
    read.add_argument("recording", help="an MCAP file written by --record")
    read.add_argument("--csv", metavar="OUT", help="write its rows as `run --csv` writes them")
    read.add_argument("--config", metavar="OUT", help="write its start config as JSON")
    read.set_defaults(func=cmd_read)

    rep = sub.add_parser("reproduce", help="reproduce the paper's tables, figures and claims")
    rep.add_argument("--out", default="reproduction", help="output folder")
    rep.add_argument("--quick", action="store_true", help="shorter runs (for smoke tests)")
    rep.add_argument("--calibrated", nargs="?", const=str(CALIBRATED_DIR), metavar="DIR",
                     help="also run the calibrated presets (default folder presets/calibrated) "
                          "and show paper / assumed / calibrated side by side")
    rep.add_argument("--presets", metavar="SPIRAL,POLYLINE",
                     help="run these two presets in place of the paper's (another vehicle, "
                          "e.g. bluerov2-heavy-spiral,bluerov2-heavy-polyline)")
    rep.set_defaults(func=cmd_reproduce)
    dash = sub.add_parser("dash", help="serve the live-tuning dashboard in the browser")
    dash.add_argument("--preset", default=None,
                      help="preset name or config JSON to start with (default: spiral)")
    dash.add_argument("--presets-dir", default=None,
                      help="folder offered by the preset dropdown (default: the shipped presets)")
    dash.add_argument("--host", default="127.0.0.1", help="interface to bind (default: local)")
    dash.add_argument("--port", type=int, default=8080, help="port (0: any free port)")
    dash.add_argument("--compare", choices=cfgmod.CONTROLLER_NAMES, default=None,
                      help="start with a comparison controller running beside the main one")
    dash.add_argument("--speed", default="1", choices=[f"{s:g}" for s in SPEEDS] + ["max"],
                      help="real-time multiplier")
    dash.add_argument("--paused", action="store_true", help="start paused at t = 0")
    dash.add_argument("--replay", metavar="FILE.mcap", default=None,
                      help="open a recording (docs/recording.md) and show it first")
    dash.set_defaults(func=cmd_dash)
    # their options and commands live in their modules
    from uuv_dash.paper import calibrate
    from uuv_dash.studies import robust, sweep, tune

    sweep.add_parser(sub)
    tune.add_parser(sub)
    robust.add_parser(sub)
    calibrate.add_parser(sub)
    # No abbreviated options: a prefix read as another option (``tune --samp`` taken for
    # ``--sampler``) runs something other than what was asked.
    parser.allow_abbrev = False
    for command in sub.choices.values():
        command.allow_abbrev = False
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args))
    except PluginError as err:  # raised by the first read of the controller registry
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
