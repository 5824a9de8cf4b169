"""``python -m uuv_dash sweep PRESET``: many runs of one preset over a grid or a random sample.

``--vary FIELD=JSON_LIST`` gives the values of one field; the runs are the full grid of every
``--vary``. ``--sample FIELD=LO:HI[:log]`` draws ``--samples N`` seeded Latin-hypercube points
(a whole vector field is sampled per element). Both together: every sample at every grid point.
Every config is built and validated before any work starts, so bad input exits 2 with one line
naming the field and writes nothing.

The runs go to an engine (``studies.batch``); each finished run is a row: its index, the varied
values, the run's status (and error), every metric flattened (``peak_thrust_norm[2]``,
``solve_time_ms.p95``) and its wall time. Rows are written as CSV, JSON and an HTML report, each
atomically; Ctrl-C stops the workers, writes the rows finished so far and exits 130.
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.recording.runs import record_documents
from uuv_dash.studies.batch import Engine, Job, ctrl_c
from uuv_dash.studies.command import (
    EXIT_INTERRUPTED,
    BadInputError,
    Progress,
    add_engine_options,
    bad_input,
    check_engine_options,
    check_field,
    engine_from_args,
    load_base,
)
from uuv_dash.studies.space import Range, latin_hypercube, parse_range

META_COLUMNS = ("run", "status", "error", "wall_s")


def parse_vary(text: str) -> tuple[str, list[Any]]:
    """``FIELD=JSON_LIST`` -> ``(field, values)``."""
    field, sep, raw = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise BadInputError(f"--vary expects FIELD=JSON_LIST, got {text!r}")
    check_field(field, "--vary")
    try:
        values = json.loads(raw)
    except ValueError:
        values = None
    if not isinstance(values, list):
        raise BadInputError(f"--vary {field}: the values must be a JSON list, got {raw!r}")
    if not values:
        raise BadInputError(f"--vary {field}: the list of values is empty")
    return field, values


# --- the plan ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Plan:
    """The runs of a sweep: ``points[i]`` (field -> value) gives ``jobs[i]``."""

    preset: str
    fields: tuple[str, ...]
    points: tuple[dict[str, Any], ...]
    jobs: tuple[Job, ...]


def plan(base: cfgmod.RunConfig, vary: Sequence[tuple[str, list[Any]]] = (),
         sample: Sequence[Range] = (), samples: int = 0, seed: int = 0,
         controller: str | None = None, preset: str = "") -> Plan:
    """Every run's values and config, all validated now (BadInputError names the field)."""
    if sample and samples < 1:
        raise BadInputError(f"--samples: need at least 1 to draw {sample[0].field}, got {samples}")
    names = [f for f, _ in vary]
    dupes = sorted({f for f in names + [r.field for r in sample]
                    if (names + [r.field for r in sample]).count(f) > 1})
    if dupes:
        raise BadInputError(f"{dupes[0]}: given more than once")
    grid = [dict(zip(names, combo, strict=True))
            for combo in itertools.product(*(v for _, v in vary))]
    draws = [{r.field: r.at(u) for r, u in zip(sample, point, strict=True)}
             for point in latin_hypercube(samples, len(sample), seed)] if sample else [{}]
    points = [g | s for g in grid for s in draws]
    if not vary and not sample:
        raise BadInputError("nothing to vary: give --vary FIELD=JSON_LIST or --sample FIELD=LO:HI")
    jobs = []
    for values in points:
        try:
            jobs.append(Job(cfgmod.dumps(cfgmod.with_values(base, values)), controller))
        except cfgmod.ConfigError as err:
            where = next((f for f in values if err.path.startswith(f.split("[")[0])), None)
            shown = f" (at {where}={json.dumps(values[where])})" if where else ""
            raise BadInputError(f"{err}{shown}") from None
    return Plan(preset, tuple(names + [r.field for r in sample]), tuple(points), tuple(jobs))


# --- rows -------------------------------------------------------------------------------------


def flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    """``{"a": [1, 2]}`` -> ``{"a[0]": 1, "a[1]": 2}``; dicts give ``a.key``."""
    if isinstance(value, dict):
        for k, v in value.items():
            flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            flatten(f"{prefix}[{i}]", v, out)
    else:
        out[prefix] = value


def make_row(index: int, values: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    """One sweep row: run index, varied values, status, error, metrics and timing flattened."""
    row: dict[str, Any] = {"run": index, **values, "status": result["status"],
                           "error": result["error"]}
    flatten("", result["metrics"] or {}, row)
    flatten("", result["timing"], row)
    row["wall_s"] = result["wall_s"]
    return row


def columns(rows: Sequence[dict[str, Any]], fields: Sequence[str]) -> list[str]:
    """CSV columns: run, the varied fields, status, error, then every other key in order."""
    head = ["run", *fields, "status", "error"]
    rest: dict[str, None] = {}
    for r in rows:
        rest.update(dict.fromkeys(k for k in r if k not in head and k != "wall_s"))
    return head + list(rest) + ["wall_s"]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # shortest text that parses back to the same float
    if isinstance(value, list | dict | bool):
        return json.dumps(value)
    return str(value)


def rows_csv(rows: Sequence[dict[str, Any]], fields: Sequence[str]) -> str:
    cols = columns(rows, fields)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for r in rows:
        writer.writerow([_cell(r.get(c)) for c in cols])
    return buf.getvalue()


def rows_json(rows: Sequence[dict[str, Any]], p: Plan, complete: bool) -> str:
    doc = {"preset": p.preset, "fields": list(p.fields), "runs": len(p.jobs),
           "complete": complete, "rows": list(rows)}
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def run(p: Plan, engine: Engine, on_row: Callable[[dict[str, Any]], None] | None = None,
        ) -> Iterator[dict[str, Any]]:
    """The rows of plan ``p`` as they finish (any order); ``on_row`` sees each one too."""
    for i, result in engine.imap(p.jobs):
        row = make_row(i, p.points[i], result)
        if on_row is not None:
            on_row(row)
        yield row


# --- command line -----------------------------------------------------------------------------


def add_parser(sub: Any) -> None:
    """Register ``sweep`` on the CLI's subparsers."""
    sp = sub.add_parser("sweep", help="run a preset over a grid or a random sample of fields",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("preset", help="config JSON file, or a preset name (e.g. spiral)")
    sp.add_argument("--vary", action="append", default=[], metavar="FIELD=JSON_LIST",
                    help="values of one field, e.g. --vary 'mpc.np=[5,10,20]' (repeatable)")
    sp.add_argument("--sample", action="append", default=[], metavar="FIELD=LO:HI[:log]",
                    help="draw a field from a range (repeatable)")
    sp.add_argument("--samples", type=int, default=0, metavar="N", help="points to draw")
    sp.add_argument("--seed", type=int, default=0, help="seed of the draw")
    sp.add_argument("--controller", choices=cfgmod.CONTROLLER_NAMES, help="override the controller")
    sp.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=JSON",
                    help="override one field of the preset (repeatable)")
    add_engine_options(sp)
    sp.add_argument("--csv", metavar="OUT", help="write the rows as CSV")
    sp.add_argument("--json", metavar="OUT", help="write the rows as JSON")
    sp.add_argument("--html", metavar="OUT", help="write a plotly report")
    sp.add_argument("--record", metavar="DIR", help="also record each run (DIR/run-NNNN.mcap)")
    sp.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    try:
        check_engine_options(args)
        name, base = load_base(args.preset, args.set, args.controller)
        vary = [parse_vary(v) for v in args.vary]
        sample = [r for s in args.sample for r in parse_range(s)]
        p = plan(base, vary, sample, args.samples, args.seed, args.controller, name)
    except BadInputError as err:
        return bad_input(err)
    rows: list[dict[str, Any]] = []
    interrupted = False
    with engine_from_args(args) as engine, \
            Progress(len(p.jobs), f"sweep {name}") as bar, ctrl_c() as stop:
        it = run(p, engine)
        try:
            for row in it:
                rows.append(row)
                bar.advance()
                if stop.is_set():  # a Ctrl-C that Python dropped (see batch.ctrl_c)
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            interrupted = True
            it.close()
    rows.sort(key=lambda r: r["run"])
    write_outputs(args, rows, p, complete=not interrupted)
    if args.record:  # one recording per finished run (docs/recording.md); a run that raised
        folder = Path(args.record)  # has nothing to record (its row holds the error)
        folder.mkdir(parents=True, exist_ok=True)
        record_documents((folder / f"run-{r['run']:04d}.mcap", p.jobs[r["run"]].config_json,
                          p.jobs[r["run"]].controller) for r in rows if r["status"] != "error")
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"sweep {name}: {len(rows)} of {len(p.jobs)} runs"
          + (f", {failed} not ok" if failed else "") + (" (interrupted)" if interrupted else ""))
    return EXIT_INTERRUPTED if interrupted else 0


def write_outputs(args: argparse.Namespace, rows: list[dict[str, Any]], p: Plan,
                  complete: bool) -> None:
    if args.csv:
        write_atomic(args.csv, rows_csv(rows, p.fields))
    if args.json:
        write_atomic(args.json, rows_json(rows, p, complete))
    if args.html:
        from uuv_dash.studies.report_tune import sweep_html

        write_atomic(args.html, sweep_html(rows, p.fields, p.preset))
