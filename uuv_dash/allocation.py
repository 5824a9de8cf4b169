"""Thrust allocation for the FALCON's five thrusters: tau = B f, f = B^+ tau.

Layout (docs/paper.md; inferred from the signs of the paper's Tables 2 and 3):
T1 front-port (+lx, -ly), T2 front-starboard (+lx, +ly), T3 rear-starboard (-lx, +ly),
T4 rear-port (-lx, -ly), each at +-alpha from the surge axis; T5 central and vertical.
x forward, y starboard, z down (NED body axes); N positive turns the bow to starboard.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from uuv_dash.config import ThrusterConfig

Array = np.ndarray


def thrust_matrix(cfg: ThrusterConfig) -> Array:
    """B, shape (4, 5): thruster forces (N) -> generalised force tau = [X, Y, Z, N]."""
    a = np.deg2rad(cfg.alpha_deg)
    c, s = np.cos(a), np.sin(a)
    arm = cfg.lx * s + cfg.ly * c  # yaw moment arm of every horizontal thruster
    return np.array([
        [c, c, c, c, 0.0],
        [s, -s, s, -s, 0.0],
        [0.0, 0.0, 0.0, 0.0, 1.0],
        [arm, -arm, -arm, arm, 0.0],
    ])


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


class Thrusters:
    """Pseudo-inverse allocation with optional saturation of the applied thrust."""

    def __init__(self, cfg: ThrusterConfig) -> None:
        self.cfg = cfg
        self.B = thrust_matrix(cfg)
        self.B_pinv = np.linalg.pinv(self.B)
        self.f_max = cfg.f_max
        self._rows = tuple(tuple(row) for row in self.B.tolist())  # for allocate_floats
        self._pinv_rows = tuple(tuple(row) for row in self.B_pinv.tolist())

    def allocate(self, tau: Array) -> Allocation:
        """Allocate tau (4,) to the five thrusters; the demand is kept whatever happens."""
        f = self.B_pinv @ tau
        applied = np.clip(f, -self.f_max, self.f_max) if self.cfg.saturate else f
        tau_applied = tau if applied is f else self.B @ applied
        return Allocation(f, applied, tau_applied, f / self.f_max)

    def allocate_floats(self, tau: Sequence[float]) -> tuple[list[float], Sequence[float]]:
        """:meth:`allocate` on plain floats for the simulator's inner loop: (normalised demand
        (5), delivered tau (4)), the same arithmetic written out (numpy's cost per call on
        these tiny matrices is many times the work)."""
        t0, t1, t2, t3 = tau
        f = [b0 * t0 + b1 * t1 + b2 * t2 + b3 * t3 for b0, b1, b2, b3 in self._pinv_rows]
        f_max = self.f_max
        norm = [x / f_max for x in f]
        if not self.cfg.saturate:
            return norm, tau
        # a NaN demand stays NaN, as np.clip leaves it
        a0, a1, a2, a3, a4 = [f_max if x > f_max else -f_max if x < -f_max else x for x in f]
        return norm, [b0 * a0 + b1 * a1 + b2 * a2 + b3 * a3 + b4 * a4
                      for b0, b1, b2, b3, b4 in self._rows]

    def max_tau(self) -> Array:
        """Largest pure force per DOF (4,) reachable without saturating any thruster."""
        return self.f_max / np.abs(self.B_pinv).max(axis=0)
