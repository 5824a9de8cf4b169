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
is therefore a difference of at most two pairs of ten running sums over the window (``_CH``):
condensing is those sums, the entries written out from them, and the products below, done by
one compiled kernel (``_condense``) into buffers owned by the controller.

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

from uuv_dash.activity import plan_activity
from uuv_dash.config import LimitsConfig, MpcConfig, RunConfig
from uuv_dash.controllers import OuterResult
from uuv_dash.jit import kernel
from uuv_dash.reference import Reference
from uuv_dash.vehicle import wrap_angle

Array = np.ndarray
ACTIVE_TOL = 1e-7
"""A bound counts as active within this distance (m/s, rad/s); ``uuv_dash.activity`` has the
same."""
DEFAULT_SETTINGS: dict[str, Any] = {"compute_timings": True, "verbose": False,
                                    "eps_abs": 1e-8, "eps_rel": 1e-9,
                                    # no Ruiz scaling: in SI units these QPs are well scaled
                                    # (the measurements: docs/performance.md)
                                    "preconditioner_iter": 0}
_CH = 10
"""Cumulative-sum channels, sums over j < m of: 0 cos psi_d, 1 sin psi_d, 2 -y_d_dot, 3 x_d_dot,
4 j (-y_d_dot), 5 j x_d_dot, 6 z_d_dot, 7 psi_d_dot, 8 (-y_d_dot) S7(j), 9 x_d_dot S7(j)."""
_SOLVED_NAME = str(getattr(piqp.PIQP_SOLVED, "name", piqp.PIQP_SOLVED))
GRID_TOL = 1e-9
"""A step time within this fraction of T of a multiple of T is on the controller's grid and
uses ``Reference.sample_grid``."""


def _frozen(a: Array) -> Array:
    """``a`` made read-only: arrays shared by every QpData must not be changed by a caller."""
    a.setflags(write=False)
    return a


@kernel
def _layout(N: int, n: int) -> tuple[int, int, int, int, int, int, int]:
    """Offsets in the controller's flat buffers, for Np = N and n = 4 Nc variables.

    ``work`` (written by ``_condense``): [Theta | Psi, offset] (4 N (n + 9)), z (9), y (4 N),
    P (n n), c, h_l, h_u (n each). Returns the offsets of z, y, P, c, h_l, h_u and the end.
    One flat buffer each (this and ``_consts_layout``) rather than many arrays: every array a
    kernel takes or returns has a dispatch cost (docs/performance.md).
    """
    o_z = 4 * N * (n + 9)
    o_y = o_z + 9
    o_P = o_y + 4 * N
    o_c = o_P + n * n
    return o_z, o_y, o_P, o_c, o_c + n, o_c + 2 * n, o_c + 3 * n


_CONSTS_FIXED = 17
"""Entries of ``consts`` that do not grow with the horizons: nu_max, nu_min, dnu_min, dnu_max
(4 each) and T."""


@kernel
def _consts_layout(N: int, n: int) -> tuple[int, int, int, int, int, int, int, int, int]:
    """Offsets in ``consts`` (set by ``configure``, in this order): 2 Qbar's diagonal (4 N),
    2 Rbar's (n), nu_max, nu_min (4 each), the ramp terms (k + 1) dnu_min and (k + 1) dnu_max
    (n each), dnu_min, dnu_max (4 each), T (1). Returns the offsets of Rbar, nu_max, nu_min,
    the two ramp terms, dnu_min, dnu_max, T and the end (4 N + 3 n + _CONSTS_FIXED)."""
    o_r = 4 * N
    o_max = o_r + n
    o_rdn = o_max + 8
    o_dmin = o_rdn + 2 * n
    return o_r, o_max, o_max + 4, o_rdn, o_rdn + n, o_dmin, o_dmin + 4, o_dmin + 8, o_dmin + 9


@kernel
def _increment_block(mat: Array, r: int, col: int, k: int, i: int, S: Array, T: float) -> None:
    """Write the 4x4 block by which increment i (held from step i on) moves eta_err(k), k > i,
    into ``mat[r:r + 4, col:col + 4]``, from the running sums S (``_condense``): the sum
    sum_{j=i}^{k-1} T J(psi_d(j)) and, for the yaw increment, the heading error T (m - i) it
    leaves at step m, which A_m[0:2, 3] integrates into x and y."""
    T2 = T * T
    dc, ds = T * (S[k, 0] - S[i, 0]), T * (S[k, 1] - S[i, 1])
    mat[r, col], mat[r, col + 1] = dc, -ds
    mat[r + 1, col], mat[r + 1, col + 1] = ds, dc
    mat[r + 2, col + 2] = mat[r + 3, col + 3] = T * (k - i)
    mat[r, col + 3] = T2 * (S[k, 4] - S[i + 1, 4]) - T2 * i * (S[k, 2] - S[i + 1, 2])
    mat[r + 1, col + 3] = T2 * (S[k, 5] - S[i + 1, 5]) - T2 * i * (S[k, 3] - S[i + 1, 3])


@kernel
def _condense(eta_d: Array, rate: Array, eta: Array, nu_prev: Array, consts: Array,
              work: Array) -> bool:
    """Condense the QP of one step into ``work`` (``_layout``); True if c, h_l, h_u are finite.

    In: the reference window eta_d, rate = eta_d_dot (Np + 1, 4) (rows 0..Np-1 used), the pose
    and last command (4,) and ``consts``. Out: Theta, [Psi | offset], z = [xi0; 1], the free
    response y = Psi xi0 + offset, P, c, h_l, h_u, as in the module docstring. ``work`` must
    be zero where Theta and [Psi | offset] are structurally zero (``configure`` clears it).
    """
    N = eta_d.shape[0] - 1
    rows = 4 * N
    n = (consts.shape[0] - rows - _CONSTS_FIXED) // 3  # the length _consts_layout gives
    o_z, o_y, o_P, o_c, o_hl, o_hu, _ = _layout(N, n)
    o_r, o_max, o_min, o_rdn, o_rup, o_dmin, _, o_T, _ = _consts_layout(N, n)
    qbar2, r2 = consts[:o_r], consts[o_r:o_max]
    nu_max, nu_min = consts[o_max:o_min], consts[o_min:o_rdn]
    ramp_dn, ramp_up = consts[o_rdn:o_rup], consts[o_rup:o_dmin]
    T = consts[o_T]
    T2 = T * T
    z, y = work[o_z:o_y], work[o_y:o_P]
    P, c = work[o_P:o_c].reshape(n, n), work[o_c:o_hl]
    h_l, h_u = work[o_hl:o_hu], work[o_hu:o_hu + n]
    S = np.zeros((N + 1, _CH))  # S[m, ch]: the channels of _CH summed over j < m
    for j in range(N):
        # J(psi_d) nu_d = eta_d_dot, so A_k and w_k use the earth-frame rate directly.
        y_dot, x_dot = rate[j, 1], rate[j, 0]
        src = (math.cos(eta_d[j, 3]), math.sin(eta_d[j, 3]), -y_dot, x_dot, -j * y_dot,
               j * x_dot, rate[j, 2], rate[j, 3])
        for ch in range(8):
            S[j + 1, ch] = S[j, ch] + src[ch]
        S[j + 1, 8] = S[j, 8] + src[2] * S[j, 7]
        S[j + 1, 9] = S[j, 9] + src[3] * S[j, 7]
    theta, rest = work[:rows * n].reshape(rows, n), work[rows * n:o_z].reshape(rows, 9)
    for k in range(1, N + 1):
        r = 4 * (k - 1)  # rows x, y, z, psi of eta_err(k)
        for i in range(min(k, n // 4)):  # Theta's block of increment i acts for k > i
            _increment_block(theta, r, 4 * i, k, i, S, T)
        _increment_block(rest, r, 4, k, 0, S, T)  # nu_prev acts like the increment i = 0
        # Psi's eta_err(0) block: Phi(k, 0) = I + (sum of A_j[0:2, 3]) e_psi^T.
        for d in range(4):
            rest[r + d, d] = 1.0
        rest[r, 3], rest[r + 1, 3] = T * S[k, 2], T * S[k, 3]
        # offset: the response to -nu_d from zero error and zero command (the w_k terms).
        rest[r, 8] = -T2 * S[k, 8] - T * S[k, 3]
        rest[r + 1, 8] = -T2 * S[k, 9] + T * S[k, 2]
        rest[r + 2, 8], rest[r + 3, 8] = -T * S[k, 6], -T * S[k, 7]
    for i in range(4):
        z[i], z[4 + i] = eta[i] - eta_d[0, i], nu_prev[i]
    z[8] = 1.0
    z[3] = wrap_angle(z[3])  # the heading error, as vehicle.ssa wraps it
    for r in range(rows):
        acc = 0.0
        for m in range(9):
            acc += rest[r, m] * z[m]
        y[r] = acc
    # P = Theta' 2 Qbar Theta + 2 Rbar and c = Theta' 2 Qbar y: one BLAS product rather than
    # loops that skip Theta's structural zeros (the faster of the two, docs/performance.md).
    W = np.empty((rows, n))
    for r in range(rows):
        for i in range(n):
            W[r, i] = qbar2[r] * theta[r, i]
    P[:, :] = np.dot(theta.T, W)
    c[:] = np.dot(W.T, y)
    finite = 0.0
    for i in range(n):
        di = i % 4
        for j in range(i + 1, n):  # exactly symmetric (BLAS may sum the two halves differently)
            P[j, i] = P[i, j]
        P[i, i] += r2[i]
        h_u[i] = max(nu_max[di] - nu_prev[di], ramp_dn[i])
        h_l[i] = min(nu_min[di] - nu_prev[di], ramp_up[i])
        finite += c[i] + h_u[i] + h_l[i]
    # A NaN or inf anywhere in Theta or y reaches c (0 * nan is nan); P is finite when Theta is.
    return math.isfinite(finite)


@kernel
def _finish(x: Array, clip: bool, work: Array, consts: Array, eta_d: Array,
            ) -> tuple[Array, Array, Array, Array, Array, Array, bool]:
    """The step's result from the increments ``x`` (4 Nc,) and the condensed ``work``, as fresh
    arrays: (plan (Nc, 4), dnu (4,), nu_cmd (4,), predicted eta (Np + 1, 4), active ramp bounds,
    active increment bounds (Nc, 4) bool, whether x is finite). With ``clip`` the first
    increment is clipped into the exact box and ramp bounds first (PIQP meets them only to its
    tolerance: a change of ~1e-9)."""
    N, n = eta_d.shape[0] - 1, x.shape[0]
    nc, rows = n // 4, 4 * N
    o_z, o_y, _, _, o_hl, o_hu, _ = _layout(N, n)
    theta, z, y = work[:rows * n].reshape(rows, n), work[o_z:o_y], work[o_y:o_y + rows]
    h_l, h_u = work[o_hl:o_hu], work[o_hu:o_hu + n]
    _, _, _, _, _, o_dmin, o_dmax, o_T, _ = _consts_layout(N, n)
    dnu_min, dnu_max = consts[o_dmin:o_dmax], consts[o_dmax:o_T]
    plan = x.copy().reshape(nc, 4)
    if clip:
        for d in range(4):
            plan[0, d] = min(max(plan[0, d], max(h_l[d], dnu_min[d])), min(h_u[d], dnu_max[d]))
    flat = plan.ravel()
    predicted = np.empty((N + 1, 4))
    for d in range(4):
        predicted[0, d] = eta_d[0, d] + z[d]
    finite = 0.0
    for r in range(rows):  # y + Theta x, over Theta's non-zero blocks (i <= k - 1)
        acc = y[r]
        for i in range(min(4 * (r // 4 + 1), n)):
            acc += theta[r, i] * flat[i]
        predicted[r // 4 + 1, r % 4] = eta_d[r // 4 + 1, r % 4] + acc
    active_nu = np.empty((nc, 4), dtype=np.bool_)
    active_dnu = np.empty((nc, 4), dtype=np.bool_)
    dnu, nu_cmd = plan[0].copy(), np.empty(4)
    for d in range(4):
        nu_cmd[d] = z[4 + d] + dnu[d]
        cum = 0.0  # nu_c(k) - nu_prev
        for k in range(nc):
            step = plan[k, d]
            cum += step
            finite += step
            i = 4 * k + d
            active_nu[k, d] = min(h_u[i] - cum, cum - h_l[i]) <= ACTIVE_TOL
            active_dnu[k, d] = min(dnu_max[d] - step, step - dnu_min[d]) <= ACTIVE_TOL
    return plan, dnu, nu_cmd, predicted, active_nu, active_dnu, math.isfinite(finite)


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


MpcResult = OuterResult
"""One MPC step: every field of :class:`~uuv_dash.controllers.OuterResult` is set; ``status``
is "solved", "fallback-shift" or "fallback-hold", ``solver_status`` PIQP's status name, or
"non-finite-data", "non-finite-solution", "exception:..." when the failure happened around it,
``solve_time_s`` PIQP's own (info.solve_time, 0 if it was not called)."""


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
        self.reconfigure(mpc, limits)
        self.rebuilds = 0  # the first build is not a rebuild

    @classmethod
    def from_config(cls, cfg: RunConfig) -> KinematicMpc:
        """The registry's factory (``uuv_dash.controllers``)."""
        return cls(cfg.mpc, cfg.limits)

    # -- configuration -----------------------------------------------------------------------

    def configure(self, cfg: RunConfig) -> None:
        """:class:`~uuv_dash.controllers.OuterController`'s hook: :meth:`reconfigure`."""
        self.reconfigure(cfg.mpc, cfg.limits)

    def reconfigure(self, mpc: MpcConfig, limits: LimitsConfig) -> bool:
        """Adopt new settings. Returns True if Np or Nc changed, so the solver is rebuilt (set up
        afresh at the next step); weights, limits and T are updates of the same solver."""
        N, nc = mpc.np, mpc.nc
        rebuild = (N, nc) != self._shape
        if rebuild:
            self.rebuilds += 1
            self.solver = None  # created and set up at the next step, with that step's data
            self._G = _frozen(np.asfortranarray(np.kron(np.tril(np.ones((nc, nc))), np.eye(4))))
            # The condensing kernel's outputs, reused every step: PIQP copies what it is given,
            # and the step's result is built from fresh arrays (``_finish``).
            n = 4 * nc
            o_z, o_y, o_P, o_c, o_hl, o_hu, end = _layout(N, n)
            self._work = np.zeros(end)  # _condense writes only Theta's non-zero entries
            w = self._work
            self._theta = w[:4 * N * n].reshape(4 * N, n)
            self._rest = w[4 * N * n:o_z].reshape(4 * N, 9)
            self._z, self._P = w[o_z:o_y], w[o_P:o_c].reshape(n, n)
            self._c, self._h_l, self._h_u = w[o_c:o_hl], w[o_hl:o_hu], w[o_hu:end]
            self._P_T = self._P.T  # P is symmetric: the Fortran-ordered view PIQP takes as is
            if self._plan is not None:  # keep the old plan for a shift, resized to Nc
                old = self._plan[:nc]
                self._plan = np.vstack([old, np.zeros((nc - len(old), 4))])
        if rebuild or mpc.sample_time != self._T:
            self._offsets = mpc.sample_time * np.arange(N + 1)  # the horizon's sample times - t
        self._shape, self._T = (N, nc), mpc.sample_time
        self.cfg, self.limits = mpc, limits
        self._dnu_min, self._dnu_max = np.array(limits.dnu_min), np.array(limits.dnu_max)
        self._x_l = _frozen(np.tile(self._dnu_min, nc))
        self._x_u = _frozen(np.tile(self._dnu_max, nc))
        kk = np.arange(1.0, nc + 1)[:, None]
        self._consts = np.concatenate([  # the layout of _consts_layout
            np.tile(2.0 * np.asarray(mpc.q, dtype=float), N),
            np.tile(2.0 * np.asarray(mpc.r, dtype=float), nc), limits.nu_max, limits.nu_min,
            (kk * self._dnu_min).ravel(), (kk * self._dnu_max).ravel(), self._dnu_min,
            self._dnu_max, [mpc.sample_time]])
        self._limits_dirty = True
        return rebuild

    def reset(self) -> None:
        """Forget the previous plan (a new run). ``failures`` and ``rebuilds`` are kept: they count
        over the controller's lifetime (a run's own count is the difference of two reads)."""
        self._plan = None

    # -- condensing --------------------------------------------------------------------------

    def build_qp(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> QpData:
        """The condensed QP at time ``t`` (s) for pose ``eta`` (4,) and last command (4,)."""
        eta_d, _ = self._build(t, eta, nu_prev, reference)
        rest = self._rest.copy()
        return QpData(self._P.copy(), self._c.copy(), self._x_l, self._x_u, self._G,
                      self._h_l.copy(), self._h_u.copy(), rest[:, :8], self._theta.copy(),
                      rest[:, 8], self._z[:8].copy(), np.array(eta_d))

    def _window(self, t: float, reference: Reference) -> tuple[Array, Array]:
        """(eta_d, eta_d_dot), each (Np + 1, 4), at t, t + T, ..., t + Np T. In a run t is a
        multiple of T, and the window comes from the reference's cached grid."""
        T = self._T
        k = round(t / T)
        if k >= 0 and abs(t - k * T) <= GRID_TOL * T:
            return reference.sample_grid(k, self._shape[0], T)
        return reference.sample(t + self._offsets)

    def _build(self, t: float, eta: Array, nu_prev: Array, reference: Reference,
               ) -> tuple[Array, bool]:
        """Condense the QP at ``t`` into the controller's buffers (``_condense``); returns the
        reference window eta_d (Np + 1, 4) and whether the data are finite."""
        eta, nu_prev = np.asarray(eta, dtype=float), np.asarray(nu_prev, dtype=float)
        if eta.shape != (4,) or nu_prev.shape != (4,):
            raise ValueError(f"eta and nu_prev must have shape (4,), got {eta.shape}, "
                             f"{nu_prev.shape}")
        eta_d, rate = self._window(t, reference)
        finite = _condense(eta_d, rate, eta, nu_prev, self._consts, self._work)
        return eta_d, finite

    # -- stepping ----------------------------------------------------------------------------

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> MpcResult:
        """One period: ``eta`` (4,) measured pose (m, rad) at ``t`` (s), ``nu_prev`` (4,) the last
        period's command (m/s, rad/s). Never raises on a solver failure (see module docstring)."""
        start = time.perf_counter()
        eta_d, finite = self._build(t, eta, nu_prev, reference)
        if finite:
            x, solver_status, iters, solve_time = self._solve()
        else:
            x, solver_status, iters, solve_time = None, "non-finite-data", 0, 0.0
        if x is not None:
            result = _finish(x, True, self._work, self._consts, eta_d)
            if not result[-1]:
                x, solver_status = None, "non-finite-solution"
        if x is None:
            self.failures += 1
            nc = self._shape[1]
            status = "fallback-hold" if self._plan is None else "fallback-shift"
            fallback = np.zeros((nc, 4)) if self._plan is None else np.vstack(
                [self._plan[1:], np.zeros((1, 4))])
            self._project(fallback, self._h_l.reshape(nc, 4), self._h_u.reshape(nc, 4))
            result = _finish(fallback.ravel(), False, self._work, self._consts, eta_d)
        else:
            status = "solved"
        plan, dnu, nu_cmd, predicted, active_nu, active_dnu, _ = result
        plan.setflags(write=False)  # shared by the result and the next fallback shift
        self._plan = plan
        # The whole plan's bounds, from the buffers this step's QP was built in (~1 us).
        activity = plan_activity(plan, self._h_l, self._h_u, self._dnu_min, self._dnu_max,
                                 ACTIVE_TOL)
        return MpcResult(nu_cmd, dnu, plan, predicted, active_nu, active_dnu, status,
                         solver_status, iters, solve_time, time.perf_counter() - start, activity)

    def _project(self, plan: Array, lo: Array, hi: Array) -> None:
        """Make a fallback plan (Nc, 4) feasible in place, step by step: each increment into the
        box and into the ramp bounds given the command so far (always a non-empty interval)."""
        cum = np.zeros(4)
        for k in range(len(plan)):
            plan[k] = np.clip(plan[k], np.maximum(self._dnu_min, lo[k] - cum),
                              np.minimum(self._dnu_max, hi[k] - cum))
            cum = cum + plan[k]

    def _solve(self) -> tuple[Array | None, str, int, float]:
        """Update PIQP with the condensed buffers and solve: (x or None on failure, status name,
        iterations, PIQP's solve time in s)."""
        P, c, h_l, h_u = self._P_T, self._c, self._h_l, self._h_u
        try:
            if self.solver is None:
                solver = self._factory()
                for name, value in self._options.items():
                    setattr(solver.settings, name, value)
                solver.setup(P=P, c=c, G=self._G, h_l=h_l, h_u=h_u, x_l=self._x_l,
                             x_u=self._x_u)
                self.solver = solver
            elif self._limits_dirty:
                self.solver.update(P=P, c=c, h_l=h_l, h_u=h_u, x_l=self._x_l, x_u=self._x_u)
            else:
                self.solver.update(P=P, c=c, h_l=h_l, h_u=h_u)
            self._limits_dirty = False
            status = self.solver.solve()
            result = self.solver.result
            info = result.info
            iters, solve_time = int(info.iter), float(info.solve_time)
            if status != piqp.PIQP_SOLVED:
                return None, str(getattr(status, "name", status)), iters, solve_time
            x = np.asarray(result.x, dtype=float)  # a view PIQP overwrites: _finish copies it
        except Exception as err:  # a solver error must not stop the loop
            self.solver = None  # start from a fresh setup next step
            return None, f"exception: {type(err).__name__}: {err}", 0, 0.0
        if x.shape != (4 * self._shape[1],):  # a stand-in solver (tests) may get it wrong
            return None, "non-finite-solution", iters, solve_time
        return x, _SOLVED_NAME, iters, solve_time  # _finish checks that x is finite
