"""Where the MPC step's time goes: reference window, condensing, solve, result.

The recorded calls are replayed through a ``KinematicMpc`` whose internal stages are timed by
wrapping them on the instance: ``_window`` (the horizon's reference samples), ``_build`` (window +
the condensing kernel), ``_solve`` (PIQP's update + solve and the checks); the rest of ``step``
is the result (the ``_finish`` kernel: clipping, prediction, active bounds; and the record).
PIQP's own ``solve_time`` and a bare ``update + solve`` of the same QP, interleaved, show how
much of the solve stage is PIQP.

It names private methods of ``uuv_dash.mpc``: if they are renamed, the table is skipped.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import piqp

from benchmarks.common import MpcCall, mpc_for, preset, timed
from benchmarks.mpc_step import BareSolver
from uuv_dash.reference import make_reference


def run(calls: Sequence[MpcCall], reps: int, np_: int = 10, nc: int = 5) -> list[dict[str, Any]]:
    """The ``mpc_step_split`` table: one row per stage, medians in microseconds."""
    names = sorted({c.preset for c in calls})
    cfgs = {name: preset(name) for name in names}
    refs = {name: make_reference(cfg.reference) for name, cfg in cfgs.items()}
    mpcs = {name: mpc_for(cfg, np_, nc) for name, cfg in cfgs.items()}
    qps = [mpc_for(cfgs[c.preset], np_, nc).build_qp(c.t, c.eta, c.nu_prev, refs[c.preset])
           for c in calls]
    first: dict[str, Any] = {}
    for c, qp in zip(calls, qps, strict=True):
        first.setdefault(c.preset, qp)
    bare = {name: BareSolver(first[name]) for name in names}
    data = [(qp.P.T, qp.c, qp.h_l, qp.h_u) for qp in qps]

    t: dict[str, list[float]] = {k: [] for k in ("sample", "build", "solve", "step", "bare",
                                                 "piqp")}
    for name in names:
        mpc = mpcs[name]
        mpc._window = timed(mpc._window, t["sample"])  # type: ignore[method-assign]
        mpc._build = timed(mpc._build, t["build"])  # type: ignore[method-assign]
        mpc._solve = timed(mpc._solve, t["solve"])  # type: ignore[method-assign]
    for c in calls:  # warm-up: solvers set up, caches warm
        mpcs[c.preset].step(c.t, c.eta, c.nu_prev, refs[c.preset])
    for series in t.values():
        series.clear()
    gc.collect()
    for _ in range(reps):
        for c, qp_data in zip(calls, data, strict=True):
            t0 = time.perf_counter()
            res = mpcs[c.preset].step(c.t, c.eta, c.nu_prev, refs[c.preset])
            t["step"].append(time.perf_counter() - t0)
            t["piqp"].append(res.solve_time_s)
            t0 = time.perf_counter()
            if bare[c.preset].solve(qp_data) != piqp.PIQP_SOLVED:
                raise RuntimeError("PIQP did not solve a recorded QP")
            t["bare"].append(time.perf_counter() - t0)

    def us(key: str) -> float:
        return float(np.median(t[key])) * 1e6

    def us_of(values: Sequence[float]) -> float:
        return float(np.median(values)) * 1e6

    sample, build, solve, step = (np.array(t[k]) for k in ("sample", "build", "solve", "step"))
    rows = [
        {"stage": "reference window (_window)", "median_us": us("sample")},
        {"stage": "condensing kernel (rest of _build)", "median_us": us_of(build - sample)},
        {"stage": "PIQP update + solve + checks (_solve)", "median_us": us("solve")},
        {"stage": "result (_finish kernel, MpcResult)",
         "median_us": us_of(step - build - solve)},
        {"stage": "whole step", "median_us": us("step")},
        {"stage": "bare PIQP update + solve, same QP", "median_us": us("bare")},
        {"stage": "PIQP's own solve_time", "median_us": us("piqp")},
    ]
    for row in rows:
        row.update(np=np_, nc=nc, share_of_step=row["median_us"] / us("step"))
    return rows


COLUMNS = [("stage", "stage"), ("median_us", "median us"), ("share_of_step", "of the step")]
