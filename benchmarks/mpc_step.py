"""The MPC step against its floor: PIQP's own update + solve of the very same QPs.

For each horizon (Np, Nc) the recorded closed-loop calls are replayed through a fresh
``KinematicMpc`` per preset (``step``: reference window, condensing, update, solve, result) and,
interleaved with them, through a bare ``piqp.DenseSolver`` set up once with the MPC's settings,
whose timed part is only ``update(P, c, h_l, h_u)`` + ``solve()`` on data built beforehand.
Interleaving call by call puts both under the same machine noise, so their ratio is fair.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import piqp

from benchmarks.common import MpcCall, mpc_for, preset, summary
from uuv_dash.mpc import DEFAULT_SETTINGS, QpData
from uuv_dash.reference import make_reference

Array = np.ndarray
SIZES: tuple[tuple[int, int], ...] = ((10, 5), (20, 10), (30, 30))
"""(Np, Nc): the paper's horizon, then larger ones."""


@dataclass
class Case:
    """The QP sequence of one horizon, shared with the peers: the same data, in call order."""

    np: int
    nc: int
    qps: list[QpData]
    x_ref: list[Array]
    """PIQP's solution of each QP (what every peer must reproduce)."""
    q: Array
    """(4,) state weight Q's diagonal (the same in every preset)."""
    r: Array
    """(4,) increment weight R's diagonal."""
    step: Callable[[int], Any]
    """Our whole MPC step on the i-th recorded state (for timing peers interleaved with it)."""
    bare: Callable[[int], Any]
    """PIQP's bare update + solve of the i-th QP."""


class BareSolver:
    """PIQP's DenseSolver with the MPC's settings; ``solve`` is what the floor measures."""

    def __init__(self, first: QpData) -> None:
        self.solver = piqp.DenseSolver()
        for name, value in DEFAULT_SETTINGS.items():
            setattr(self.solver.settings, name, value)
        # P.T: the Fortran-ordered view the MPC hands over, so PIQP copies exactly as there.
        self.solver.setup(P=first.P.T, c=first.c, G=first.G, h_l=first.h_l, h_u=first.h_u,
                          x_l=first.x_l, x_u=first.x_u)

    def solve(self, data: tuple[Array, Array, Array, Array]) -> Any:
        """Update P, c, h_l, h_u and solve; returns PIQP's status."""
        P, c, h_l, h_u = data
        self.solver.update(P=P, c=c, h_l=h_l, h_u=h_u)
        return self.solver.solve()


def run(calls: Sequence[MpcCall], reps: int, sizes: Sequence[tuple[int, int]] = SIZES,
        ) -> tuple[list[dict[str, Any]], list[Case]]:
    """The ``mpc_step`` table (one row per size) and the QP sequences for the peers."""
    rows, cases = [], []
    for np_, nc in sizes:
        row, case = _one_size(calls, reps, np_, nc)
        rows.append(row)
        cases.append(case)
    return rows, cases


def _one_size(calls: Sequence[MpcCall], reps: int, np_: int, nc: int,
              ) -> tuple[dict[str, Any], Case]:
    names = sorted({c.preset for c in calls})
    cfgs = {name: preset(name) for name in names}
    refs = {name: make_reference(cfg.reference) for name, cfg in cfgs.items()}
    builder = {name: mpc_for(cfg, np_, nc) for name, cfg in cfgs.items()}
    mpcs = {name: mpc_for(cfg, np_, nc) for name, cfg in cfgs.items()}
    qps = [builder[c.preset].build_qp(c.t, c.eta, c.nu_prev, refs[c.preset]) for c in calls]
    data = [(qp.P.T, qp.c, qp.h_l, qp.h_u) for qp in qps]
    first = {}
    for c, qp in zip(calls, qps, strict=True):
        first.setdefault(c.preset, qp)
    bare = {name: BareSolver(first[name]) for name in names}

    # Untimed pass: warms caches and gives the reference solutions and the step's own plans.
    x_ref, dev = [], 0.0
    for c, qp_data in zip(calls, data, strict=True):
        if bare[c.preset].solve(qp_data) != piqp.PIQP_SOLVED:
            raise RuntimeError(f"PIQP did not solve the {c.preset} QP at t = {c.t:.1f} s")
        x = np.array(bare[c.preset].solver.result.x)
        x_ref.append(x)
        plan = mpcs[c.preset].step(c.t, c.eta, c.nu_prev, refs[c.preset]).plan_dnu
        dev = max(dev, float(np.max(np.abs(plan.ravel() - x))))

    step_s, bare_s, piqp_own_s, build_s, iters = [], [], [], [], []
    gc.collect()
    for rep in range(reps):
        for i, (c, qp_data) in enumerate(zip(calls, data, strict=True)):
            mpc, ref, solver = mpcs[c.preset], refs[c.preset], bare[c.preset]
            # Alternate which goes first so neither always runs on a cache the other warmed.
            for which in ((0, 1) if (i + rep) % 2 == 0 else (1, 0)):
                if which == 0:
                    t0 = time.perf_counter()
                    res = mpc.step(c.t, c.eta, c.nu_prev, ref)
                    step_s.append(time.perf_counter() - t0)
                    piqp_own_s.append(res.solve_time_s)
                    iters.append(res.iterations)
                else:
                    t0 = time.perf_counter()
                    solver.solve(qp_data)
                    bare_s.append(time.perf_counter() - t0)
            if rep == 0:  # condensing alone, for the breakdown (not part of the ratio)
                t0 = time.perf_counter()
                mpc.build_qp(c.t, c.eta, c.nu_prev, ref)
                build_s.append(time.perf_counter() - t0)
    step, floor = summary(step_s), summary(bare_s)
    row = {
        "np": np_, "nc": nc, "variables": 4 * nc, "calls": len(calls), "reps": reps,
        "step_median_ms": step["median_ms"], "step_p95_ms": step["p95_ms"],
        "bare_median_ms": floor["median_ms"], "bare_p95_ms": floor["p95_ms"],
        "piqp_solve_time_median_ms": summary(piqp_own_s)["median_ms"],
        "build_median_ms": summary(build_s)["median_ms"],
        "ratio_median": step["median_ms"] / floor["median_ms"],
        "ratio_p95": step["p95_ms"] / floor["p95_ms"],
        "iterations_median": float(np.median(iters)),
        "step_vs_bare_max_abs_dev": dev,
    }
    cfg0 = cfgs[names[0]].mpc
    def our_step(i: int) -> Any:
        c = calls[i]
        return mpcs[c.preset].step(c.t, c.eta, c.nu_prev, refs[c.preset])

    def bare_solve(i: int) -> Any:
        return bare[calls[i].preset].solve(data[i])

    case = Case(np_, nc, qps, x_ref, np.asarray(cfg0.q, dtype=float),
                np.asarray(cfg0.r, dtype=float), our_step, bare_solve)
    if any((cfgs[n].mpc.q, cfgs[n].mpc.r) != (cfg0.q, cfg0.r) for n in names):
        raise ValueError("the peers assume one Q and R for every preset")
    return row, case


COLUMNS = [("np", "Np"), ("nc", "Nc"), ("variables", "vars"), ("calls", "QPs"),
           ("step_median_ms", "step median ms"), ("step_p95_ms", "step p95 ms"),
           ("bare_median_ms", "bare PIQP median ms"), ("bare_p95_ms", "bare p95 ms"),
           ("ratio_median", "step / bare (median)"), ("ratio_p95", "step / bare (p95)"),
           ("build_median_ms", "condense ms"), ("iterations_median", "PIQP iters")]
