"""Adaptive sliding-mode velocity controller: velocity command -> generalised force (eqs. 20-26).

The paper's surface s = e_dot + 2 Lambda e + Lambda^2 int(e) needs the velocity error's
acceleration (and tau_eq its jerk), which a velocity loop cannot measure. We use the form with the
same Lambda structure one integral lower (docs/paper.md, "SMC form"), with e = nu_c - nu::

    sigma1 = int e,  sigma2 = int sigma1,  s = e + 2 Lambda sigma1 + Lambda^2 sigma2
    tau    = M_hat (nu_c_dot + 2 Lambda e + Lambda^2 sigma1) + D_hat(nu) nu + tau_est + K s
    tau_est_dot = Gamma s

For M nu_dot + D(nu) nu = tau + d with d constant and an exact model, the Lyapunov function
V = 1/2 s'Ms + 1/2 (tau_est + d)' Gamma^-1 (tau_est + d) gives V_dot = -s'Ks: s -> 0, so e -> 0
with a double pole at -Lambda, and tau_est -> -d, the lumped uncertainty of eq. 22. The adaptive
term replaces the switching term (eq. 24), so there is no chattering. C = 0 and g = 0 for the
decoupled, neutrally buoyant model, so eq. 24's C/(2 Lambda) term vanishes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uuv_dash.config import SmcConfig
from uuv_dash.jit import kernel
from uuv_dash.vehicle import VehicleModel

Array = np.ndarray


def _zeros() -> Array:
    return np.zeros(4)


@dataclass(frozen=True)
class SmcState:
    """Integrator states, each (4,): sigma1 = int e, sigma2 = int sigma1, tau_est (N, N m)."""

    sigma1: Array = field(default_factory=_zeros)
    sigma2: Array = field(default_factory=_zeros)
    tau_est: Array = field(default_factory=_zeros)


class AdaptiveSmc:
    """The inner loop; ``model`` is the controller's (possibly mismatched) M_hat, D_hat."""

    def __init__(self, cfg: SmcConfig, model: VehicleModel) -> None:
        self.cfg = cfg
        self.model = model
        self.lam = np.asarray(cfg.lam)
        self.k = np.asarray(cfg.k)
        self.gamma = np.asarray(cfg.gamma)
        # (7, 4), the rows of smc_law's gains: 2 Lambda, Lambda^2, M_hat, D_hat's two terms,
        # K, Gamma (named by TWO_LAM ... GAMMA below).
        self.gains = np.array([2.0 * self.lam, self.lam**2, *model.coefficients, self.k,
                               self.gamma], dtype=float)


TWO_LAM, LAM2, M_HAT, D_LIN, D_QUAD, K, GAMMA = range(7)
"""Rows of ``AdaptiveSmc.gains``."""


@kernel
def smc_law(gains: Array, feedforward: bool, sigma1: Array, sigma2: Array, tau_est: Array,
            nu_c: Array, nu_c_dot: Array, nu: Array, dt: float, saturated: bool, tau: Array,
            s: Array) -> None:
    """The law of the module docstring (eqs. 20-26 in the velocity-loop form), one DOF at a
    time, for one inner step of ``dt`` (s): writes the force ``tau`` and the surface ``s`` (4,)
    and advances the state sigma1, sigma2, tau_est (4,) in place by forward Euler, unless
    ``saturated`` (then it is left as it is).

    ``gains`` (7, 4) as ``AdaptiveSmc.gains``; ``nu_c_dot`` is ignored without ``feedforward``.
    """
    for j in range(4):
        two_lam, lam2, m, k = gains[TWO_LAM, j], gains[LAM2, j], gains[M_HAT, j], gains[K, j]
        c_dot = nu_c_dot[j] if feedforward else 0.0
        s1, s2, est, v = sigma1[j], sigma2[j], tau_est[j], nu[j]
        e = nu_c[j] - v
        s_j = e + two_lam * s1 + lam2 * s2
        tau_eq = m * (c_dot + two_lam * e + lam2 * s1) + (
            gains[D_LIN, j] + gains[D_QUAD, j] * abs(v)) * v
        tau[j] = tau_eq + est + k * s_j
        s[j] = s_j
        if not saturated:
            sigma1[j] = s1 + dt * e
            sigma2[j] = s2 + dt * s1
            tau_est[j] = est + dt * gains[GAMMA, j] * s_j
