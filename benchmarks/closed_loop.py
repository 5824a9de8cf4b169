"""Headless closed-loop speed: simulated seconds per wall second of whole preset runs."""

from __future__ import annotations

import gc
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmarks.common import PRESETS, preset, timed
from uuv_dash import sim as sim_module
from uuv_dash.config import CONTROLLER_NAMES
from uuv_dash.metrics import metrics
from uuv_dash.sim import Simulation, compile_kernels


def run(reps: int, presets: Sequence[str] = PRESETS,
        controllers: Sequence[str] = CONTROLLER_NAMES) -> list[dict[str, Any]]:
    """The ``closed_loop`` table: one row per (preset, controller), ``reps`` whole runs each.

    Runs of different controllers are interleaved repetition by repetition so that a noisy
    spell of the machine spreads over all of them instead of hitting one row. The compiled
    kernels are loaded (or compiled) first, untimed.
    """
    cfgs = {name: preset(name) for name in presets}
    compile_kernels()
    walls: dict[tuple[str, str], list[float]] = {(p, c): [] for p in presets for c in controllers}
    cpus: dict[tuple[str, str], list[float]] = {key: [] for key in walls}
    outer: dict[tuple[str, str], list[float]] = {key: [] for key in walls}
    steps: dict[tuple[str, str], int] = {}
    for _ in range(reps):
        for (name, ctl), times in walls.items():
            sim = Simulation(cfgs[name], ctl)
            gc.collect()
            t0, c0 = time.perf_counter(), time.process_time()
            records = sim.run()
            times.append(time.perf_counter() - t0)
            cpus[name, ctl].append(time.process_time() - c0)
            outer[name, ctl].append(sum(r.step_time_s for r in records))
            steps[name, ctl] = len(records)
    rows = []
    for (name, ctl), times in walls.items():
        duration = cfgs[name].sim.duration
        wall = float(np.median(times))
        rows.append({
            "preset": name, "controller": ctl, "sim_s": duration, "periods": steps[name, ctl],
            "reps": reps, "wall_median_s": wall, "wall_p95_s": float(np.percentile(times, 95)),
            "rtf_median": duration / wall,
            "rtf_p95": duration / float(np.percentile(times, 95)),  # the slow end of the runs
            # on CPU time: what the run costs when it has a core to itself (shared machine)
            "rtf_cpu_median": duration / float(np.median(cpus[name, ctl])),
            "period_median_ms": 1e3 * wall / steps[name, ctl],
            # the outer controller's share of the run (MPC or backstepping step; 0 for PID)
            "outer_share": float(np.median(outer[name, ctl])) / wall,
        })
    return rows


class _Timed:
    """Stands in for an object and records the wall time of each call of one of its methods
    in ``into``."""

    def __init__(self, inner: Any, method: str, into: list[float]) -> None:
        self._inner, self._method, self._into = inner, method, into

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._inner, name)
        return timed(attr, self._into) if name == self._method else attr


OUTER, INNER, RECORDS = ("outer controller step (MPC)",
                         "inner loop: period kernel (SMC, allocation, RK4)",
                         "reference.at (records)")


def split(reps: int, name: str = "spiral", controller: str = "mpc-smc") -> list[dict[str, Any]]:
    """The ``closed_loop_split`` table: where a whole run's time goes, by wrapping the parts the
    simulation calls (each wrapped call adds ~0.5 us, so the total is a little above a plain
    run's). The fastest of ``reps`` runs, each with its metrics (what a sweep's run costs);
    "rest" is the simulator's own Python around them: noise, conversions, the records and
    the metrics."""
    cfg = preset(name)
    compile_kernels()  # the kernels compiled or loaded before any timing
    # the period's kernel: period_row (the records in arrays), or period_kernel in trees before
    name_k = "period_row" if hasattr(sim_module, "period_row") else "period_kernel"
    kernel = getattr(sim_module, name_k)
    best: tuple[float, dict[str, float]] | None = None
    for _ in range(reps):
        sim = Simulation(cfg, controller)
        calls: dict[str, list[float]] = {key: [] for key in (OUTER, INNER, RECORDS)}
        sim.outer = _Timed(sim.outer, "step", calls[OUTER])
        setattr(sim_module, name_k, timed(kernel, calls[INNER]))
        # the records' reference: period_block / at_period (blocks of periods), or at before
        method = next(m for m in ("period_block", "at_period", "at")
                      if hasattr(sim.reference, m))
        sim.reference = _Timed(sim.reference, method, calls[RECORDS])
        gc.collect()
        try:
            t0 = time.perf_counter()
            metrics(sim.run(), cfg, controller)
            total = time.perf_counter() - t0
        finally:
            setattr(sim_module, name_k, kernel)
        if best is None or total < best[0]:
            best = (total, {key: sum(times) for key, times in calls.items()})
    assert best is not None
    total, spent = best
    parts = {**spent, "rest (noise, conversions, records, metrics)": total - sum(spent.values())}
    rows = [{"part": k, "ms": 1e3 * v, "share": v / total} for k, v in parts.items()]
    return [*rows, {"part": f"whole {name} {controller} run", "ms": 1e3 * total, "share": 1.0}]


SPLIT_COLUMNS = [("part", "part"), ("ms", "ms per 30 s run"), ("share", "share")]

COLUMNS = [("preset", "preset"), ("controller", "controller"), ("sim_s", "sim s"),
           ("wall_median_s", "wall median s"), ("wall_p95_s", "wall p95 s"),
           ("rtf_median", "real-time factor (median)"), ("rtf_p95", "RTF (p95 wall)"),
           ("rtf_cpu_median", "RTF on CPU time"),
           ("period_median_ms", "ms per control period"), ("outer_share", "outer step share")]
