"""Thrust allocation for the FALCON's five thrusters: tau = B f, f = B^+ tau.

Layout (docs/paper.md; inferred from the signs of the paper's Tables 2 and 3):
T1 front-port (+lx, -ly), T2 front-starboard (+lx, +ly), T3 rear-starboard (-lx, +ly),
T4 rear-port (-lx, -ly), each at +-alpha from the surge axis; T5 central and vertical.
x forward, y starboard, z down (NED body axes); N positive turns the bow to starboard.
"""

from __future__ import annotations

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

    def allocate(self, tau: Array) -> Allocation:
        """Allocate tau (4,) to the five thrusters; the demand is kept whatever happens."""
        f = self.B_pinv @ tau
        applied = np.clip(f, -self.f_max, self.f_max) if self.cfg.saturate else f
        tau_applied = tau if applied is f else self.B @ applied
        return Allocation(f, applied, tau_applied, f / self.f_max)

    def max_tau(self) -> Array:
        """Largest pure force per DOF (4,) reachable without saturating any thruster."""
        return self.f_max / np.abs(self.B_pinv).max(axis=0)
