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
import math
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.files import write_atomic
from uuv_dash.presets import preset_names, preset_path
from uuv_dash.studies.batch import ENGINES, Engine, Job, ctrl_c, make_engine

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
META_COLUMNS = ("run", "status", "error", "wall_s")


class BadInputError(ValueError):
    """A command-line value refused before any work starts; the message names the field."""


# --- presets and assignments ------------------------------------------------------------------


def resolve_preset(name_or_path: str) -> tuple[str, Path]:
    """``(name, path)`` of a config file given by path, or by name from the shipped presets."""
    try:
        path = preset_path(name_or_path)
    except cfgmod.ConfigError as err:
        raise BadInputError(str(err)) from None
    if not path.is_file():
        raise BadInputError(f"{name_or_path}: no such file or preset (presets: "
                            f"{', '.join(preset_names())})")
    return path.stem, path


def load_base(preset: str, assignments: Sequence[str] = (), controller: str | None = None
              ) -> tuple[str, cfgmod.RunConfig]:
    """A preset with ``--set`` assignments and a controller override applied."""
    name, path = resolve_preset(preset)
    try:
        cfg = cfgmod.load(str(path))
        values: dict[str, Any] = dict(cfgmod.parse_assignment(a) for a in assignments)
        if controller is not None:
            values["controller"] = controller
        return name, (cfgmod.with_values(cfg, values) if values else cfg)
    except cfgmod.ConfigError as err:
        raise BadInputError(f"{name}: {err}") from None


def check_field(dotted: str, option: str) -> dict[str, Any]:
    """The metadata of a field given to ``option``, or BadInputError naming it."""
    try:
        return cfgmod.path_meta(dotted)
    except cfgmod.ConfigError as err:
        raise BadInputError(f"{option} {err}") from None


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


@dataclass(frozen=True)
class Range:
    """A search interval of one scalar field; ``log`` draws it on a log scale."""

    field: str
    lo: float
    hi: float
    log: bool = False
    integer: bool = False

    def at(self, u: float) -> float | int:
        """The value at fraction ``u`` in [0, 1) of the interval."""
        if self.log:
            x = math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        else:
            x = self.lo + u * (self.hi - self.lo)
        return min(round(x), int(self.hi)) if self.integer else x


def parse_range(text: str, option: str = "--sample") -> list[Range]:
    """``FIELD=LO:HI[:log]`` -> one Range per scalar (a vector field gives one per element)."""
    field, sep, raw = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise BadInputError(f"{option} expects FIELD=LO:HI[:log], got {text!r}")
    meta = check_field(field, option)
    parts = raw.split(":")
    log = len(parts) == 3 and parts[2] == "log"
    if len(parts) not in (2, 3) or (len(parts) == 3 and not log):
        raise BadInputError(f"{option} {field}: expected LO:HI or LO:HI:log, got {raw!r}")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise BadInputError(f"{option} {field}: LO and HI must be numbers, got {raw!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise BadInputError(f"{option} {field}: LO and HI must be finite, got {raw!r}")
    if lo >= hi:
        raise BadInputError(f"{option} {field}: LO must be < HI, got {lo:g} >= {hi:g}")
    if log and lo <= 0:
        raise BadInputError(f"{option} {field}: a log range needs LO > 0, got {lo:g}")
    if meta["item"] not in ("float", "int"):
        raise BadInputError(f"{option} {field}: cannot draw a {meta['item']} field (use --vary)")
    if meta["vector"] and meta["length"] is None:
        raise BadInputError(f"{option} {field}: a list of variable length; give one element, "
                       f"e.g. {field}[0]")
    fields = [f"{field}[{i}]" for i in range(meta["length"])] if meta["vector"] \
        else [field]
    return [Range(f, lo, hi, log, meta["item"] == "int") for f in fields]


def latin_hypercube(n: int, d: int, seed: int) -> list[list[float]]:
    """``n`` points in [0, 1)^d, one in each of n equal slices of every axis (seeded)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    cols = [(rng.permutation(n) + rng.random(n)) / n for _ in range(d)]
    return [[float(c[i]) for c in cols] for i in range(n)]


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


# --- progress ---------------------------------------------------------------------------------


class Progress:
    """A bar with rate and ETA on a terminal (rich); plain lines, at most one a second, when
    stderr is a file or a pipe (logs, and a caller waiting for the first finished run)."""

    def __init__(self, total: int, label: str) -> None:
        self.total, self.label, self.done = total, label, 0
        self.start = self._last = time.monotonic()
        self._bar: Any = None
        if sys.stderr.isatty():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(TextColumn("{task.description}"), BarColumn(),
                                     MofNCompleteColumn(), TextColumn("{task.fields[rate]}"),
                                     TimeElapsedColumn(), TextColumn("ETA"),
                                     TimeRemainingColumn(), transient=False)
            self._task = self._bar.add_task(label, total=total, rate="")

    def __enter__(self) -> Progress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()

    def advance(self, n: int = 1) -> None:
        self.done += n
        now = time.monotonic()
        rate = self.done / max(now - self.start, 1e-9)
        if self._bar is not None:
            self._bar.update(self._task, advance=n, rate=f"{rate:.1f}/s")
        elif self.done == n or self.done == self.total or now - self._last >= 1.0:
            self._last = now
            eta = (self.total - self.done) / rate
            print(f"{self.label}: {self.done}/{self.total} ({rate:.1f}/s, ETA {eta:.0f} s)",
                  file=sys.stderr, flush=True)


# --- command line -----------------------------------------------------------------------------


def add_engine_options(p: argparse.ArgumentParser) -> None:
    """``--workers``, ``--engine``, ``--scheduler``: shared by sweep and tune."""
    p.add_argument("--workers", type=int, help="worker processes (default: the cores)")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local process pool (default) or dask")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (implies --engine dask)")


def check_engine_options(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise BadInputError(f"--workers: must be >= 1, got {args.workers}")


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
    sp.add_argument("--controller", choices=cfgmod.CONTROLLERS, help="override the controller")
    sp.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=JSON",
                    help="override one field of the preset (repeatable)")
    add_engine_options(sp)
    sp.add_argument("--csv", metavar="OUT", help="write the rows as CSV")
    sp.add_argument("--json", metavar="OUT", help="write the rows as JSON")
    sp.add_argument("--html", metavar="OUT", help="write a plotly report")
    sp.set_defaults(func=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    try:
        check_engine_options(args)
        name, base = load_base(args.preset, args.set, args.controller)
        vary = [parse_vary(v) for v in args.vary]
        sample = [r for s in args.sample for r in parse_range(s)]
        p = plan(base, vary, sample, args.samples, args.seed, args.controller, name)
    except BadInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    rows: list[dict[str, Any]] = []
    interrupted = False
    with make_engine(args.engine, args.workers, args.scheduler) as engine, \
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
