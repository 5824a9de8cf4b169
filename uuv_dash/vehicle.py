"""4-DOF vehicle: kinematics J(psi) (paper eq. 3) and decoupled dynamics (paper eq. 4, corrected).

State: eta = [x, y, z, psi] (earth frame, m and rad), nu = [u, v, w, r] (body frame, m/s and
rad/s), tau = [X, Y, Z, N] (N and N m). Pure functions on arrays; nothing is mutated.

Dynamics (Fossen's notation, no Coriolis, neutral buoyancy)::

    M nu_dot + D(nu_r) nu_r = tau + tau_d,   nu_r = nu - J(psi)^T [V_c; 0]

An ocean current V_c (earth frame, constant, irrotational) enters through the relative velocity
nu_r in the damping only; the inertia acts on nu. That is the usual simplification for a slow,
decoupled model and keeps the SMC's certainty-equivalence form unchanged (see docs/paper.md).
"""

from __future__ import annotations

from dataclasses import dataclass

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

    def step(self, eta: Array, nu: Array, tau: Array, dt: float, current: Array | None = None,
             tau_d: Array | None = None) -> tuple[Array, Array]:
        """One RK4 step of the coupled kinematics and dynamics with tau held over ``dt``."""

        def f(e: Array, n: Array) -> tuple[Array, Array]:
            return eta_dot(e, n), self.nu_dot(e, n, tau, current, tau_d)

        k1e, k1n = f(eta, nu)
        k2e, k2n = f(eta + 0.5 * dt * k1e, nu + 0.5 * dt * k1n)
        k3e, k3n = f(eta + 0.5 * dt * k2e, nu + 0.5 * dt * k2n)
        k4e, k4n = f(eta + dt * k3e, nu + dt * k3n)
        eta_next = eta + dt / 6.0 * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
        nu_next = nu + dt / 6.0 * (k1n + 2.0 * k2n + 2.0 * k3n + k4n)
        return eta_next, nu_next
