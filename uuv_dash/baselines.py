"""Baselines of the paper's comparison (forms not given in the paper; docs/paper.md §Baselines).

* Backstepping: a kinematic law producing a velocity command for the same SMC inner loop.
  With e = J(psi)^T (eta_d - eta) and Lyapunov V = 1/2 e'e, k1 = k2 = k3 = 12 reproduces the
  paper's speed jumps (spiral, t = 0: u_c = -11.5 m/s, v_c = -12 m/s).
* PID: a force-level PID on the earth-frame pose error rotated into the body frame,
  tau = J(psi)^T (kp e + ki int e + kd (eta_d_dot - J(psi) nu)), run at the inner step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from uuv_dash.config import BacksteppingConfig, PidConfig
from uuv_dash.reference import Reference
from uuv_dash.vehicle import rotation, ssa

Array = np.ndarray


def pose_error(eta_d: Array, eta: Array) -> Array:
    """eta_d - eta (4,) with the heading error wrapped to [-pi, pi)."""
    e = eta_d - eta
    e[3] = ssa(e[3])
    return e


@dataclass(frozen=True)
class PlanResult:
    """What an outer (velocity) controller returns; the MPC's result has the same fields."""

    nu_cmd: Array
    """Velocity command (4,) for the coming control period."""
    predicted_eta: Array | None = None
    status: str = "ok"
    iterations: int = 0
    solve_time_s: float = 0.0
    step_time_s: float = 0.0


class Backstepping:
    """Kinematic backstepping velocity law (no limits: that is the paper's point)."""

    def __init__(self, cfg: BacksteppingConfig) -> None:
        self.k = np.asarray(cfg.k)

    def command(self, eta_d: Array, nu_d: Array, eta: Array) -> Array:
        """u_c, v_c, w_c, r_c (4,) from the body-frame pose error."""
        e = rotation(eta[3]).T @ pose_error(eta_d, eta)
        ce, se = np.cos(e[3]), np.sin(e[3])
        k1, k2, k3 = self.k
        return np.array([nu_d[0] * ce - nu_d[1] * se + k1 * e[0],
                         nu_d[0] * se + nu_d[1] * ce + k1 * e[1],
                         nu_d[2] + k2 * e[2],
                         nu_d[3] + k3 * e[3]])

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> PlanResult:
        """Outer-controller interface shared with the MPC."""
        start = time.perf_counter()
        eta_d, _, nu_d = reference.at(t)
        cmd = self.command(eta_d, nu_d, eta)
        elapsed = time.perf_counter() - start
        return PlanResult(cmd, solve_time_s=elapsed, step_time_s=elapsed)


class Pid:
    """Force-level PID; its integral is the only state (kept in the object, reset by ``reset``)."""

    def __init__(self, cfg: PidConfig) -> None:
        self.kp, self.ki, self.kd = (np.asarray(g) for g in (cfg.kp, cfg.ki, cfg.kd))
        self.integral = np.zeros(4)

    def reset(self) -> None:
        self.integral = np.zeros(4)

    def force(self, eta_d: Array, eta_d_dot: Array, eta: Array, nu: Array, dt: float) -> Array:
        """tau (4,) for one inner step of ``dt`` seconds."""
        e = pose_error(eta_d, eta)
        j = rotation(eta[3])
        tau = j.T @ (self.kp * e + self.ki * self.integral + self.kd * (eta_d_dot - j @ nu))
        self.integral = self.integral + dt * e
        return tau
