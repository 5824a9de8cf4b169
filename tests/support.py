"""Helpers shared by several test modules (importable because tests/ holds conftest.py)."""

from __future__ import annotations

import contextlib
import io
import time
import warnings
from collections.abc import Callable
from typing import Any

from uuv_dash import cli


def poll(what: str, pred: Callable[[], Any], timeout: float = 30.0, every: float = 0.005
         ) -> Any:
    """Wait until ``pred()`` is truthy and return it (fails naming ``what`` after ``timeout``)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out waiting for {what}")


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``python -m uuv_dash ARGV`` in-process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()
