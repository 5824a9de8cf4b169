"""Thrust allocation for the FALCON's five thrusters: tau = B f, f = B^+ tau.

Layout (docs/paper.md; inferred from the signs of the paper's Tables 2 and 3):
T1 front-port (+lx, -ly), T2 front-starboard (+lx, +ly), T3 rear-starboard (-lx, +ly),
T4 rear-port (-lx, -ly), each at +-alpha from the surge axis; T5 central and vertical.
x forward, y starboard, z down (NED body axes); N positive turns the bow to starboard.
"""

from __future__ import annotations

import numpy as np

from uuv_dash.config import ThrusterConfig
from uuv_dash.jit import floats, kernel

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


class Thrusters:
    """Pseudo-inverse allocation with optional saturation of the applied thrust."""

    def __init__(self, cfg: ThrusterConfig) -> None:
        self.cfg = cfg
        self.B = floats(thrust_matrix(cfg))
        self.B_pinv = floats(np.linalg.pinv(self.B))
        self.f_max = cfg.f_max


@kernel
def allocate_thrust(tau: Array, B: Array, B_pinv: Array, f_max: float, saturate: bool,
                    f: Array, f_applied: Array, tau_applied: Array, norm: Array) -> None:
    """f = B^+ tau, clipped at +-f_max (N) if ``saturate``: writes the fields of
    :class:`Allocation` into f (5,), f_applied (5,), tau_applied = B f_applied (4,) and
    norm = f / f_max (5,). Without saturation f_applied is f and tau_applied is tau.

    ``B`` (4, 5), ``B_pinv`` (5, 4). The sums run in index order (a BLAS product may add in
    another order, which changes the last bit).
    """
    for i in range(5):
        f[i] = (B_pinv[i, 0] * tau[0] + B_pinv[i, 1] * tau[1] + B_pinv[i, 2] * tau[2]
                + B_pinv[i, 3] * tau[3])
        norm[i] = f[i] / f_max
        x = f[i]
        if saturate:  # a NaN demand stays NaN, as np.clip leaves it
            x = f_max if x > f_max else -f_max if x < -f_max else x
        f_applied[i] = x
    if not saturate:
        tau_applied[:] = tau
        return
    for j in range(4):
        tau_applied[j] = (B[j, 0] * f_applied[0] + B[j, 1] * f_applied[1]
                          + B[j, 2] * f_applied[2] + B[j, 3] * f_applied[3]
                          + B[j, 4] * f_applied[4])
