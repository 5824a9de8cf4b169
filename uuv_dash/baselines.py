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
from uuv_dash.jit import floats, fma, kernel
from uuv_dash.reference import Reference
from uuv_dash.vehicle import rotate_k, ssa, wrap_angle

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
        self._gains = floats(cfg.k)

    @classmethod
    def from_config(cls, cfg: RunConfig) -> Backstepping:
        return cls(cfg.backstepping)

    def configure(self, cfg: RunConfig) -> None:
        """New gains, applied from the next step (the law has no state)."""
        self.k = np.asarray(cfg.backstepping.k)
        self._gains = floats(cfg.backstepping.k)

    def reset(self) -> None:
        """Nothing to forget: the law is static."""

    def command(self, eta_d: Array, nu_d: Array, eta: Array) -> Array:
        """u_c, v_c, w_c, r_c (4,) from the body-frame pose error (:func:`backstepping_command`)."""
        return backstepping_command(self._gains, floats(eta_d), floats(nu_d), floats(eta))

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> OuterResult:
        """The command (4,) for the period starting at ``t``; ``nu_prev`` is not used."""
        start = time.perf_counter()
        eta_d, nu_d = reference.pose_at(t)
        cmd = backstepping_command(self._gains, eta_d, nu_d, floats(eta))
        elapsed = time.perf_counter() - start
        return OuterResult(cmd, solve_time_s=elapsed, step_time_s=elapsed)


@kernel
def backstepping_command(k: Array, eta_d: Array, nu_d: Array, eta: Array) -> Array:
    """The backstepping law: e = J(psi)^T (eta_d - eta) (heading error wrapped,
    :func:`pose_error`), nu_c = (J(e_psi) nu_d)[u, v] + k1 e[x, y], w_d + k2 e_z, r_d + k3 e_psi;
    gains ``k`` (3,), poses and velocities (4,); returns nu_c (4,).

    The rotation's two rows are written as the fused multiply-adds OpenBLAS's matrix-vector
    kernel forms them (the law was ``rotation(psi).T @ e`` before it was compiled; the floats
    are the same, tests/test_records_golden.py); the rest is the written order."""
    c, s = cos(eta[3]), sin(eta[3])
    p0, p1, p2 = eta_d[0] - eta[0], eta_d[1] - eta[1], eta_d[2] - eta[2]
    p3 = wrap_angle(eta_d[3] - eta[3])
    e0, e1 = fma(c, p0, s * p1), fma(-s, p0, c * p1)  # J(psi)^T on (x, y)
    u_c, v_c = rotate_k(cos(p3), sin(p3), nu_d[0], nu_d[1])  # J(e_psi) nu_d
    out = np.empty(4)
    out[0], out[1] = u_c + k[0] * e0, v_c + k[0] * e1
    out[2], out[3] = nu_d[2] + k[1] * p2, nu_d[3] + k[2] * p3
    return out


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
