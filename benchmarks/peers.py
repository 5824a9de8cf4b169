"""The same condensed QP sequence through other solvers and modelling layers.

Every peer is set up once per horizon (untimed, like our solver) and then, for each QP of the
sequence in call order, timed over what a user of that tool pays per MPC step: handing over the
new data and solving (cvxpy: parameter values + ``solve`` with warm start; OSQP: ``update`` +
``solve`` with warm start; CasADi: one call of the solver function). Our whole MPC step and
PIQP's bare solve of the same QPs are timed beside each peer, in turns of ``BLOCK`` consecutive
QPs, so that the ratios compare times taken under the same machine noise: a ratio to the
``mpc_step`` table's median, measured minutes earlier, moved by 2x between runs on a shared
machine. Turns of one call each would not be fair either: a large peer (cvxpy, CasADi) evicts
the caches between two of our calls, and ours, small, hardly evicts its caches; our step took
2.5x its tight-loop time that way, the bare PIQP solve 1.2x. In blocks, each is timed in its
own warm loop, as a user of that tool would run it. Each solution is checked
against PIQP's (``allclose`` with rtol = atol = 1e-5); tolerances below are the loosest that
pass with margin on these sequences, so that no peer is slowed down by needless accuracy.

A peer whose package is missing is reported as skipped with the reason.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import os
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, ClassVar

import numpy as np

from benchmarks.common import summary
from benchmarks.mpc_step import Case
from uuv_dash.mpc import QpData

Array = np.ndarray
TOL = 1e-5
"""Required agreement with PIQP's solution: |x - x_ref| <= TOL + TOL |x_ref| elementwise."""
BLOCK = 25
"""QPs per turn when a peer, our step and the bare solve are timed in turns."""


@contextlib.contextmanager
def _quiet_fd() -> Iterator[None]:
    """Silence C-level stdout (qpOASES's banner, OSQP's polishing notes) while setting up."""
    try:
        fd = os.dup(1)
    except OSError:  # no real stdout (e.g. captured by a test runner): nothing to silence
        yield
        return
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(fd, 1)
            os.close(fd)


class Peer:
    """One way of solving the sequence. ``setup`` is untimed, ``solve`` is what is timed."""

    name = ""
    module = ""
    """Import name of the package it needs (missing: skipped)."""
    settings = ""
    """The accuracy settings used, for the table."""

    def setup(self, case: Case) -> None:
        raise NotImplementedError

    def solve(self, qp: QpData) -> Array:
        raise NotImplementedError


class CvxpyOsqp(Peer):
    """cvxpy with Parameters (compiled once, DPP) and OSQP, warm-started.

    cvxpy accepts a parametrised quadratic only as a sum of squares, so the cost is written the
    way an MPC is written in cvxpy: ||sqrt(Q) (Theta x + y_free)||^2 + ||sqrt(R) x||^2, whose
    Hessian and gradient are exactly our P and c (the constant term does not move x).
    """

    name = "cvxpy + OSQP"
    module = "cvxpy"
    settings = "eps_abs = eps_rel = 1e-5, no polish"
    options: ClassVar[dict[str, Any]] = {"eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 100_000,
                                         "polish": False}

    def setup(self, case: Case) -> None:
        import cvxpy as cp

        qp = case.qps[0]
        n, m = qp.P.shape[0], qp.Theta.shape[0]
        self.wq = np.sqrt(np.tile(case.q, case.np))
        wr = np.sqrt(np.tile(case.r, case.nc))
        self.x = cp.Variable(n)
        self.M, self.b = cp.Parameter((m, n)), cp.Parameter(m)
        self.x_l, self.x_u = cp.Parameter(n), cp.Parameter(n)
        self.h_l, self.h_u = cp.Parameter(n), cp.Parameter(n)
        Gx = qp.G @ self.x
        self.prob = cp.Problem(
            cp.Minimize(cp.sum_squares(self.M @ self.x + self.b)
                        + cp.sum_squares(cp.multiply(wr, self.x))),
            [self.x >= self.x_l, self.x <= self.x_u, Gx >= self.h_l, Gx <= self.h_u])
        if not self.prob.is_dcp(dpp=True):
            raise RuntimeError("the cvxpy problem is not DPP: it would recompile every step")
        with _quiet_fd():
            self.solve(qp)  # the first solve compiles the problem: not part of a step

    def solve(self, qp: QpData) -> Array:
        self.M.value = self.wq[:, None] * qp.Theta
        self.b.value = self.wq * (qp.Psi @ qp.xi0 + qp.offset)
        self.x_l.value, self.x_u.value = qp.x_l, qp.x_u
        self.h_l.value, self.h_u.value = qp.h_l, qp.h_u
        self.prob.solve(solver="OSQP", warm_start=True, **self.options)
        if self.prob.status not in ("optimal", "optimal_inaccurate"):
            raise RuntimeError(f"cvxpy: {self.prob.status}")
        return np.asarray(self.x.value, dtype=float)


class Osqp(Peer):
    """OSQP's own interface, no modelling layer: sparse upper-triangular P, A = [I; G]."""

    name = "OSQP (direct)"
    module = "osqp"
    settings = "eps_abs = eps_rel = 1e-6, no polish"

    def setup(self, case: Case) -> None:
        import osqp
        import scipy.sparse as sp

        qp = case.qps[0]
        n = qp.P.shape[0]
        # A fixed dense pattern of P's upper triangle, column by column: an entry that happens
        # to be zero must stay in the pattern, or OSQP's update rejects the next P.
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))
        self.rows, self.cols = rows[order], cols[order]
        indptr = np.concatenate(([0], np.cumsum(np.bincount(self.cols, minlength=n))))
        P = sp.csc_matrix((qp.P[self.rows, self.cols], self.rows, indptr), shape=(n, n))
        A = sp.vstack([sp.eye(n), sp.csc_matrix(qp.G)], format="csc")
        self.solver = osqp.OSQP()
        with _quiet_fd():
            self.solver.setup(P=P, q=qp.c, A=A, l=np.concatenate((qp.x_l, qp.h_l)),
                              u=np.concatenate((qp.x_u, qp.h_u)), verbose=False,
                              eps_abs=1e-6, eps_rel=1e-6, max_iter=100_000, warm_starting=True,
                              **{_osqp_polish_name(): False})

    def solve(self, qp: QpData) -> Array:
        self.solver.update(Px=qp.P[self.rows, self.cols], q=qp.c,
                           l=np.concatenate((qp.x_l, qp.h_l)), u=np.concatenate((qp.x_u, qp.h_u)))
        res = self.solver.solve()
        status = str(res.info.status)
        if not status.startswith("solved"):
            raise RuntimeError(f"OSQP: {status}")
        return np.array(res.x, dtype=float)


def _osqp_polish_name() -> str:
    """OSQP 1.x renamed the setting ``polish`` to ``polishing``."""
    import osqp

    major = int(getattr(osqp, "__version__", "1").split(".")[0])
    return "polishing" if major >= 1 else "polish"


class _Casadi(Peer):
    """Common to the CasADi peers: G's true sparsity, data passed as CasADi DMs per call."""

    module = "casadi"

    def _sparsity(self, qp: QpData) -> Any:
        import casadi as ca
        import scipy.sparse as sp

        self.G = ca.DM(sp.csc_matrix(qp.G))
        return self.G.sparsity()


class CasadiNlpsolIpopt(_Casadi):
    """CasADi ``nlpsol`` with IPOPT: the QP as a parametric NLP (P, c as parameters, MX)."""

    name = "CasADi nlpsol + IPOPT"
    settings = "tol = 1e-8 (default), constant Hessian and Jacobians declared"

    def setup(self, case: Case) -> None:
        import casadi as ca

        qp = case.qps[0]
        n = qp.P.shape[0]
        x, P, c = ca.MX.sym("x", n), ca.MX.sym("P", n, n), ca.MX.sym("c", n)
        self._sparsity(qp)
        nlp = {"x": x, "p": ca.vertcat(ca.vec(P), c), "f": 0.5 * ca.dot(x, P @ x) + ca.dot(c, x),
               "g": self.G @ x}
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.tol": 1e-8, "ipopt.hessian_constant": "yes",
                "ipopt.jac_c_constant": "yes", "ipopt.jac_d_constant": "yes"}
        self.solver = ca.nlpsol("nlp", "ipopt", nlp, opts)

    def solve(self, qp: QpData) -> Array:
        # ca.vec is column-major, and so is P.T.ravel().
        sol = self.solver(p=np.concatenate((qp.P.T.ravel(), qp.c)), lbx=qp.x_l, ubx=qp.x_u,
                          lbg=qp.h_l, ubg=qp.h_u)
        if not self.solver.stats()["success"]:
            raise RuntimeError(f"IPOPT: {self.solver.stats()['return_status']}")
        return np.asarray(sol["x"], dtype=float).ravel()


class CasadiQpsol(_Casadi):
    """CasADi's QP interface (``conic``/``qpsol``) with a given plugin, P and G numeric."""

    plugin = ""
    options: ClassVar[dict[str, Any]] = {}

    def setup(self, case: Case) -> None:
        import casadi as ca

        qp = case.qps[0]
        n = qp.P.shape[0]
        sparsity = {"h": ca.Sparsity.dense(n, n), "a": self._sparsity(qp)}
        with _quiet_fd():
            self.solver = ca.conic("qp", self.plugin, sparsity, self.options)
            self.solve(qp)  # qpOASES prints its banner at the first solve

    def solve(self, qp: QpData) -> Array:
        sol = self.solver(h=qp.P, g=qp.c, a=self.G, lbx=qp.x_l, ubx=qp.x_u, lba=qp.h_l,
                          uba=qp.h_u)
        if not self.solver.stats()["success"]:
            raise RuntimeError(f"{self.name}: {self.solver.stats().get('return_status')}")
        return np.asarray(sol["x"], dtype=float).ravel()


class CasadiQpsolIpopt(CasadiQpsol):
    """``qpsol`` with IPOPT behind CasADi's nlpsol plugin."""

    name = "CasADi qpsol + IPOPT"
    settings = "tol = 1e-8 (default)"
    plugin = "nlpsol"
    options: ClassVar[dict[str, Any]] = {"nlpsol": "ipopt", "nlpsol_options": {
        "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8}}


class CasadiQpoases(CasadiQpsol):
    """``qpsol`` with qpOASES (active set, dense)."""

    name = "CasADi qpsol + qpOASES"
    settings = "defaults (active set: exact)"
    plugin = "qpoases"
    options: ClassVar[dict[str, Any]] = {"printLevel": "none", "error_on_fail": False}


PEERS: tuple[type[Peer], ...] = (CvxpyOsqp, Osqp, CasadiNlpsolIpopt, CasadiQpsolIpopt,
                                 CasadiQpoases)


def _missing(module: str) -> str | None:
    """Why ``module`` cannot be used, or None."""
    try:
        importlib.import_module(module)
    except ImportError as err:
        return f"{module} not installed ({err})"
    return None


def run(cases: Sequence[Case], reps: int,
        peers: Sequence[type[Peer]] = PEERS,
        log: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """The ``peers`` table: one row per (peer, horizon)."""
    rows = []
    for cls in peers:
        missing = _missing(cls.module)
        for case in cases:
            row: dict[str, Any] = {"peer": cls.name, "np": case.np, "nc": case.nc,
                                   "settings": cls.settings, "tolerance": TOL}
            if missing:
                rows.append({**row, "status": "skipped", "reason": missing})
                continue
            log(f"  {cls.name} at (Np, Nc) = ({case.np}, {case.nc})")
            try:
                row.update(_time_peer(cls(), case, reps))
            except Exception as err:  # a broken peer is a finding, not a crash of the run
                rows.append({**row, "status": "skipped",
                             "reason": f"failed: {type(err).__name__}: {err}"})
                continue
            row["ratio_to_our_step"] = row["median_ms"] / row["our_step_median_ms"]
            row["ratio_to_bare_piqp"] = row["median_ms"] / row["bare_median_ms"]
            rows.append(row)
    return rows


def _time_peer(peer: Peer, case: Case, reps: int) -> dict[str, Any]:
    peer.setup(case)
    times, ours, bare, max_abs, worst = [], [], [], 0.0, 0.0
    gc.collect()
    n = len(case.qps)
    for rep in range(reps):
        for b, start in enumerate(range(0, n, BLOCK)):
            block = range(start, min(start + BLOCK, n))
            # The peer, our step and the bare solve in turns, which one first rotating.
            for which in _ORDERS[(b + rep) % 3]:
                for i in block:
                    t0 = time.perf_counter()
                    if which == 0:
                        x = peer.solve(case.qps[i])
                    elif which == 1:
                        case.step(i)
                    else:
                        case.bare(i)
                    (times, ours, bare)[which].append(time.perf_counter() - t0)
                    if which == 0:
                        err = np.abs(x - case.x_ref[i])
                        max_abs = max(max_abs, float(err.max()))
                        # the share of the allowed TOL + TOL |x_ref| the worst element uses
                        worst = max(worst, float(np.max(err / (TOL + TOL * np.abs(case.x_ref[i])))))
    stats = summary(times)
    return {"status": "solved" if worst <= 1.0 else "inaccurate",
            "median_ms": stats["median_ms"], "p95_ms": stats["p95_ms"], "n": stats["n"],
            "our_step_median_ms": summary(ours)["median_ms"],
            "bare_median_ms": summary(bare)["median_ms"],
            "max_abs_dev": max_abs, "tolerance_used": worst}


_ORDERS = ((0, 1, 2), (1, 2, 0), (2, 0, 1))


COLUMNS = [("peer", "peer"), ("np", "Np"), ("nc", "Nc"), ("status", "status"),
           ("median_ms", "median ms"), ("p95_ms", "p95 ms"),
           ("our_step_median_ms", "our step ms"), ("bare_median_ms", "bare PIQP ms"),
           ("ratio_to_our_step", "peer / our step"), ("ratio_to_bare_piqp", "peer / bare PIQP"),
           ("max_abs_dev", "max abs(x - x_PIQP)")]
