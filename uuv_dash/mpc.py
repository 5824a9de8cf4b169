"""Kinematic MPC on velocity increments (paper eqs. 8-19), an LTV QP solved by PIQP's DenseSolver.

Error model (eqs. 5-9, Jacobian corrected as in ``docs/paper.md``): with eta_err = eta - eta_d
(psi wrapped by ``ssa`` at k = 0 only) and f(eta, nu) = J(psi) nu linearised about the reference
window (eta_d(k), nu_d(k)), k = 0..Np-1, forward Euler with period T gives

    eta_err(k+1) = A_k eta_err(k) + B_k (nu_c(k) - nu_d(k)),   B_k = T J(psi_d(k)),
    A_k = I + T df/deta,  df/deta[0,3] = -u_d sin psi_d - v_d cos psi_d  (= -y_d_dot),
                          df/deta[1,3] =  u_d cos psi_d - v_d sin psi_d  (= +x_d_dot).

Augmented model (eqs. 14-16, on the ABSOLUTE command so the rate limit acts on nu_c itself):
xi(k) = [eta_err(k); nu_c(k-1)] (8,), xi(k+1) = A~_k xi(k) + B~_k dnu(k) + w_k with
A~ = [[A, B], [0, I]], B~ = [[B], [I]], w_k = [-B_k nu_d(k); 0]. The free increments are
dnu(0..Nc-1) (x, 4 Nc); after Nc the command is held. Condensed (eq. 17):
Y = Psi xi0 + Theta x + offset, Y the stacked eta_err(1..Np) (4 Np,).

Because A_k - I has only the entries [0,3] and [1,3] and the psi error is a pure integrator, any
product of A_k is I + (sum of those entries) e_psi^T. Every varying entry of [Theta | Psi | offset]
is therefore a combination of at most four entries of ten cumulative sums over the window
(``_prediction_map``): condensing is two cumsums, one gather and one scatter, with no loop.

Cost (eq. 11, indices corrected): sum_{k=1..Np} eta_err(k)' Q eta_err(k) + sum_{k=0..Nc-1}
dnu(k)' R dnu(k), i.e. the QP (eqs. 18-19) min 1/2 x'Px + c'x with P = 2 (Theta' Qbar Theta + Rbar),
c = 2 Theta' Qbar (Psi xi0 + offset), increments as box bounds dnu_min <= x <= dnu_max (eq. 13) and
the absolute commands nu_c(k) = nu_prev + sum_{j<=k} dnu(j) as two-sided rows h_l <= G x <= h_u,
G = kron(tril(ones(Nc)), I4) (eqs. 12, 19).

Feasibility: a previous command outside (newly tightened) limits would make eq. 12 infeasible.
Instead of a slack variable, row k's bounds are widened to what the rate limit can reach,
"ramp back at the allowed rate": upper max(nu_max, nu_prev + (k+1) dnu_min), lower
min(nu_min, nu_prev + (k+1) dnu_max). The QP is then always feasible and the command returns at
the full allowed rate; inside the limits the rows are exactly eq. 12.

PIQP's interior point meets bounds to about its tolerance, so the applied increment is clipped
into the exact box and ramp bounds (a change of ~1e-9). A failed solve (status, exception,
non-finite data) never raises: the previous plan shifted by one sample ("fallback-shift") or a
hold ("fallback-hold") is projected into the bounds and applied, and ``failures`` counts it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import piqp

from uuv_dash.config import LimitsConfig, MpcConfig
from uuv_dash.reference import Reference

Array = np.ndarray
ACTIVE_TOL = 1e-7
"""A bound counts as active within this distance (m/s, rad/s)."""
DEFAULT_SETTINGS: dict[str, Any] = {"compute_timings": True, "verbose": False,
                                    "eps_abs": 1e-8, "eps_rel": 1e-9,
                                    # the QP's scaling barely changes between steps: ~10 % faster
                                    "preconditioner_reuse_on_update": True}
_CH = 10
"""Cumulative-sum channels, sums over j < m of: 0 cos psi_d, 1 sin psi_d, 2 -y_d_dot, 3 x_d_dot,
4 j (-y_d_dot), 5 j x_d_dot, 6 z_d_dot, 7 psi_d_dot, 8 (-y_d_dot) S7(j), 9 x_d_dot S7(j)."""
_PHASE = np.array([0.0, 0.5 * math.pi])  # cos(psi - pi/2) = sin(psi): both in one ufunc call
_RATE_COLUMNS = np.array([1, 0, 1, 0, 2, 3])
"""eta_d_dot's columns behind channels 2-7 (y_dot, x_dot, y_dot, x_dot, z_dot, psi_dot)."""
_ONE = np.ones(1)


def _frozen(a: Array) -> Array:
    """``a`` made read-only: arrays shared by every QpData must not be changed by a caller."""
    a.setflags(write=False)
    return a


def jacobians(psi_d: Array, nu_d: Array, T: float) -> tuple[Array, Array]:
    """A_k = I + T df/deta and B_k = T J(psi_d(k)) (eq. 9, corrected), shapes (n, 4, 4) for
    psi_d (n,) and nu_d (n, 4). The reference for tests; ``step`` uses the cumulative form."""
    c, s = np.cos(psi_d), np.sin(psi_d)
    A = np.tile(np.eye(4), (len(psi_d), 1, 1))
    A[:, 0, 3] = T * (-nu_d[:, 0] * s - nu_d[:, 1] * c)
    A[:, 1, 3] = T * (nu_d[:, 0] * c - nu_d[:, 1] * s)
    B = np.tile(T * np.eye(4), (len(psi_d), 1, 1))
    B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1] = T * c, -T * s, T * s, T * c
    return A, B


def _prediction_map(N: int, nc: int, T: float) -> tuple[Array, Array, Array, Array]:
    """The prediction matrices as one flat buffer: Theta (4 Np, 4 Nc) then [Psi | offset]
    (4 Np, 9), both C-ordered. Returns its constant part and the gather plan
    buf[pos] = sum_t coef[:, t] * cum.flat[idx[:, t]] for the reference-dependent entries."""
    n, T2 = 4 * nc, T * T
    buf = np.zeros(4 * N * (n + 9))
    pos: list[Array] = []
    idx: list[Array] = []
    coef: list[Array] = []

    def at(k: Array, row: int, col: Array) -> Array:  # flat index of M[4 (k-1) + row, col]
        r = 4 * (k - 1) + row
        return np.where(col < n, r * n + col, 4 * N * n + r * 9 + col - n)

    def add(k: Array, row: int, col: Array, terms: list[tuple[Array, int, Any]]) -> None:
        pos.append(at(k, row, col))
        ii, cc = np.zeros((len(k), 4), dtype=np.intp), np.zeros((len(k), 4))
        for t, (m, ch, w) in enumerate(terms):  # padding terms read cum[0, 0] = 0 with weight 0
            ii[:, t], cc[:, t] = m * _CH + ch, w
        idx.append(ii)
        coef.append(cc)

    kk, ii = np.nonzero(np.arange(1, N + 1)[:, None] > np.arange(nc)[None, :])
    ks, zero = np.arange(1, N + 1), np.zeros(N, dtype=np.intp)
    # Theta (increment i acts on eta_err(k) for k > i) and Psi's nu_prev block (acts like i = 0).
    for k, i, base in ((kk + 1, ii, 4 * ii), (ks, zero, n + 4 + zero)):
        buf[at(k, 2, base + 2)] = buf[at(k, 3, base + 3)] = T * (k - i)
        add(k, 0, base, [(k, 0, T), (i, 0, -T)])  # sum_{j=i}^{k-1} T J(psi_d(j)) ...
        add(k, 1, base + 1, [(k, 0, T), (i, 0, -T)])
        add(k, 1, base, [(k, 1, T), (i, 1, -T)])
        add(k, 0, base + 1, [(k, 1, -T), (i, 1, T)])
        # ... and the yaw increment: heading error T (m - i) at step m, integrated by A_m[0:2, 3].
        for row, ch in ((0, 2), (1, 3)):
            add(k, row, base + 3, [(k, ch + 2, T2), (i + 1, ch + 2, -T2), (k, ch, -T2 * i),
                                   (i + 1, ch, T2 * i)])
    for r in range(4):  # Psi's eta_err(0) block: Phi(k, 0) = I + (sum A_j[0:2, 3]) e_psi^T
        buf[at(ks, r, n + r + zero)] = 1.0
    add(ks, 0, n + 3 + zero, [(ks, 2, T)])
    add(ks, 1, n + 3 + zero, [(ks, 3, T)])
    # offset: the response to -nu_d from zero error and zero command (the w_k terms).
    add(ks, 0, n + 8 + zero, [(ks, 8, -T2), (ks, 3, -T)])
    add(ks, 1, n + 8 + zero, [(ks, 9, -T2), (ks, 2, T)])
    add(ks, 2, n + 8 + zero, [(ks, 6, -T)])
    add(ks, 3, n + 8 + zero, [(ks, 7, -T)])
    return buf, np.concatenate(pos), np.concatenate(idx), np.concatenate(coef)


@dataclass(frozen=True)
class QpData:
    """The condensed QP of one step: min 1/2 x'Px + c'x, x_l <= x <= x_u, h_l <= G x <= h_u.

    Prediction: stacked eta_err(1..Np) = Psi @ xi0 + Theta @ x + offset, with shapes P (n, n),
    c, x_l, x_u, h_l, h_u (n,), G (n, n), n = 4 Nc; Psi (4 Np, 8), Theta (4 Np, n), offset (4 Np,),
    xi0 = [eta_err(0); nu_prev] (8,), eta_d the reference window (Np + 1, 4).
    """

    P: Array
    c: Array
    x_l: Array
    x_u: Array
    G: Array
    h_l: Array
    h_u: Array
    Psi: Array
    Theta: Array
    offset: Array
    xi0: Array
    eta_d: Array


@dataclass(frozen=True)
class MpcResult:
    """One MPC step. Velocities in m/s and rad/s, order (u, v, w, r)."""

    nu_cmd: Array
    """(4,) absolute command for this period, nu_prev + dnu."""
    dnu: Array
    """(4,) increment applied."""
    plan_dnu: Array
    """(Nc, 4) planned increments (row 0 = dnu)."""
    predicted_eta: Array
    """(Np + 1, 4) predicted earth-frame pose eta_d(k) + eta_err(k); row 0 is the current pose."""
    active_nu: Array
    """(Nc, 4) bool: the absolute (ramp) bound of horizon step k is active."""
    active_dnu: Array
    """(Nc, 4) bool: the increment bound is active."""
    status: str
    """"solved", "fallback-shift" or "fallback-hold"."""
    solver_status: str
    """PIQP's status name, or "non-finite-data", "non-finite-solution", "bad-shape", "exception:..."
    when the failure happened around it."""
    iterations: int
    solve_time_s: float
    """PIQP's own solve time (info.solve_time), 0 if it was not called."""
    step_time_s: float
    """Wall time of the whole step (reference, condensing, update, solve, result)."""


class KinematicMpc:
    """Receding-horizon kinematic controller; one PIQP solver set up once per (Np, Nc).

    ``solver_factory`` (default ``piqp.DenseSolver``) and ``solver_options`` (PIQP settings, e.g.
    ``{"max_iter": 1}``) exist so tests can force failures; both apply at every (re)build.
    """

    def __init__(self, mpc: MpcConfig, limits: LimitsConfig, *,
                 solver_factory: Callable[[], Any] | None = None,
                 solver_options: Mapping[str, Any] | None = None) -> None:
        self._factory = solver_factory or piqp.DenseSolver
        self._options = {**DEFAULT_SETTINGS, **(solver_options or {})}
        self.failures = 0
        self.rebuilds = 0
        self.solver: Any = None
        self._plan: Array | None = None
        self._shape: tuple[int, int] = (-1, -1)
        self._T = -1.0
        self.configure(mpc, limits)
        self.rebuilds = 0  # the first build is not a rebuild

    # -- configuration -----------------------------------------------------------------------

    def configure(self, mpc: MpcConfig, limits: LimitsConfig) -> bool:
        """Adopt new settings. Returns True if Np or Nc changed, so the solver is rebuilt (set up
        afresh at the next step); weights, limits and T are updates of the same solver."""
        N, nc = mpc.np, mpc.nc
        rebuild = (N, nc) != self._shape
        if rebuild:
            self.rebuilds += 1
            self.solver = None  # created and set up at the next step, with that step's data
            self._G = _frozen(np.asfortranarray(np.kron(np.tril(np.ones((nc, nc))), np.eye(4))))
            # Per sample j: eta_d_dot (4,) -> (-y_dot, x_dot, -j y_dot, j x_dot, z_dot, psi_dot),
            # channels 2-7: a gather of eta_d_dot's columns times these weights.
            j = np.arange(N, dtype=float)
            self._rate_weight = np.column_stack([-np.ones(N), np.ones(N), -j, j, np.ones(N),
                                                 np.ones(N)])
            if self._plan is not None:  # keep the old plan for a shift, resized to Nc
                old = self._plan[:nc]
                self._plan = np.vstack([old, np.zeros((nc - len(old), 4))])
        if rebuild or mpc.sample_time != self._T:
            self._map = _prediction_map(N, nc, mpc.sample_time)
            self._offsets = mpc.sample_time * np.arange(N + 1)  # the horizon's sample times - t
        self._shape, self._T = (N, nc), mpc.sample_time
        self.cfg, self.limits = mpc, limits
        self._qbar2 = np.tile(2.0 * np.asarray(mpc.q, dtype=float), N)
        self._rbar2 = np.diag(np.tile(2.0 * np.asarray(mpc.r, dtype=float), nc))
        self._nu_limits = np.array([limits.nu_max, limits.nu_min], dtype=float)
        self._dnu_min, self._dnu_max = np.array(limits.dnu_min), np.array(limits.dnu_max)
        self._ones = np.ones(4 * nc)
        self._x_l = _frozen(np.tile(self._dnu_min, nc))
        self._x_u = _frozen(np.tile(self._dnu_max, nc))
        kk = np.arange(1.0, nc + 1)[:, None]
        self._ramp_dn, self._ramp_up = kk * self._dnu_min, kk * self._dnu_max
        self._limits_dirty = True
        return rebuild

    def reset(self) -> None:
        """Forget the previous plan (a new run). ``failures`` and ``rebuilds`` are kept: they count
        over the controller's lifetime (a run's own count is the difference of two reads)."""
        self._plan = None

    # -- condensing --------------------------------------------------------------------------

    def build_qp(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> QpData:
        """The condensed QP at time ``t`` (s) for pose ``eta`` (4,) and last command (4,)."""
        P, c, h_l, h_u, theta, rest, z, eta_d, _ = self._build(t, eta, nu_prev, reference)
        return QpData(P, c, self._x_l, self._x_u, self._G, h_l, h_u, rest[:, :8], theta,
                      rest[:, 8], z[:8], eta_d)

    def _build(self, t: float, eta: Array, nu_prev: Array, reference: Reference,
               ) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array, Array]:
        """(P, c, h_l, h_u, Theta, [Psi | offset], [xi0; 1], eta_d, free response (4 Np,)).

        A plain tuple, not a QpData: ``step`` runs at the solver's own speed, where building a
        dataclass and every numpy call more is a measurable share (docs/performance.md).
        """
        N, n = self._shape[0], 4 * self._shape[1]
        eta, nu_prev = np.asarray(eta, dtype=float), np.asarray(nu_prev, dtype=float)
        if eta.shape != (4,) or nu_prev.shape != (4,):
            raise ValueError(f"eta and nu_prev must have shape (4,), got {eta.shape}, "
                             f"{nu_prev.shape}")
        # J(psi_d) nu_d = eta_d_dot, so A_k and w_k use the earth-frame rate directly.
        eta_d, rate = reference.sample(t + self._offsets)
        src = np.empty((N, 8))  # channels 0-7 per sample, see _CH
        np.cos(eta_d[:N, 3:4] - _PHASE, out=src[:, 0:2])  # cos psi_d, sin psi_d
        np.multiply(rate[:N, _RATE_COLUMNS], self._rate_weight, out=src[:, 2:])
        cum = np.zeros((N + 1, _CH))
        # add.accumulate is cumsum without its wrapper, a few microseconds less at these sizes
        np.add.accumulate(src, axis=0, out=cum[1:, :8])
        np.add.accumulate(src[:, 2:4] * cum[:N, 7:8], axis=0, out=cum[1:, 8:])
        buf0, pos, idx, coef = self._map
        buf = buf0.copy()
        buf[pos] = np.einsum("ij,ij->i", cum.ravel()[idx], coef)
        theta, rest = buf[:4 * N * n].reshape(4 * N, n), buf[4 * N * n:].reshape(4 * N, 9)
        z = np.concatenate((eta - eta_d[0], nu_prev, _ONE))  # [xi0; 1]
        z[3] = (z[3] + math.pi) % (2.0 * math.pi) - math.pi  # vehicle.ssa, scalar form
        w2 = self._qbar2[:, None] * theta
        P = theta.T @ w2 + self._rbar2
        y_free = rest @ z
        room = self._nu_limits - nu_prev  # (nu_max - nu_prev, nu_min - nu_prev)
        h_u = np.maximum(room[0], self._ramp_dn).ravel()
        h_l = np.minimum(room[1], self._ramp_up).ravel()
        return P, w2.T @ y_free, h_l, h_u, theta, rest, z, eta_d, y_free

    # -- stepping ----------------------------------------------------------------------------

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> MpcResult:
        """One period: ``eta`` (4,) measured pose (m, rad) at ``t`` (s), ``nu_prev`` (4,) the last
        period's command (m/s, rad/s). Never raises on a solver failure (see module docstring)."""
        start = time.perf_counter()
        P, c, h_l, h_u, theta, _, z, eta_d, y_free = self._build(t, eta, nu_prev, reference)
        nu_prev = z[4:8]
        x, solver_status, iters, solve_time = self._solve(P, c, h_l, h_u)
        nc = self._shape[1]
        lo, hi = h_l.reshape(nc, 4), h_u.reshape(nc, 4)  # ramp bounds relative to nu_prev
        if x is not None:
            status, plan = "solved", x.reshape(nc, 4)
            # Interior-point solutions meet bounds to ~eps: make the applied one exact.
            row = plan[0]
            np.maximum(row, np.maximum(lo[0], self._dnu_min), out=row)
            np.minimum(row, np.minimum(hi[0], self._dnu_max), out=row)
        else:
            self.failures += 1
            status = "fallback-hold" if self._plan is None else "fallback-shift"
            plan = np.zeros((nc, 4)) if self._plan is None else np.vstack(
                [self._plan[1:], np.zeros((1, 4))])
            self._project(plan, lo, hi)
        plan.setflags(write=False)  # shared by the result and the next fallback shift
        self._plan = plan
        dnu = plan[0].copy()
        y = y_free + theta @ plan.ravel()
        predicted = eta_d + np.concatenate((z[:4], y)).reshape(-1, 4)
        cum = np.add.accumulate(plan, axis=0)  # nu_c(k) - nu_prev
        active_nu = np.minimum(hi - cum, cum - lo) <= ACTIVE_TOL
        active_dnu = np.minimum(self._dnu_max - plan, plan - self._dnu_min) <= ACTIVE_TOL
        return MpcResult(nu_prev + dnu, dnu, plan, predicted, active_nu, active_dnu, status,
                         solver_status, iters, solve_time, time.perf_counter() - start)

    def _project(self, plan: Array, lo: Array, hi: Array) -> None:
        """Make a fallback plan (Nc, 4) feasible in place, step by step: each increment into the
        box and into the ramp bounds given the command so far (always a non-empty interval)."""
        cum = np.zeros(4)
        for k in range(len(plan)):
            plan[k] = np.clip(plan[k], np.maximum(self._dnu_min, lo[k] - cum),
                              np.minimum(self._dnu_max, hi[k] - cum))
            cum = cum + plan[k]

    def _solve(self, P: Array, c: Array, h_l: Array, h_u: Array,
               ) -> tuple[Array | None, str, int, float]:
        """(x or None on failure, status name, iterations, PIQP solve time in s)."""
        n = 4 * self._shape[1]
        # PIQP neither raises on wrong shapes nor rejects NaN reliably: check here first.
        if (P.shape, c.shape, h_l.shape, h_u.shape) != ((n, n), (n,), (n,), (n,)):
            return None, "bad-shape", 0, 0.0
        # A NaN or inf anywhere in Theta or the free response reaches c (0 * nan is nan), and
        # one in the sum makes it non-finite; P is finite when Theta is.
        # (The sums as dot products with ones: a third of the cost of .sum() at these sizes.)
        if not math.isfinite(self._ones @ c + self._ones @ h_l + self._ones @ h_u):
            return None, "non-finite-data", 0, 0.0
        # P is symmetric up to rounding; its transpose is the Fortran-ordered view PIQP takes
        # without a copy (PIQP reads the upper triangle).
        P = P.T
        x_l, x_u, G = self._x_l, self._x_u, self._G
        try:
            if self.solver is None:
                solver = self._factory()
                for name, value in self._options.items():
                    setattr(solver.settings, name, value)
                solver.setup(P=P, c=c, G=G, h_l=h_l, h_u=h_u, x_l=x_l, x_u=x_u)
                self.solver = solver
            elif self._limits_dirty:
                self.solver.update(P=P, c=c, h_l=h_l, h_u=h_u, x_l=x_l, x_u=x_u)
            else:
                self.solver.update(P=P, c=c, h_l=h_l, h_u=h_u)
            self._limits_dirty = False
            status = self.solver.solve()
            result = self.solver.result
            info = result.info
            name = str(getattr(status, "name", status))
            iters, solve_time = int(info.iter), float(info.solve_time)
            if status != piqp.PIQP_SOLVED:
                return None, name, iters, solve_time
            x = np.array(result.x, dtype=float)  # a view PIQP overwrites on the next solve
        except Exception as err:  # a solver error must not stop the loop
            self.solver = None  # start from a fresh setup next step
            return None, f"exception: {type(err).__name__}: {err}", 0, 0.0
        if x.shape != (n,) or not math.isfinite(self._ones @ x):
            return None, "non-finite-solution", iters, solve_time
        return x, name, iters, solve_time
