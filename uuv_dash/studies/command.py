"""The command-line plumbing that ``sweep``, ``tune`` and ``calibrate`` share: the exit codes,
the bad-input error, loading a base config (a preset with ``--set`` and ``--controller``),
the engine options (``--engine``, ``--workers``, ``--scheduler``) and the progress display.

Every command checks all of its input before any work starts: bad input exits
:data:`EXIT_BAD_INPUT` with one line ``error: ...`` naming the field, and writes nothing;
Ctrl-C writes what finished (calibrate: nothing) and exits :data:`EXIT_INTERRUPTED`.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from uuv_dash import config as cfgmod
from uuv_dash.presets import load_preset, preset_names, preset_path
from uuv_dash.studies.batch import ENGINES, Engine, make_engine

EXIT_FAILED = 1
"""The work ran but its result is refused (calibrate: no set on which every claim holds)."""
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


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
        cfg = load_preset(str(path))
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


# --- engine options ---------------------------------------------------------------------------


def add_engine_options(p: argparse.ArgumentParser, workers: int | None = None,
                       workers_help: str = "worker processes (default: the cores)") -> None:
    """``--workers``, ``--engine``, ``--scheduler``: shared by sweep, tune and calibrate."""
    p.add_argument("--workers", type=int, default=workers, help=workers_help)
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local process pool (default) or dask")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (implies --engine dask)")


def check_engine_options(args: argparse.Namespace, minimum: int = 1) -> None:
    if args.workers is not None and args.workers < minimum:
        raise BadInputError(f"--workers: must be >= {minimum}, got {args.workers}")


def engine_from_args(args: argparse.Namespace) -> Engine:
    """The engine the options ask for."""
    return make_engine(args.engine, args.workers, args.scheduler)


def bad_input(err: BadInputError) -> int:
    """Report refused input on stderr the one way every command does; the exit code."""
    print(f"error: {err}", file=sys.stderr)
    return EXIT_BAD_INPUT
