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


@dataclass(frozen=True)
class SmcOutput:
    """One inner step: force ``tau`` (4,), surface ``s`` (4,) and the next integrator state."""

    tau: Array
    s: Array
    state: SmcState


class AdaptiveSmc:
    """The inner loop; ``model`` is the controller's (possibly mismatched) M_hat, D_hat."""

    def __init__(self, cfg: SmcConfig, model: VehicleModel) -> None:
        self.cfg = cfg
        self.model = model
        self.lam = np.asarray(cfg.lam)
        self.k = np.asarray(cfg.k)
        self.gamma = np.asarray(cfg.gamma)

    def control(self, state: SmcState, nu_c: Array, nu_c_dot: Array, nu: Array,
                dt: float, saturated: bool = False) -> SmcOutput:
        """Force for command ``nu_c`` (4,) with rate ``nu_c_dot`` (4,) at measured ``nu`` (4,).

        The integrators advance by forward Euler over the inner step ``dt`` (s), except while
        the thrusters are ``saturated``: then they hold (conditional-integration anti-windup),
        because integrating an error the actuators cannot remove only stores up an overshoot.
        """
        lam = self.lam
        e = nu_c - nu
        s = e + 2.0 * lam * state.sigma1 + lam**2 * state.sigma2
        ff = nu_c_dot if self.cfg.feedforward else 0.0
        tau_eq = self.model.m_diag * (ff + 2.0 * lam * e + lam**2 * state.sigma1) \
            + self.model.damping(nu)
        tau = tau_eq + state.tau_est + self.k * s
        if saturated:
            return SmcOutput(tau, s, state)
        nxt = SmcState(sigma1=state.sigma1 + dt * e,
                       sigma2=state.sigma2 + dt * state.sigma1,
                       tau_est=state.tau_est + dt * self.gamma * s)
        return SmcOutput(tau, s, nxt)
