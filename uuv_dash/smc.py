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

from collections.abc import Sequence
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
        # Per DOF, for control_floats: 2 lambda, lambda^2, M_hat, D_hat's two terms, K, Gamma.
        self._dof = tuple(zip((2.0 * self.lam).tolist(), (self.lam**2).tolist(),
                              *model.coefficients, self.k.tolist(),
                              self.gamma.tolist(), strict=True))

    def control(self, state: SmcState, nu_c: Array, nu_c_dot: Array, nu: Array,
                dt: float, saturated: bool = False) -> SmcOutput:
        """Force for command ``nu_c`` (4,) with rate ``nu_c_dot`` (4,) at measured ``nu`` (4,).

        The integrators advance by forward Euler over the inner step ``dt`` (s), except while
        the thrusters are ``saturated``: then they hold (conditional-integration anti-windup),
        because integrating an error the actuators cannot remove only stores up an overshoot.
        """
        tau, s, nxt = self.control_floats(
            (state.sigma1.tolist(), state.sigma2.tolist(), state.tau_est.tolist()),
            _floats(nu_c), _floats(nu_c_dot), _floats(nu), dt, saturated)
        if saturated:
            return SmcOutput(np.array(tau), np.array(s), state)
        return SmcOutput(np.array(tau), np.array(s), SmcState(*(np.array(v) for v in nxt)))

    def control_floats(self, state: tuple[Sequence[float], Sequence[float], Sequence[float]],
                       nu_c: Sequence[float], nu_c_dot: Sequence[float], nu: Sequence[float],
                       dt: float, saturated: bool = False,
                       ) -> tuple[list[float], list[float], tuple[list[float], ...]]:
        """:meth:`control` on plain floats, one DOF at a time (the simulator's inner loop:
        numpy's cost per call on 4-vectors is many times this arithmetic).

        ``state`` is (sigma1, sigma2, tau_est); returns (tau, s, next state), the state as given
        while ``saturated``.
        """
        sigma1, sigma2, tau_est = state
        ff = nu_c_dot if self.cfg.feedforward else (0.0, 0.0, 0.0, 0.0)
        tau, surface, nxt1, nxt2, nxt_est = [], [], [], [], []
        for (two_lam, lam2, m, d_lin, d_quad, k, gamma), c, c_dot, v, s1, s2, est in zip(
                self._dof, nu_c, ff, nu, sigma1, sigma2, tau_est, strict=True):
            e = c - v
            s = e + two_lam * s1 + lam2 * s2
            tau_eq = m * (c_dot + two_lam * e + lam2 * s1) + (d_lin + d_quad * abs(v)) * v
            tau.append(tau_eq + est + k * s)
            surface.append(s)
            nxt1.append(s1 + dt * e)
            nxt2.append(s2 + dt * s1)
            nxt_est.append(est + dt * gamma * s)
        if saturated:
            return tau, surface, (list(sigma1), list(sigma2), list(tau_est))
        return tau, surface, (nxt1, nxt2, nxt_est)


def _floats(v: Array | Sequence[float]) -> list[float]:
    """A vector as a list of Python floats."""
    return np.broadcast_to(np.asarray(v, dtype=float), (4,)).tolist()
