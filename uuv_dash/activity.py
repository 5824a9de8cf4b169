"""Which MPC constraints hold over the whole plan: 8 rows (each DOF's velocity and rate limit)
by Nc columns (the plan's steps), each at its lower bound (-1), inactive (0) or at its upper (+1).

Computed from a solution the MPC already has, no extra solve: the planned increments dnu(k)
(Nc, 4), their box bounds dnu_min/dnu_max (eq. 13) and the bounds of the absolute command rows,
h_l <= nu_c(k) - nu_prev <= h_u (eq. 12, with the "ramp back" widening of ``uuv_dash.mpc``).
"""

from __future__ import annotations

import numpy as np

from uuv_dash.config import DOF_NAMES
from uuv_dash.jit import kernel

Array = np.ndarray
ACTIVE_TOL = 1e-7
"""A bound counts as active within this distance (m/s, rad/s): PIQP meets bounds to ~1e-9."""
ROW_LABELS = tuple(f"{d} limit" for d in DOF_NAMES) + tuple(f"d{d} rate" for d in DOF_NAMES)
"""Row names of :func:`plan_activity`: rows 0-3 the absolute limit of u, v, w, r (eq. 12),
rows 4-7 their rate limit (eq. 13)."""
AT_LOWER, INACTIVE, AT_UPPER = -1, 0, 1


@kernel
def plan_activity(plan: Array, h_l: Array, h_u: Array, dnu_min: Array, dnu_max: Array,
                  tol: float) -> Array:
    """(8, Nc) int8 activity of a plan (module docstring).

    plan: (Nc, 4) increments dnu(k), m/s and rad/s per sample; h_l, h_u: (4 Nc,) bounds of
    sum_{j<=k} dnu(j) (stacked by step, then DOF); dnu_min, dnu_max: (4,). A bound within
    ``tol`` counts as active; if both of a row are (a band narrower than ``tol``), the upper wins.
    """
    nc = plan.shape[0]
    out = np.zeros((8, nc), dtype=np.int8)
    for d in range(4):
        cum = 0.0  # nu_c(k) - nu_prev
        for k in range(nc):
            step = plan[k, d]
            cum += step
            i = 4 * k + d
            if h_u[i] - cum <= tol:
                out[d, k] = AT_UPPER
            elif cum - h_l[i] <= tol:
                out[d, k] = AT_LOWER
            if dnu_max[d] - step <= tol:
                out[4 + d, k] = AT_UPPER
            elif step - dnu_min[d] <= tol:
                out[4 + d, k] = AT_LOWER
    return out


def first_step_flags(activity: Array) -> Array:
    """(2, 4) bool of the plan's first step, the layout of ``StepRecord.limits_active``: row 0
    the velocity limits, row 1 the rate limits, True where a bound (either side) holds."""
    return np.asarray(activity)[:, 0].reshape(2, 4) != 0
