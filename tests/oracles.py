"""Array-level forms of the package's kernels that only the tests use: one call per inner step,
fresh arrays out, nothing changed in place. They wrap the same kernels the simulator runs, so a
test can drive a piece alone and compare it with an independent formula."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uuv_dash.allocation import Thrusters, allocate_thrust
from uuv_dash.baselines import Pid, pid_force
from uuv_dash.jit import floats
from uuv_dash.smc import AdaptiveSmc, SmcState, smc_law
from uuv_dash.vehicle import VehicleModel, rk4_step

Array = np.ndarray
_V = (4,)  # the vectors' shape (a scalar command or rate is broadcast to it)


@dataclass(frozen=True)
class SmcOutput:
    """One inner step: force ``tau`` (4,), surface ``s`` (4,) and the next integrator state."""

    tau: Array
    s: Array
    state: SmcState


def smc_control(smc: AdaptiveSmc, state: SmcState, nu_c: Array, nu_c_dot: Array, nu: Array,
                dt: float, saturated: bool = False) -> SmcOutput:
    """Force for command ``nu_c`` (4,) with rate ``nu_c_dot`` (4,) at measured ``nu`` (4,),
    one forward-Euler step of ``dt`` (s) of the integrators, which hold while ``saturated``."""
    sigma1, sigma2, tau_est = (np.array(v, dtype=float) for v in
                               (state.sigma1, state.sigma2, state.tau_est))
    tau, s = np.empty(4), np.empty(4)
    smc_law(smc.gains, smc.cfg.feedforward, sigma1, sigma2, tau_est, floats(nu_c, _V),
            floats(nu_c_dot, _V), floats(nu, _V), float(dt), bool(saturated), tau, s)
    if saturated:
        return SmcOutput(tau, s, state)
    return SmcOutput(tau, s, SmcState(sigma1, sigma2, tau_est))


def pid_step(pid: Pid, eta_d: Array, eta_d_dot: Array, eta: Array, nu: Array,
             dt: float) -> Array:
    """tau (4,) for one inner step of ``dt`` seconds (:func:`pid_force`); advances
    ``pid.integral``."""
    integral, tau = np.array(pid.integral, dtype=float), np.empty(4)
    pid_force(pid.gains, integral, floats(eta_d, _V), floats(eta_d_dot, _V), floats(eta, _V),
              floats(nu, _V), float(dt), tau)
    pid.integral = integral
    return tau


@dataclass(frozen=True)
class Allocation:
    """What the thrusters were asked for and what they gave in one inner step."""

    f_demand: Array
    """Demanded thrust per thruster (5,), N."""
    f_applied: Array
    """Applied thrust (5,), N: clipped at +-f_max when saturation is on."""
    tau_applied: Array
    """Generalised force actually delivered, B f_applied (4,)."""
    norm_demand: Array
    """Demanded normalised thrust f_demand / f_max (5,); |value| > 1 means saturation."""


def allocate(th: Thrusters, tau: Array) -> Allocation:
    """Allocate tau (4,) to the five thrusters (:func:`allocate_thrust`)."""
    f, f_applied, tau_applied, norm = np.empty(5), np.empty(5), np.empty(4), np.empty(5)
    allocate_thrust(floats(tau, _V), th.B, th.B_pinv, float(th.f_max), bool(th.cfg.saturate),
                    f, f_applied, tau_applied, norm)
    return Allocation(f, f_applied, tau_applied, norm)


def max_tau(th: Thrusters) -> Array:
    """Largest pure force per DOF (4,) reachable without saturating any thruster."""
    return th.f_max / np.abs(th.B_pinv).max(axis=0)


def eta_dot(eta: Array, nu: Array) -> Array:
    """Kinematics eta_dot = J(psi) nu (paper eq. 3), shapes (4,) -> (4,)."""
    c, s = np.cos(eta[3]), np.sin(eta[3])
    return np.array([c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2], nu[3]])


def current_body(psi: float, current: Array) -> Array:
    """Earth-frame current (3,) in body coordinates as a 4-vector (zero yaw rate)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([c * current[0] + s * current[1], -s * current[0] + c * current[1],
                     current[2], 0.0])


def nu_dot(model: VehicleModel, eta: Array, nu: Array, tau: Array,
           current: Array | None = None, tau_d: Array | None = None) -> Array:
    """Acceleration (4,) from eq. 4 with the current as relative velocity."""
    nu_r = nu if current is None else nu - current_body(eta[3], current)
    force = tau - damping(model, nu_r)
    if tau_d is not None:
        force = force + tau_d
    return force / model.m_diag


def damping(model: VehicleModel, nu: Array) -> Array:
    """D(nu) nu, shape (4,): the diagonal damping of eq. 4 (N, N m)."""
    return (model.d_lin + model.d_quad * np.abs(nu)) * nu


_NO_CURRENT = np.zeros(3)


def plant_step(model: VehicleModel, eta: Array, nu: Array, tau: Array, dt: float,
               current: Array | None = None, tau_d: Array | None = None) -> tuple[Array, Array]:
    """One RK4 step of the coupled kinematics and dynamics (eqs. 3-4) with tau (4,) held over
    ``dt`` (s), by the simulator's own ``rk4_step``; returns new (eta, nu), each (4,)."""
    eta_next, nu_next = np.array(eta, dtype=float), np.array(nu, dtype=float)
    rk4_step(eta_next, nu_next, floats(tau), float(dt), model.coefficients,
             _NO_CURRENT if current is None else floats(current), current is not None,
             np.zeros(4) if tau_d is None else floats(tau_d))
    return eta_next, nu_next


def jacobians(psi_d: Array, nu_d: Array, T: float) -> tuple[Array, Array]:
    """A_k = I + T df/deta and B_k = T J(psi_d(k)) (eq. 9, corrected), shapes (n, 4, 4) for
    psi_d (n,) and nu_d (n, 4): the per-step form the MPC's cumulative form must equal."""
    c, s = np.cos(psi_d), np.sin(psi_d)
    A = np.tile(np.eye(4), (len(psi_d), 1, 1))
    A[:, 0, 3] = T * (-nu_d[:, 0] * s - nu_d[:, 1] * c)
    A[:, 1, 3] = T * (nu_d[:, 0] * c - nu_d[:, 1] * s)
    B = np.tile(T * np.eye(4), (len(psi_d), 1, 1))
    B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1] = T * c, -T * s, T * s, T * c
    return A, B
