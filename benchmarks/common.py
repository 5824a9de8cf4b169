"""Shared pieces: a call timer, summary statistics, machine description, recorded MPC states,
table printing."""

from __future__ import annotations

import dataclasses
import datetime
import importlib
import os
import platform
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from uuv_dash import config
from uuv_dash.config import RunConfig
from uuv_dash.mpc import KinematicMpc
from uuv_dash.reference import Reference
from uuv_dash.sim import Simulation

Array = np.ndarray
ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"


def from_tests(name: str) -> Any:
    """A helper module of tests/, e.g. ``pagewatch``: every page a benchmark opens is watched
    for JavaScript errors from before its first navigation, exactly as the tests' pages are,
    and a page error fails the benchmark."""
    if str(TESTS) not in sys.path:
        sys.path.insert(0, str(TESTS))
    return importlib.import_module(name)
PRESETS = ("spiral", "polyline")
"""The paper's two scenarios (Sec. IV.1 and IV.2)."""


def preset(name: str) -> RunConfig:
    """A preset of ``presets/`` by name."""
    return config.load(str(ROOT / "presets" / f"{name}.json"))


# --- statistics -------------------------------------------------------------------------------


def timed(fn: Callable[..., Any], into: list[float]) -> Callable[..., Any]:
    """``fn`` appending the wall time (s) of each call to ``into``."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = fn(*args, **kwargs)
        into.append(time.perf_counter() - t0)
        return out

    return wrapper


def summary(samples_s: Sequence[float]) -> dict[str, float]:
    """Median and 95th percentile (ms) of timings given in seconds, with the sample count."""
    a = np.asarray(samples_s, dtype=float) * 1e3
    return {"median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
            "n": int(a.size)}


# --- machine ----------------------------------------------------------------------------------


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def machine_info() -> dict[str, Any]:
    """What the numbers came from: CPU, cores, load, versions and the date."""
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = []
    versions = {name: _version(name) for name in
                ("numpy", "scipy", "piqp", "cvxpy", "osqp", "casadi", "psutil")}
    return {
        "cpu_model": _cpu_model(),
        "logical_cores": os.cpu_count(),
        "affinity_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
        else None,
        "load_average_at_start": load,
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": versions,
        # Recorded, never changed: it selects OpenBLAS kernels and so can move the numbers.
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }


# --- recorded MPC states ----------------------------------------------------------------------


@dataclass(frozen=True)
class MpcCall:
    """One outer-loop call of a closed-loop run: the MPC's inputs at time ``t``."""

    preset: str
    t: float
    eta: Array
    nu_prev: Array


class _Recorder:
    """Stands in for the simulation's MPC and notes every call before passing it on."""

    def __init__(self, inner: KinematicMpc, name: str, calls: list[MpcCall]) -> None:
        self._inner, self._name, self._calls = inner, name, calls

    def __getattr__(self, name: str) -> Any:  # failures, reset, configure ...
        return getattr(self._inner, name)

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> Any:
        self._calls.append(MpcCall(self._name, t, np.array(eta, dtype=float),
                                   np.array(nu_prev, dtype=float)))
        return self._inner.step(t, eta, nu_prev, reference)


def record_mpc_calls(names: Iterable[str] = PRESETS) -> list[MpcCall]:
    """(t, eta, nu_prev) of every MPC step of closed-loop MPC-SMC runs of the presets."""
    calls: list[MpcCall] = []
    for name in names:
        sim = Simulation(preset(name), "mpc-smc")
        sim.outer = _Recorder(sim.outer, name, calls)  # type: ignore[arg-type]
        sim.run()
    return calls


def mpc_for(cfg: RunConfig, np_: int, nc: int) -> KinematicMpc:
    """A fresh MPC of ``cfg`` with the horizon (Np, Nc) replaced."""
    return KinematicMpc(dataclasses.replace(cfg.mpc, np=np_, nc=nc), cfg.limits)


# --- output -----------------------------------------------------------------------------------


def fmt(value: Any, digits: int = 3) -> str:
    """A table cell: floats to ``digits`` significant figures, None as a dash."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if not np.isfinite(value):
            return str(value)
        return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:.0f}"
    return str(value)


def table(title: str, columns: Sequence[tuple[str, str]], rows: Sequence[dict[str, Any]]) -> str:
    """A Markdown table of ``rows`` (dicts) with ``columns`` as (key, header) pairs."""
    lines = [f"### {title}", "", "| " + " | ".join(h for _, h in columns) + " |",
             "|" + "|".join("---" for _ in columns) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(fmt(row.get(k)) for k, _ in columns) + " |")
    return "\n".join(lines) + "\n"
