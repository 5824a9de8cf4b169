"""4-DOF vehicle: kinematics J(psi) (paper eq. 3) and decoupled dynamics (paper eq. 4, corrected).

State: eta = [x, y, z, psi] (earth frame, m and rad), nu = [u, v, w, r] (body frame, m/s and
rad/s), tau = [X, Y, Z, N] (N and N m). Pure functions on arrays; nothing is mutated.
``VehicleModel.step_floats`` is the integrator on plain floats that the simulator's inner loop
uses (``step`` wraps it for arrays).

Dynamics (Fossen's notation, no Coriolis, neutral buoyancy)::

    M nu_dot + D(nu_r) nu_r = tau + tau_d,   nu_r = nu - J(psi)^T [V_c; 0]

An ocean current V_c (earth frame, constant, irrotational) enters through the relative velocity
nu_r in the damping only; the inertia acts on nu. That is the usual simplification for a slow,
decoupled model and keeps the SMC's certainty-equivalence form unchanged (see docs/paper.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from math import cos, nan, sin

import numpy as np

from uuv_dash.config import VehicleConfig

Array = np.ndarray


def ssa(angle: Array | float) -> Array | float:
    """Smallest signed angle: wrap radians to [-pi, pi)."""
    w = (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
    # Rounding can map the float just below -pi to +pi: fold it back into [-pi, pi).
    return w - 2.0 * np.pi * (w >= np.pi)


def rotation(psi: float) -> Array:
    """J(psi), shape (4, 4): body velocity nu -> earth rate eta_dot (paper eq. 3)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                     [0.0, 0.0, 0.0, 1.0]])


def eta_dot(eta: Array, nu: Array) -> Array:
    """Kinematics eta_dot = J(psi) nu, shapes (4,) -> (4,)."""
    c, s = np.cos(eta[3]), np.sin(eta[3])
    return np.array([c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2], nu[3]])


def current_body(psi: float, current: Array) -> Array:
    """Earth-frame current (3,) in body coordinates as a 4-vector (zero yaw rate)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([c * current[0] + s * current[1], -s * current[0] + c * current[1],
                     current[2], 0.0])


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

    def damping(self, nu: Array) -> Array:
        """D(nu) nu, shape (4,)."""
        return (self.d_lin + self.d_quad * np.abs(nu)) * nu

    def nu_dot(self, eta: Array, nu: Array, tau: Array, current: Array | None = None,
               tau_d: Array | None = None) -> Array:
        """Acceleration (4,) from eq. 4 with the current as relative velocity."""
        nu_r = nu if current is None else nu - current_body(eta[3], current)
        force = tau - self.damping(nu_r)
        if tau_d is not None:
            force = force + tau_d
        return force / self.m_diag

    @cached_property
    def coefficients(self) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(M, D_lin, D_quad) diagonals as tuples of floats, for :meth:`step_floats`."""
        return (tuple(self.m_diag.tolist()), tuple(self.d_lin.tolist()),
                tuple(self.d_quad.tolist()))

    def step(self, eta: Array, nu: Array, tau: Array, dt: float, current: Array | None = None,
             tau_d: Array | None = None) -> tuple[Array, Array]:
        """One RK4 step of the coupled kinematics and dynamics with tau held over ``dt``."""
        e, n = self.step_floats(_floats(eta), _floats(nu), _floats(tau), dt,
                                None if current is None else _floats(current),
                                None if tau_d is None else _floats(tau_d))
        return np.array(e), np.array(n)

    def step_floats(self, eta: Sequence[float], nu: Sequence[float], tau: Sequence[float],
                    dt: float, current: Sequence[float] | None = None,
                    tau_d: Sequence[float] | None = None) -> tuple[list[float], list[float]]:
        """:meth:`step` on plain floats (4 each, ``current`` 3): the simulator's inner loop.

        Written out per component because numpy's fixed cost per call on a 4-vector is many
        times the arithmetic: the same RK4 of eqs. 3-4 (``eta_dot``, ``nu_dot``) with the same
        order of operations, about five times faster.
        """
        (m0, m1, m2, m3), (a0, a1, a2, a3), (b0, b1, b2, b3) = self.coefficients
        t0, t1, t2, t3 = tau
        d0, d1, d2, d3 = (0.0, 0.0, 0.0, 0.0) if tau_d is None else tau_d
        no_current = current is None
        cx, cy, cz = (0.0, 0.0, 0.0) if current is None else current

        def f(psi: float, u: float, v: float, w: float, r: float) -> tuple[float, ...]:
            """d/dt [eta; nu]: J(psi) nu, then (tau - D(nu_r) nu_r + tau_d) / M per DOF.
            It depends on psi and nu only, so the stages below advance just those five."""
            # math.cos raises on inf where numpy gives NaN: a blown-up run must go on to its
            # "diverged" status instead (psi - psi is 0 only for a finite psi).
            c, s = (cos(psi), sin(psi)) if psi - psi == 0.0 else (nan, nan)
            if no_current:
                ur, vr, wr = u, v, w
            else:  # nu_r = nu - current_body(psi, current)
                ur, vr, wr = u - (c * cx + s * cy), v - (-s * cx + c * cy), w - cz
            return (c * u - s * v, s * u + c * v, w, r,
                    (t0 - (a0 + b0 * abs(ur)) * ur + d0) / m0,
                    (t1 - (a1 + b1 * abs(vr)) * vr + d1) / m1,
                    (t2 - (a2 + b2 * abs(wr)) * wr + d2) / m2,
                    (t3 - (a3 + b3 * abs(r)) * r + d3) / m3)

        psi, (u, v, w, r) = eta[3], nu
        h = 0.5 * dt
        k1 = f(psi, u, v, w, r)
        k2 = f(psi + h * k1[3], u + h * k1[4], v + h * k1[5], w + h * k1[6], r + h * k1[7])
        k3 = f(psi + h * k2[3], u + h * k2[4], v + h * k2[5], w + h * k2[6], r + h * k2[7])
        k4 = f(psi + dt * k3[3], u + dt * k3[4], v + dt * k3[5], w + dt * k3[6],
               r + dt * k3[7])
        sixth = dt / 6.0
        nxt = [x + sixth * (a + 2.0 * b + 2.0 * c + d)
               for x, a, b, c, d in zip((*eta, *nu), k1, k2, k3, k4, strict=True)]
        return nxt[:4], nxt[4:]


def _floats(v: Array | Sequence[float]) -> list[float]:
    """A vector as a list of Python floats."""
    return np.asarray(v, dtype=float).tolist()
