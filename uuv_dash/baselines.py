"""Baselines of the paper's comparison (forms not given in the paper; docs/paper.md §Baselines).

* Backstepping: a kinematic law producing a velocity command for the same SMC inner loop.
  With e = J(psi)^T (eta_d - eta) and Lyapunov V = 1/2 e'e, k1 = k2 = k3 = 12 reproduces the
  paper's speed jumps (spiral, t = 0: u_c = -11.5 m/s, v_c = -12 m/s).
* PID: a force-level PID on the earth-frame pose error rotated into the body frame,
  tau = J(psi)^T (kp e + ki int e + kd (eta_d_dot - J(psi) nu)), run at the inner step.
"""

from __future__ import annotations

import time
from math import cos, sin

import numpy as np

from uuv_dash.config import BacksteppingConfig, PidConfig, RunConfig
from uuv_dash.controllers import OuterResult
from uuv_dash.jit import floats, kernel
from uuv_dash.reference import Reference
from uuv_dash.vehicle import rotate, rotate_k, rotation, ssa, wrap_angle

Array = np.ndarray


def pose_error(eta_d: Array, eta: Array) -> Array:
    """eta_d - eta (4,) with the heading error wrapped to [-pi, pi)."""
    e = eta_d - eta
    e[3] = ssa(e[3])
    return e


class Backstepping:
    """Kinematic backstepping velocity law (no limits: that is the paper's point); an
    :class:`~uuv_dash.controllers.OuterController`."""

    def __init__(self, cfg: BacksteppingConfig) -> None:
        self.k = np.asarray(cfg.k)

    @classmethod
    def from_config(cls, cfg: RunConfig) -> Backstepping:
        return cls(cfg.backstepping)

    def configure(self, cfg: RunConfig) -> None:
        """New gains, applied from the next step (the law has no state)."""
        self.k = np.asarray(cfg.backstepping.k)

    def reset(self) -> None:
        """Nothing to forget: the law is static."""

    def command(self, eta_d: Array, nu_d: Array, eta: Array) -> Array:
        """u_c, v_c, w_c, r_c (4,) from the body-frame pose error."""
        e = rotation(eta[3]).T @ pose_error(eta_d, eta)
        u_c, v_c = rotate(np.cos(e[3]), np.sin(e[3]), nu_d[0], nu_d[1])  # J(e_psi) nu_d
        k1, k2, k3 = self.k
        return np.array([u_c + k1 * e[0], v_c + k1 * e[1], nu_d[2] + k2 * e[2],
                         nu_d[3] + k3 * e[3]])

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> OuterResult:
        """The command (4,) for the period starting at ``t``; ``nu_prev`` is not used."""
        start = time.perf_counter()
        eta_d, nu_d = reference.pose_at(t)
        cmd = self.command(eta_d, nu_d, eta)
        elapsed = time.perf_counter() - start
        return OuterResult(cmd, solve_time_s=elapsed, step_time_s=elapsed)


class Pid:
    """Force-level PID; its integral is the only state (kept in the object, reset by ``reset``)."""

    def __init__(self, cfg: PidConfig) -> None:
        # (3, 4), rows kp, ki, kd as pid_force takes them; kp, ki, kd are views of the rows
        self.gains = floats([cfg.kp, cfg.ki, cfg.kd])
        self.kp, self.ki, self.kd = self.gains
        self.integral = np.zeros(4)

    def reset(self) -> None:
        self.integral = np.zeros(4)


@kernel
def pid_force(gains: Array, integral: Array, eta_d: Array, eta_d_dot: Array, eta: Array,
              nu: Array, dt: float, tau: Array) -> None:
    """tau = J(psi)^T (kp e + ki int e + kd (eta_d_dot - J(psi) nu)), e = eta_d - eta with the
    heading error wrapped (:func:`pose_error`): writes tau (4,) and advances ``integral`` (4,)
    in place by dt e (``dt`` in s). ``gains`` (3, 4) holds kp, ki, kd.

    J(psi) (eq. 3) acts through its rotation block (``rotate_k``): it only touches x and y.
    """
    c, s = cos(eta[3]), sin(eta[3])
    j_nu = (*rotate_k(c, s, nu[0], nu[1]), nu[2], nu[3])
    for j in range(4):
        e = eta_d[j] - eta[j]
        if j == 3:
            e = wrap_angle(e)
        tau[j] = gains[0, j] * e + gains[1, j] * integral[j] + gains[2, j] * (
            eta_d_dot[j] - j_nu[j])
        integral[j] = integral[j] + dt * e
    # tau holds x = kp e + ...; J^T rotates its first two entries
    tau[0], tau[1] = rotate_k(c, -s, tau[0], tau[1])
