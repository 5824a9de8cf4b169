"""Sweep throughput of the batch engines on the paper's spiral, and each engine's overhead.

A sweep of ``runs`` whole spiral runs (``mpc.np`` and ``smc.k[0]`` varied so no two configs are
equal) goes through: the driver's own process (``inline``, the baseline: no engine), the local
pool with 1 and with 2 workers, and Dask on a LocalCluster with 2 workers. Engines are started
and warmed (one pass, untimed) first, then timed in turns, repetition by repetition, so that a
noisy spell of the shared machine spreads over all of them.

Per-run overhead = (mean wall time of a sweep x workers / runs) - the mean of the runs' own
times measured inside the workers: what the engine adds to each run (submission, pickling,
result transfer, idle workers at the end of the batch).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from benchmarks.common import preset
from uuv_dash import config
from uuv_dash.studies import batch

COLUMNS = [("engine", "engine"), ("workers", "workers"), ("runs", "runs"),
           ("throughput_median", "runs/s (median)"), ("speedup_vs_local_1", "vs local x1"),
           ("run_ms", "run (ms, in worker)"), ("overhead_ms", "overhead per run (ms)"),
           ("reps", "reps")]


def jobs(runs: int) -> list[batch.Job]:
    """``runs`` different spiral configs at the paper's full length."""
    base = preset("spiral")
    return [batch.Job(config.dumps(config.with_values(
        base, {"mpc.np": 6 + i % 10, "smc.k[0]": 70.0 + 2.0 * i}))) for i in range(runs)]


class _Inline:
    """The baseline: evaluate in this process, one run after another."""

    workers = 1

    def imap(self, js: list[batch.Job]) -> Any:
        for i, j in enumerate(js):
            yield i, batch.evaluate(j.config_json, j.controller)

    def close(self) -> None:
        """Nothing to stop."""


def run(runs: int, reps: int, todo: list[batch.Job] | None = None) -> list[dict[str, Any]]:
    """The ``sweep`` table: one row per engine; ``todo`` (default: ``jobs(runs)``) are the
    runs of one sweep."""
    todo = jobs(runs) if todo is None else todo
    runs = len(todo)
    from uuv_dash.sim import compile_kernels

    compile_kernels()
    engines: dict[tuple[str, int], Any] = {("inline", 1): _Inline()}
    engines["local", 1] = batch.LocalEngine(1).start()
    engines["local", 2] = batch.LocalEngine(2).start()
    try:
        engines["dask", 2] = batch.DaskEngine(2)
    except RuntimeError as err:  # the dask extra is not installed
        skipped = str(err)
    else:
        skipped = ""
    walls: dict[tuple[str, int], list[float]] = {k: [] for k in engines}
    inner: dict[tuple[str, int], list[float]] = {k: [] for k in engines}
    try:
        for engine in engines.values():  # warm: workers loaded, caches hot
            list(engine.imap(todo[: 2 * engine.workers]))
        for _ in range(reps):
            for key, engine in engines.items():
                t0 = time.perf_counter()
                out = dict(engine.imap(todo))
                walls[key].append(time.perf_counter() - t0)
                assert len(out) == runs and all(r["status"] != "error" for r in out.values())
                inner[key].extend(r["wall_s"] for r in out.values())
    finally:
        for engine in engines.values():
            engine.close()
    rows = []
    base = runs / float(np.median(walls["local", 1]))
    for (kind, workers), times in walls.items():
        wall = float(np.median(times))
        run_s = float(np.mean(inner[kind, workers]))
        # Overhead from means (the same runs as run_s), so that it is not a median minus a mean.
        mean_wall = float(np.mean(times))
        rows.append({"engine": kind, "workers": workers, "runs": runs,
                     "throughput_median": runs / wall, "speedup_vs_local_1": runs / wall / base,
                     "run_ms": run_s * 1e3,
                     "sweep_mean_s": mean_wall,
                     "overhead_ms": (mean_wall * workers / runs - run_s) * 1e3, "reps": reps})
    if skipped:
        rows.append({"engine": "dask", "workers": 2, "status": "skipped", "reason": skipped})
    return rows


def ratios(rows: list[dict[str, Any]]) -> dict[str, float | None]:
    """The targets' two ratios: local x2 / local x1, dask x2 / local x2 (None if missing)."""
    tp = {(r["engine"], r["workers"]): r.get("throughput_median") for r in rows}
    local1, local2, dask2 = tp.get(("local", 1)), tp.get(("local", 2)), tp.get(("dask", 2))
    return {"local2_over_local1": local2 / local1 if local1 and local2 else None,
            "dask2_over_local2": dask2 / local2 if dask2 and local2 else None}
