"""Kinematic MPC on velocity increments (paper eqs. 8-19), an LTV QP solved by PIQP's DenseSolver.

Error model (eqs. 5-9, Jacobian corrected as in ``docs/paper.md``): with eta_err = eta - eta_d
(psi wrapped by ``ssa`` at k = 0 only) and f(eta, nu) = J(psi) nu linearised about the reference
window (eta_d(k), nu_d(k)), k = 0..Np-1, forward Euler with period T gives

    eta_err(k+1) = A_k eta_err(k) + B_k (nu_c(k) - nu_d(k)),   B_k = T J(psi_d(k)),
    A_k = I + T df/deta,  df/deta[0,3] = -u_d sin psi_d - v_d cos psi_d  (= -y_d_dot),
                          df/deta[1,3] =  u_d cos psi_d - v_d sin psi_d  (= +x_d_dot).

Augmented model (eqs. 14-16, on the ABSOLUTE command so the rate limit acts on nu_c itself):
xi(k) = [eta_err(k); nu_c(k-1)] (8,), xi(k+1) = A~_k xi(k) + B~_k dnu(k) + w_k with
A~ = [[A, B], [0, I]], B~ = [[B], [I]], w_k = [-B_k nu_d(k); 0]. The free increments are dnu(0..Nc-1)
(x, 4 Nc); after Nc the command is held. Condensed (eq. 17): Y = Psi xi0 + Theta x + offset, Y the
stacked eta_err(1..Np) (4 Np,).

Because A_k - I has only the entries [0,3] and [1,3], and the psi error is a pure integrator,
every product of A_k is I + (cumulative sum of those entries) e_psi^T: Theta, Psi and offset are
built from cumulative sums with no loop over the horizon.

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
into the exact box and ramp bounds (a change of at most ~1e-8). A failed solve (status, exception,
non-finite data) never raises: the previous plan shifted by one sample ("fallback-shift") or a
hold ("fallback-hold") is projected into the bounds and applied, and ``failures`` counts it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import piqp

from uuv_dash.config import LimitsConfig, MpcConfig
from uuv_dash.reference import Reference
from uuv_dash.vehicle import ssa

Array = np.ndarray
ACTIVE_TOL = 1e-7
"""A bound counts as active within this distance (m/s, rad/s)."""
DEFAULT_SETTINGS: dict[str, Any] = {"compute_timings": True, "verbose": False,
                                    "eps_abs": 1e-8, "eps_rel": 1e-9}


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
    iterations: int
    solve_time_s: float
    """PIQP's own solve time (info.solve_time)."""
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
        self.configure(mpc, limits)
        self.rebuilds = 0  # the first build is not a rebuild

    # -- configuration -----------------------------------------------------------------------

    def configure(self, mpc: MpcConfig, limits: LimitsConfig) -> bool:
        """Adopt new settings. Returns True if Np or Nc changed, so the solver is rebuilt (it is
        set up again at the next step); weights, limits and T are updates of the same solver."""
        N, nc = mpc.np, mpc.nc
        rebuild = (N, nc) != self._shape
        self.cfg, self.limits = mpc, limits
        self._T = T = mpc.sample_time
        if rebuild:
            self.rebuilds += 1
            self._shape = (N, nc)
            self.solver = None  # built at the next step, with that step's data (setup once)
            n = 4 * nc
            self._G = np.asfortranarray(np.kron(np.tril(np.ones((nc, nc))), np.eye(4)))
            k, i = np.arange(1, N + 1)[:, None], np.arange(nc)[None, :]
            self._mask = (k > i).astype(float)  # (Np, Nc): increment i acts on eta_err(k)
            self._steps = np.maximum(k - i, 0).astype(float)  # samples it has acted for
            self._psi0 = np.zeros((4 * N, 8))
            self._psi0.reshape(N, 4, 8)[:, np.arange(4), np.arange(4)] = 1.0
            if self._plan is not None:  # keep the old plan for a shift, resized to Nc
                old = self._plan[:nc]
                self._plan = np.vstack([old, np.zeros((nc - len(old), 4))])
        # z and psi rows of Theta do not depend on the reference: T * (samples acted).
        self._theta0 = np.zeros((4 * N, 4 * nc))
        t4 = self._theta0.reshape(N, 4, nc, 4)
        t4[:, 2, :, 2] = t4[:, 3, :, 3] = T * self._steps
        self._qbar2 = np.tile(2.0 * np.asarray(mpc.q, dtype=float), N)
        self._rbar2 = np.diag(np.tile(2.0 * np.asarray(mpc.r, dtype=float), nc))
        self._nu_min, self._nu_max = np.array(limits.nu_min), np.array(limits.nu_max)
        self._dnu_min, self._dnu_max = np.array(limits.dnu_min), np.array(limits.dnu_max)
        self._x_l, self._x_u = np.tile(self._dnu_min, nc), np.tile(self._dnu_max, nc)
        kk = np.arange(1.0, nc + 1)[:, None]
        self._ramp_dn, self._ramp_up = kk * self._dnu_min, kk * self._dnu_max
        self._limits_dirty = True
        return rebuild

    def reset(self) -> None:
        """Forget the previous plan (a new run). The failure and rebuild counts are kept: they
        describe the controller's lifetime, and a run's own count is a difference of two reads."""
        self._plan = None

    # -- condensing --------------------------------------------------------------------------

    def build_qp(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> QpData:
        """The condensed QP at time ``t`` (s) for pose ``eta`` (4,) and last command (4,)."""
        N, nc = self._shape
        T = self._T
        eta = np.asarray(eta, dtype=float).reshape(4)
        nu_prev = np.asarray(nu_prev, dtype=float).reshape(4)
        win = reference.horizon(t, T, N)
        eta_d, nu_d = win.eta, win.nu
        psi = eta_d[:N, 3]
        cp, sp = np.cos(psi), np.sin(psi)
        ud, vd = nu_d[:N, 0], nu_d[:N, 1]
        xdot, ydot = cp * ud - sp * vd, sp * ud + cp * vd  # earth-frame feed-forward rates
        # Cumulative sums with a leading zero: Cc, Cs of T cos/sin psi_d (the xy block of sum B_j)
        # and Ca of the A_k entries [0,3] = -T y_d_dot, [1,3] = T x_d_dot.
        acc = np.zeros((N + 1, 4))
        np.cumsum(np.column_stack([T * cp, T * sp, -T * ydot, T * xdot]), axis=0, out=acc[1:])
        cc, cs, ca = acc[:, 0], acc[:, 1], acc[:, 2:]
        cca = np.zeros((N + 2, 2))
        np.cumsum(ca, axis=0, out=cca[1:])
        mask = self._mask
        theta = self._theta0.copy()
        t4 = theta.reshape(N, 4, nc, 4)
        dc = (cc[1:, None] - cc[None, :nc]) * mask  # sum_{j=i}^{k-1} T cos psi_d(j)
        ds = (cs[1:, None] - cs[None, :nc]) * mask
        t4[:, 0, :, 0] = t4[:, 1, :, 1] = dc
        t4[:, 1, :, 0] = ds
        t4[:, 0, :, 1] = -ds
        # A yaw increment at i turns the heading error, which the A_k entries integrate into xy:
        # T sum_{j=i}^{k-1} (Ca[k] - Ca[j+1]) = T ((k-i) Ca[k] - (CCa[k+1] - CCa[i+1])).
        t4[:, 0:2, :, 3] = (T * (self._steps[:, :, None] * ca[1:, None, :]
                                 - (cca[2:, None, :] - cca[None, 1:nc + 1, :]))
                            * mask[:, :, None]).transpose(0, 2, 1)
        psi_m = self._psi0.copy()
        p4 = psi_m.reshape(N, 4, 8)
        p4[:, 0:2, 3] = ca[1:]  # Phi(k, 0) = I + Ca[k] e_psi^T
        p4[:, :, 4:] = t4[:, :, 0, :]  # nu_prev acts like the first increment
        # offset: the response to -nu_d from zero error and zero command (the w_k terms).
        off = np.zeros((N + 1, 4))
        np.cumsum(-T * nu_d[:N, 2:4], axis=0, out=off[1:, 2:4])
        np.cumsum(ca[1:] - ca[:-1] * 0 - ca[1:] + (acc[1:, 2:] - acc[:-1, 2:]) * 0, axis=0,
                  out=off[1:, 0:2]) if False else np.cumsum(
            (acc[1:, 2:] - acc[:-1, 2:]) * off[:N, 3:4] - T * np.column_stack([xdot, ydot]),
            axis=0, out=off[1:, 0:2])
        offset = off[1:].ravel()
        err0 = eta - eta_d[0]
        err0[3] = ssa(err0[3])
        xi0 = np.concatenate([err0, nu_prev])
        w2 = self._qbar2[:, None] * theta
        P = theta.T @ w2 + self._rbar2
        c = w2.T @ (psi_m @ xi0 + offset)
        h_u = np.maximum(self._nu_max - nu_prev, self._ramp_dn).ravel()
        h_l = np.minimum(self._nu_min - nu_prev, self._ramp_up).ravel()
        return QpData(P, c, self._x_l, self._x_u, self._G, h_l, h_u, psi_m, theta, offset, xi0,
                      eta_d)
