"""Helpers shared by several test modules (importable because tests/ holds conftest.py)."""

from __future__ import annotations

import contextlib
import importlib
import io
import os
import signal
import time
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from uuv_dash import cli
from uuv_dash import sim as sim_module

PATIENCE = 120.0
"""Seconds a condition wait allows by default. Everything the tests wait for happens within a
second or two on a quiet machine; CI shares a 2-core machine whose speed varies several-fold
from day to day, so a wait must hold on a machine 10x slower than a good day and more. A longer
wait only costs time when the test fails anyway."""


def foreground_sigint() -> None:
    """``Popen(preexec_fn=...)`` for a child that a test interrupts: SIGINT as a foreground
    terminal job has it.

    A shell that starts a job in the background (``nohup pytest &``, some CI runners) sets
    SIGINT to ignored for it; children inherit that, and Python then installs no
    KeyboardInterrupt handler, so a child told to stop with SIGINT would run to its end. A test
    of what Ctrl-C does must not depend on how the suite itself was started.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def poll(what: str, pred: Callable[[], Any], timeout: float = PATIENCE, every: float = 0.005
         ) -> Any:
    """Wait until ``pred()`` is truthy and return it (fails naming ``what`` after ``timeout``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(every)
    value = pred()  # once more: a starved test process may have slept through the deadline
    if value:
        return value
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def extra(module: str) -> Any:
    """Import ``module``, a dependency of the ``test`` extra that only some tests use (Dask's
    ``distributed``, Playwright, ruff): skipped where it is missing, except under CI, which
    installs the extra, so that a broken install fails there instead of hiding as a skip.
    Never for the project's own modules or its core dependencies (import those plainly)."""
    if os.environ.get("CI"):
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=f"{module} (the test extra) is not installed")


def holds(what: str, pred: Callable[[], Any], seconds: float, every: float = 0.005) -> None:
    """Check that ``pred()`` stays truthy for ``seconds`` (a thing that must NOT happen).

    A slow machine can only make this check weaker (fewer chances for the wrong thing to
    happen), never make it fail; it is the one kind of fixed window a test may use.
    """
    end = time.monotonic() + seconds
    while True:
        assert pred(), f"{what} stopped holding"
        if time.monotonic() >= end:
            return
        time.sleep(every)


def type_into(box: Any, text: str, paste: bool = False) -> None:
    """Type ``text`` into a page's input as a user does: click it, select all, press the keys
    (``paste``: put the text in at once, as a paste does, so that no prefix of it is ever the
    box's value -- "4" on the way to "40" is a legal Nc of its own).

    Not Playwright's ``fill()``: that puts the text in with one synthetic input event, which
    the page's number box drops when the server changed its value while the box kept the focus
    from an earlier edit (docs/reliability.md, F20). The caller presses Enter if it wants to."""
    box.click()
    box.page.keyboard.press("Control+A")
    if paste:
        box.page.keyboard.insert_text(text)
    else:
        box.page.keyboard.type(text)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``python -m uuv_dash ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


NU_ARG = 7
"""Where ``period.period_row`` takes the true velocity (``tests/test_sim.py`` checks it)."""


class PlantFault:
    """A plant gone bad, injected into the compiled loop: from the ``first``-th control period
    (0-based, counted from installation) on, ``uuv_dash.sim.period_row`` is handed a true
    velocity with a NaN in component ``dof``, after the outer controller has measured a finite
    one. The NaN then runs through the real kernel (controller, allocation, RK4) as a blow-up
    would. ``repair()`` ends the fault (it is not in the config, so a reset alone keeps it).
    """

    def __init__(self, monkeypatch: pytest.MonkeyPatch, first: int, dof: int) -> None:
        self.real, self.first, self.dof = sim_module.period_row, first, dof
        self.calls, self.broken = 0, True
        monkeypatch.setattr(sim_module, "period_row", self)

    def __call__(self, *args: Any) -> tuple[bool, int]:
        if self.broken and self.calls >= self.first:
            args = list(args)
            nu = args[NU_ARG].copy()  # the true velocity (period_row's parameter "nu")
            nu[self.dof] = np.nan
            args[NU_ARG] = nu
        self.calls += 1
        return self.real(*args)

    def repair(self) -> None:
        self.broken = False
