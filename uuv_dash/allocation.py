"""Thrust allocation for the FALCON's five thrusters: tau = B f, f = B^+ tau.

Layout (docs/paper.md; inferred from the signs of the paper's Tables 2 and 3):
T1 front-port (+lx, -ly), T2 front-starboard (+lx, +ly), T3 rear-starboard (-lx, +ly),
T4 rear-port (-lx, -ly), each at +-alpha from the surge axis; T5 central and vertical.
x forward, y starboard, z down (NED body axes); N positive turns the bow to starboard.

Three methods (``thrusters.allocation``, docs/plant.md):

* ``pinv``: the paper's f = B^+ tau, each thruster clipped at +-f_max on its own (the direction
  of the delivered force changes under saturation);
* ``scaled``: B^+ tau shrunk as one vector until the largest |f_i| is f_max (direction kept);
* ``qp``: :class:`QpAllocator`, the least W-weighted force error within the limits, on PIQP.

Thruster health e (5,) in [0, 1] (``faults``): a thruster commanded u_i gives e_i u_i. The
allocation works with the efficiencies it knows, B_k = B diag(e_known) (all ones when the
allocation is unaware of a fault); the plant always applies the true ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import piqp

from uuv_dash.config import ThrusterConfig
from uuv_dash.jit import floats, kernel
from uuv_dash.vehicles import DOF4, ThrusterUnit, control_rows, falcon_units, thrust_matrix6

Array = np.ndarray


def thrust_matrix(cfg: ThrusterConfig) -> Array:
    """B, shape (4, 5): thruster forces (N) -> generalised force tau = [X, Y, Z, N]."""
    a = np.deg2rad(cfg.alpha_deg)
    c, s = np.cos(a), np.sin(a)
    arm = cfg.lx * s + cfg.ly * c  # yaw moment arm of every horizontal thruster
    return np.array([
        [c, c, c, c, 0.0],
        [s, -s, s, -s, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0],
        [arm, -arm, -arm, arm, 0.0],
    ])


class Thrusters:
    """A vehicle's thrusters as the allocation sees them.

    ``units`` (``thrusters.units``, ``uuv_dash.vehicles``) default to the FALCON layout that
    ``cfg``'s ``alpha_deg``, ``lx``, ``ly`` and ``f_max`` generate. ``B6`` (6, N) is the full
    thrust matrix, ``B`` (m, N) its rows the allocation matches (:func:`control_rows`; for the
    FALCON the 4 x 5 :func:`thrust_matrix` bit for bit), ``slots`` (4,) the rows of X, Y, Z, N
    in ``B``, ``B_pinv`` (N, m), ``f_lo`` and ``f_hi`` (N,) the limits (N)."""

    def __init__(self, cfg: ThrusterConfig, units: tuple[ThrusterUnit, ...] | None = None
                 ) -> None:
        self.cfg = cfg
        self.units = falcon_units(cfg.alpha_deg, cfg.lx, cfg.ly, cfg.f_max) if units is None \
            else units
        self.n = len(self.units)
        self.B6 = floats(thrust_matrix6(self.units))
        self.rows = control_rows(self.B6)
        self.B = floats(self.B6[list(self.rows)])
        self.slots = np.array([self.rows.index(r) for r in DOF4], dtype=np.int64)
        # the rows of K and M, where the thrusters make both (a roll and pitch hold's)
        self.attitude_slots = np.array([self.rows.index(r) for r in (3, 4)]
                                       if {3, 4} <= set(self.rows) else [], dtype=np.int64)
        self.B_pinv = floats(np.linalg.pinv(self.B))
        self.f_lo = floats([u.f_min for u in self.units])
        self.f_hi = floats([u.f_max for u in self.units])
        self.f_max = float(max(self.f_hi.max(), -self.f_lo.min()))


@kernel
def allocate_thrust(tau: Array, B: Array, B_pinv: Array, f_max: float, saturate: bool,
                    f: Array, f_applied: Array, tau_applied: Array, norm: Array) -> None:
    """f = B^+ tau, clipped at +-f_max (N) if ``saturate``: writes the fields of
    :class:`Allocation` into f (5,), f_applied (5,), tau_applied = B f_applied (4,) and
    norm = f / f_max (5,). Without saturation f_applied is f and tau_applied is tau.

    ``B`` (4, 5), ``B_pinv`` (5, 4). The sums run in index order (a BLAS product may add in
    another order, which changes the last bit).
    """
    for i in range(5):
        f[i] = (B_pinv[i, 0] * tau[0] + B_pinv[i, 1] * tau[1] + B_pinv[i, 2] * tau[2]
                + B_pinv[i, 3] * tau[3])
        norm[i] = f[i] / f_max
        x = f[i]
        if saturate:  # a NaN demand stays NaN, as np.clip leaves it
            x = f_max if x > f_max else -f_max if x < -f_max else x
        f_applied[i] = x
    if not saturate:
        tau_applied[:] = tau
        return
    for j in range(4):
        tau_applied[j] = (B[j, 0] * f_applied[0] + B[j, 1] * f_applied[1]
                          + B[j, 2] * f_applied[2] + B[j, 3] * f_applied[3]
                          + B[j, 4] * f_applied[4])


# ---------------------------------------------------------------------------------------------
# Allocation methods with thruster efficiencies (faults)
# ---------------------------------------------------------------------------------------------


def known_pinv(B: Array, efficiency: Array) -> Array:
    """(B diag(e))^+, shape (5, 4): the pseudo-inverse the pinv and scaled methods allocate with
    when they know the efficiencies e (5,). A dead thruster's column is zero, so its row of the
    pseudo-inverse is zero: it is never asked for thrust."""
    e = np.asarray(efficiency, dtype=float)
    pinv = np.linalg.pinv(B * e[None, :])
    pinv[e == 0.0] = 0.0  # exactly: the SVD leaves round-off of 1e-17 there
    return floats(pinv)


@kernel
def allocate_with_faults(tau: Array, B: Array, B_pinv: Array, efficiency: Array, f_max: float,
                         saturate: bool, scaled: bool, f: Array, f_cmd: Array,
                         tau_delivered: Array, norm: Array) -> None:
    """The pinv and scaled allocations of tau (4,) with the plant's thruster efficiencies.

    f = B_pinv tau (5,) is the demand (N) and norm = f / f_max its normalised value (what the
    paper's tables report, > 1 in magnitude when saturated). If ``saturate``, the command f_cmd
    (5,) is f clipped at +-f_max per thruster, or with ``scaled`` f / max(1, max|f_i| / f_max),
    which keeps the direction of B_pinv tau; otherwise f_cmd = f. The plant's thrusters give
    efficiency (5,) times their command: tau_delivered = B (efficiency * f_cmd) (4,) (tau
    itself when all are healthy and nothing saturates, as :func:`allocate_thrust` gives).
    ``B_pinv`` is B^+ or :func:`known_pinv`; sums in index order as in :func:`allocate_thrust`.
    """
    peak = 0.0
    for i in range(5):
        f[i] = (B_pinv[i, 0] * tau[0] + B_pinv[i, 1] * tau[1] + B_pinv[i, 2] * tau[2]
                + B_pinv[i, 3] * tau[3])
        norm[i] = f[i] / f_max
        peak = max(peak, abs(norm[i]))
    shrink = peak if saturate and scaled and peak > 1.0 else 1.0
    for i in range(5):
        x = f[i] / shrink if shrink != 1.0 else f[i]
        if saturate and not scaled:  # a NaN demand stays NaN, as np.clip leaves it
            x = f_max if x > f_max else -f_max if x < -f_max else x
        f_cmd[i] = x
    healthy = True
    for i in range(5):
        healthy = healthy and efficiency[i] == 1.0
    if healthy and not saturate:  # B B^+ = I: the paper's allocation passes tau through
        tau_delivered[:] = tau
        return
    for j in range(4):
        acc = 0.0
        for i in range(5):
            acc += B[j, i] * (efficiency[i] * f_cmd[i])
        tau_delivered[j] = acc


@kernel
def normalised_thrust(f: float, f_lo: float, f_hi: float) -> float:
    """f / f_max forward and f / |f_min| in reverse (N -> 1 at the limit of its direction)."""
    return f / f_hi if f >= 0.0 or f != f else f / -f_lo


@kernel
def allocate_units(tau: Array, slots: Array, B: Array, B_pinv: Array, efficiency: Array,
                   f_lo: Array, f_hi: Array, saturate: bool, scaled: bool, f: Array,
                   f_cmd: Array, tau_delivered: Array, norm: Array) -> None:
    """:func:`allocate_with_faults` for any N thrusters with limits [f_lo_i, f_hi_i] (N).

    ``B`` (m, N) holds the rows the allocation matches (``uuv_dash.vehicles.control_rows``:
    X, Y, Z, N and, where the thrusters make them, K and M), ``B_pinv`` (N, m) its (known-
    efficiency) pseudo-inverse; ``slots`` (k,) int are the rows of ``tau`` (k,) in them: X, Y,
    Z, N (k = 4), then K, M where a roll and pitch hold commands them (``uuv_dash.period6``).
    The demand f = B_pinv [tau in its slots, 0 in the other rows] (N,): roll and pitch
    moments held at zero unless commanded. norm = :func:`normalised_thrust` of f; the command
    f_cmd is f clipped to the limits or, with ``scaled``, f / max(1, max|norm|); tau_delivered
    (k,) = the rows ``slots`` of B (efficiency * f_cmd). For the FALCON (m = 4, slots 0..3,
    +-f_max) every float equals :func:`allocate_with_faults`'s: the sums run in the same order.
    """
    n, k = B.shape[1], slots.shape[0]
    peak = 0.0
    for i in range(n):
        acc = B_pinv[i, slots[0]] * tau[0]
        for j in range(1, k):
            acc += B_pinv[i, slots[j]] * tau[j]
        f[i] = acc
        norm[i] = normalised_thrust(acc, f_lo[i], f_hi[i])
        peak = max(peak, abs(norm[i]))
    shrink = peak if saturate and scaled and peak > 1.0 else 1.0
    for i in range(n):
        x = f[i] / shrink if shrink != 1.0 else f[i]
        if saturate and not scaled:  # a NaN demand stays NaN
            x = f_hi[i] if x > f_hi[i] else f_lo[i] if x < f_lo[i] else x
        f_cmd[i] = x
    healthy = True
    for i in range(n):
        healthy = healthy and efficiency[i] == 1.0
    if healthy and not saturate:  # B B^+ = I on full-rank rows: tau passes through
        tau_delivered[:] = tau
        return
    for j in range(k):
        acc = 0.0
        for i in range(n):
            acc += B[slots[j], i] * (efficiency[i] * f_cmd[i])
        tau_delivered[j] = acc


QP_EPS = 1e-10
"""epsilon of the qp allocation, in thrusts normalised by f_max and weights by max(W): a
tie-break between the thrusts that deliver the same force (B has a null space), small enough
that the QP's solution without active bound is the pseudo-inverse's to about 1e-10 relative."""
BOUND_TOL = 1e-11
"""How far past its bound (normalised) a free thrust of the exact polish may end up."""
GRADIENT_TOL = 1e-14
"""Wrong-sign gradient a held bound may show: far below eps, the slope along B's null space
(a looser tolerance would accept a bound that the tie-break says to leave)."""
POLISH_ROUNDS = 8


class QpAllocator:
    """Constrained allocation: minimise ||W (B_k u - tau)||^2 + eps ||u||^2 s.t. |u_i| <= f_max.

    u (5,) is the command in N; B_k = B diag(e_known) (4, 5); W = diag(weights) per DOF. Solved
    in normalised units x = u / f_max with W / max(W), where eps = :data:`QP_EPS`.

    Per call, cheapest first, each exact:

    1. the weighted pseudo-inverse (B_k^+ when B_k has full row rank) if it is within the limits:
       then no bound is active and it is the QP's solution (the eps -> 0 limit, see QP_EPS);
    2. the previous call's active set (the warm start: consecutive inner steps saturate the same
       thrusters), polished exactly and kept if it passes the optimality (KKT) check;
    3. PIQP's DenseSolver (set up once, updated each call): its active set, polished and checked;
       if the check fails, PIQP's own solution clipped to the box.

    ``counts`` says how often each path ran (``pinv``, ``warm``, ``piqp``, ``unpolished``).
    """

    def __init__(self, B: Array, f_max: float | Array, weights: Array, eps: float = QP_EPS,
                 f_min: Array | None = None) -> None:
        self.B = np.asarray(B, dtype=float)
        self.m, self.n = self.B.shape
        hi = np.broadcast_to(np.asarray(f_max, dtype=float), (self.n,))
        lo = -hi if f_min is None else np.broadcast_to(np.asarray(f_min, dtype=float), (self.n,))
        # one scale for every thruster: with +-f_max limits the bounds are exactly +-1
        self.f_max = float(max(hi.max(), -lo.min()))
        self.f_hi, self.f_lo = hi.copy(), lo.copy()
        w = np.asarray(weights, dtype=float)
        self.w = w / w.max()
        self.eps = float(eps)
        self.counts = {"pinv": 0, "warm": 0, "piqp": 0, "unpolished": 0}
        self._active = np.zeros(self.n, dtype=np.int64)
        self._solver: Any = None
        self._lo, self._hi = lo / self.f_max, hi / self.f_max
        self.set_efficiency(np.ones(self.n))

    def set_efficiency(self, efficiency: Array) -> None:
        """Adopt the efficiencies (5,) the allocation knows (all ones when unaware)."""
        e = np.asarray(efficiency, dtype=float)
        self.efficiency = e.copy()
        self.Bk = self.B * e[None, :]
        self.WB = self.w[:, None] * self.Bk
        if np.linalg.matrix_rank(self.Bk) == self.m:  # then the weighted one is the same
            self.M = known_pinv(self.B, e)
        else:  # min-norm W-weighted least squares: the limit of the QP as eps -> 0
            self.M = np.linalg.pinv(self.WB) * self.w[None, :]
            self.M[e == 0.0] = 0.0
        self.P = self.WB.T @ self.WB + self.eps * np.eye(self.n)
        self._operators: dict[bytes, Array] = {}
        if self._solver is not None:
            self._solver.update(P=np.asfortranarray(self.P))

    def solve(self, tau: Array) -> Array:
        """The command u (N,), N, for the generalised force tau (m,)."""
        tau = np.asarray(tau, dtype=float)
        u = self.M @ tau
        if np.all((u <= self.f_hi) & (u >= self.f_lo)):
            self.counts["pinv"] += 1
            self._active[:] = 0
            return u
        t = tau / self.f_max
        wt = self.w * t
        c = -(self.WB.T @ wt)
        got = self._polish(wt, c, self._active) if self._active.any() else None
        if got is not None:
            self.counts["warm"] += 1
            return got * self.f_max
        x = self._piqp(c)
        self.counts["piqp"] += 1
        active = np.where(x >= self._hi - 1e-6, 1, np.where(x <= self._lo + 1e-6, -1, 0))
        got = self._polish(wt, c, active.astype(np.int64))
        if got is None:
            self.counts["unpolished"] += 1
            self._active[:] = active
            return np.clip(x, self._lo, self._hi) * self.f_max
        return got * self.f_max

    def _piqp(self, c: Array) -> Array:
        if self._solver is None:
            solver = piqp.DenseSolver()
            solver.settings.eps_abs = 1e-10
            solver.settings.eps_rel = 1e-12
            solver.setup(P=np.asfortranarray(self.P), c=c, x_l=self._lo, x_u=self._hi)
            self._solver = solver
        else:
            self._solver.update(c=c)
        self._solver.solve()  # a failed solve still leaves its last iterate, checked below
        x = np.asarray(self._solver.result.x, dtype=float)
        return x if np.all(np.isfinite(x)) else np.zeros(self.n)

    def _reduced(self, active: Array, free: Array, n_free: int) -> Array:
        """K (n_free, 4) with x_F = K r minimising ||W(B_F x_F) - r||^2 + eps ||x_F||^2 for the
        free thrusts of ``active``: the pseudo-inverse of the stacked least-squares matrix
        (better conditioned than the normal equations, whose P_FF may be near singular),
        cached per active set until the efficiencies change."""
        key = active.tobytes()
        K = self._operators.get(key)
        if K is None:
            A = np.vstack((self.WB[:, free], np.sqrt(self.eps) * np.eye(n_free)))
            K = self._operators[key] = np.linalg.pinv(A)[:, :self.m]
        return K

    def _polish(self, wt: Array, c: Array, active: Array) -> Array | None:
        """The exact solution from the active set guess ``active`` (5,) int (-1 at the lower
        bound, +1 at the upper, 0 free), or None. ``wt`` is the weighted normalised target
        W tau / f_max (4,), ``c`` the QP's linear term (5,).

        Solve with the guessed bounds held, then check optimality (KKT): a free thrust past its
        bound is fixed there, a held one whose gradient pulls it inwards is freed, one change
        at a time. From a near-optimal guess (the previous step's, or PIQP's, which is accurate
        in cost but not along B's null space, where the cost is flat up to eps) this takes one
        or two rounds; it gives up after :data:`POLISH_ROUNDS`.
        """
        active = active.copy()
        for _ in range(POLISH_ROUNDS):
            x = np.where(active > 0, self._hi, np.where(active < 0, self._lo, 0.0))
            free = active == 0
            n_free = int(free.sum())
            if n_free:
                x[free] = self._reduced(active, free, n_free) @ (wt - self.WB[:, ~free] @ x[~free])
            over = np.where(free, np.maximum(x - self._hi, self._lo - x), 0.0)
            if over.max() > BOUND_TOL:
                i = int(over.argmax())
                active[i] = 1 if x[i] > 0 else -1
                continue
            g = self.P @ x + c  # at an upper bound it must push outwards (g <= 0)
            inward = np.where(active > 0, g, 0.0) - np.where(active < 0, g, 0.0)
            if inward.max() > GRADIENT_TOL:
                active[int(inward.argmax())] = 0
                continue
            self._active[:] = active
            return x
        return None
