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
from uuv_dash.vehicle import VehicleModel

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
    force = tau - model.damping(nu_r)
    if tau_d is not None:
        force = force + tau_d
    return force / model.m_diag
