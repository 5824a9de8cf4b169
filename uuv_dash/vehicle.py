"""4-DOF vehicle: kinematics J(psi) (paper eq. 3) and decoupled dynamics (paper eq. 4, corrected).

State: eta = [x, y, z, psi] (earth frame, m and rad), nu = [u, v, w, r] (body frame, m/s and
rad/s), tau = [X, Y, Z, N] (N and N m). The functions on arrays are pure. The integrator is
the compiled ``rk4_step`` (``uuv_dash.jit``), which advances the state arrays it is given in
place: the simulator's period kernel calls it at every inner step (the tests' array form is
``plant_step`` in ``tests/oracles.py``).

Dynamics (Fossen's notation, no Coriolis, neutral buoyancy)::

    M nu_dot + D(nu_r) nu_r = tau + tau_d,   nu_r = nu - J(psi)^T [V_c; 0]

An ocean current V_c (earth frame, constant, irrotational) enters through the relative velocity
nu_r in the damping only; the inertia acts on nu. That is the usual simplification for a slow,
decoupled model and keeps the SMC's certainty-equivalence form unchanged (see docs/paper.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from math import cos, pi, sin
from typing import Any

import numpy as np

from uuv_dash.config import VehicleConfig
from uuv_dash.jit import kernel

Array = np.ndarray


def ssa(angle: Array | float) -> Array | float:
    """Smallest signed angle: wrap radians to [-pi, pi)."""
    w = (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
    # Rounding can map the float just below -pi to +pi: fold it back into [-pi, pi).
    return w - 2.0 * np.pi * (w >= np.pi)


@kernel
def wrap_angle(angle: float) -> float:
    """:func:`ssa` of one angle (rad), compiled: the same operations, the same float."""
    w = (angle + pi) % (2.0 * pi) - pi
    return w - (2.0 * pi if w >= pi else 0.0)


def rotate(c: Any, s: Any, x: Any, y: Any) -> tuple[Any, Any]:
    """The rotation block of J(psi) (paper eq. 3), the one place it is written out: (x, y) ->
    (c x - s y, s x + c y) with c = cos psi, s = sin psi; J(psi)^T is ``rotate(c, -s, x, y)``.
    Floats or same-shape arrays (rows of a reference window); heave and yaw pass unchanged.
    The compiled kernels call the same code as :func:`rotate_k`."""
    return c * x - s * y, s * x + c * y


rotate_k = kernel(rotate)
""":func:`rotate` compiled, for the kernels (the plant's rates, the PID)."""


def rotation(psi: float) -> Array:
    """J(psi), shape (4, 4): body velocity nu -> earth rate eta_dot (paper eq. 3)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class VehicleModel:
    """Diagonal model: ``m_diag`` (4,) = M, ``d_lin`` (4,), ``d_quad`` (4,) damping magnitudes."""

    m_diag: Array
    d_lin: Array
    d_quad: Array

    @classmethod
    def from_config(cls, cfg: VehicleConfig, mass_scale: float = 1.0,
                    damping_scale: float = 1.0) -> VehicleModel:
        """Model of ``cfg``; the scales make the controller's mismatched copy (M_hat, D_hat)."""
        rigid = np.array([cfg.mass, cfg.mass, cfg.mass, cfg.iz])
        m = (rigid - np.asarray(cfg.added_mass)) * mass_scale
        return cls(m, np.asarray(cfg.linear_damping) * damping_scale,
                   np.asarray(cfg.quadratic_damping) * damping_scale)

    @cached_property
    def coefficients(self) -> Array:
        """(3, 4): rows M, D_lin, D_quad (the diagonals), as the kernels take them."""
        return np.array([self.m_diag, self.d_lin, self.d_quad], dtype=float)


@kernel
def _rates(psi: float, u: float, v: float, w: float, r: float, tau: Array, coef: Array,
           current: Array, has_current: bool, tau_d: Array) -> tuple[float, ...]:
    """d/dt [eta; nu] (8 floats): J(psi) nu (eq. 3), then (tau - D(nu_r) nu_r + tau_d) / M
    per DOF (eq. 4). It depends on psi and nu only, so the RK4 stages advance just those five.
    ``coef`` is :attr:`VehicleModel.coefficients`; ``current`` (3,) is used if ``has_current``.
    """
    # Compiled, cos and sin of an infinite psi are NaN (Python's math.cos would raise): a
    # blown-up run goes on to its "diverged" status.
    c, s = cos(psi), sin(psi)
    if has_current:  # nu_r = nu - the current in body axes, J(psi)^T V_c
        cu, cv = rotate_k(c, -s, current[0], current[1])
        ur, vr, wr = u - cu, v - cv, w - current[2]
    else:
        ur, vr, wr = u, v, w
    m, a, b = coef[0], coef[1], coef[2]
    x_dot, y_dot = rotate_k(c, s, u, v)
    return (x_dot, y_dot, w, r,
            (tau[0] - (a[0] + b[0] * abs(ur)) * ur + tau_d[0]) / m[0],
            (tau[1] - (a[1] + b[1] * abs(vr)) * vr + tau_d[1]) / m[1],
            (tau[2] - (a[2] + b[2] * abs(wr)) * wr + tau_d[2]) / m[2],
            (tau[3] - (a[3] + b[3] * abs(r)) * r + tau_d[3]) / m[3])


@kernel
def rk4_step(eta: Array, nu: Array, tau: Array, dt: float, coef: Array, current: Array,
             has_current: bool, tau_d: Array) -> None:
    """One classical RK4 step of eqs. 3-4 over ``dt`` (s) with tau (4,) held: advances eta and
    nu (4,) in place.

    ``coef`` (3, 4) holds M, D_lin, D_quad; ``current`` (3,, earth frame, m/s) acts through the
    relative velocity if ``has_current``; ``tau_d`` (4,) adds to tau.
    """
    psi, u, v, w, r = eta[3], nu[0], nu[1], nu[2], nu[3]
    args = (tau, coef, current, has_current, tau_d)
    h = 0.5 * dt
    k1 = _rates(psi, u, v, w, r, *args)
    k2 = _rates(psi + h * k1[3], u + h * k1[4], v + h * k1[5], w + h * k1[6], r + h * k1[7],
                *args)
    k3 = _rates(psi + h * k2[3], u + h * k2[4], v + h * k2[5], w + h * k2[6], r + h * k2[7],
                *args)
    k4 = _rates(psi + dt * k3[3], u + dt * k3[4], v + dt * k3[5], w + dt * k3[6],
                r + dt * k3[7], *args)
    sixth = dt / 6.0
    for j in range(4):
        eta[j] = eta[j] + sixth * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        nu[j] = nu[j] + sixth * (k1[j + 4] + 2.0 * k2[j + 4] + 2.0 * k3[j + 4] + k4[j + 4])
