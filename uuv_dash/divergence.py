"""The one divergence rule: when a plant state can no longer be trusted.

``Simulation.step`` applies it to the state at the end of every control period and gives the
period the status ``"diverged"``; everything else reads that verdict rather than judging the
state itself: ``metrics`` (``"diverged"``), the batch engine (the run's status), ``tune`` (its
no-divergence constraint), ``calibrate`` (a diverged run has no table), the CLI's exit code 3,
the dashboard's live run and its preview (they halt with :attr:`Simulation.divergence`).

Two ways to diverge: a state that is not finite (overflow, a NaN from the solver or the plant),
and a finite state beyond any vehicle's reach: an unstable gain can grow the state by orders of
magnitude per period for many periods before it overflows, and such a run must not count as
"ok" in a tuning trial while the dashboard halts it.
"""

from __future__ import annotations

import math

import numpy as np

from uuv_dash.jit import kernel

MAX_DISTANCE = 1e5
"""m: a position (x, y or z, earth frame) farther than this from the origin is a blow-up."""
MAX_SPEED = 1e3
"""m/s or rad/s: a body velocity beyond this is a blow-up."""
NOT_FINITE = "plant state is not finite"
BLEW_UP = "plant state blew up (beyond 1e5 m or 1e3 m/s)"


def divergence(eta: np.ndarray, nu: np.ndarray) -> str:
    """Why the plant state (``eta``: pose, positions first, m and rad; ``nu``: body velocity,
    m/s and rad/s) cannot be trusted: :data:`NOT_FINITE`, :data:`BLEW_UP`, or "" if it can."""
    return REASONS[verdict(np.asarray(eta, dtype=float), np.asarray(nu, dtype=float))]


@kernel
def verdict(eta: np.ndarray, nu: np.ndarray) -> int:
    """The rule as a code, for compiled callers (the simulator's record rows): 0 (trusted),
    1 (:data:`NOT_FINITE`) or 2 (:data:`BLEW_UP`); :data:`REASONS` names them."""
    for v in eta:
        if not math.isfinite(v):
            return 1
    for v in nu:
        if not math.isfinite(v):
            return 1
    for j in range(min(3, eta.shape[0])):
        if abs(eta[j]) > MAX_DISTANCE:
            return 2
    for v in nu:
        if abs(v) > MAX_SPEED:
            return 2
    return 0


REASONS = ("", NOT_FINITE, BLEW_UP)
""":func:`verdict`'s codes as :func:`divergence`'s reasons."""
