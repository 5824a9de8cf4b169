"""Allocation methods: what a whole run costs with each, and what one qp allocation costs.

The ``allocation`` table runs each paper preset with backstepping (the controller that
saturates) under pinv, scaled and qp, ``reps`` times interleaved, and gives the wall time per
run with its ratio to pinv in the same session; the qp rows also say how the QP calls were
answered (the pseudo-inverse shortcut, the warm-started active set, PIQP) and the median time of
one call.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from benchmarks.common import PRESETS, preset, timed
from uuv_dash import config
from uuv_dash.config import ALLOCATIONS
from uuv_dash.sim import Simulation, compile_kernels


def run(reps: int, presets: Sequence[str] = PRESETS, controller: str = "backstepping"
        ) -> list[dict[str, Any]]:
    """One row per (preset, method)."""
    compile_kernels()
    cfgs = {(p, m): config.with_values(preset(p), {"thrusters.allocation": m})
            for p in presets for m in ALLOCATIONS}
    walls: dict[tuple[str, str], list[float]] = {key: [] for key in cfgs}
    calls: dict[tuple[str, str], list[float]] = {key: [] for key in cfgs}
    counts: dict[tuple[str, str], dict[str, int]] = {}
    for _ in range(reps):
        for key, cfg in cfgs.items():
            sim = Simulation(cfg, controller)
            if sim.qp is not None:
                sim.qp.solve = timed(sim.qp.solve, calls[key])  # type: ignore[method-assign]
            gc.collect()
            t0 = time.perf_counter()
            sim.run()
            walls[key].append(time.perf_counter() - t0)
            if sim.qp is not None:
                counts[key] = dict(sim.qp.counts)
    rows = []
    for (name, method), times in walls.items():
        wall = float(np.median(times))
        base = float(np.median(walls[name, "pinv"]))
        c = counts.get((name, method), {})
        rows.append({
            "preset": name, "method": method, "reps": reps, "wall_median_s": wall,
            "ratio_to_pinv": wall / base,
            "qp_call_median_us": float(np.median(calls[name, method])) * 1e6
            if calls[name, method] else None,
            "pinv_shortcut": c.get("pinv"), "warm_start": c.get("warm"),
            "piqp": c.get("piqp"),
        })
    return rows


COLUMNS = [("preset", "preset"), ("method", "allocation"), ("wall_median_s", "wall median s"),
           ("ratio_to_pinv", "x pinv"), ("qp_call_median_us", "qp call median us"),
           ("pinv_shortcut", "calls: pinv"), ("warm_start", "warm"), ("piqp", "PIQP")]
