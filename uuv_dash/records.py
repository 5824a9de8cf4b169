"""A run's records as CSV: one row per control sample, the columns of ``docs/cli.md``."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence

import numpy as np

from uuv_dash.config import DOF_NAMES
from uuv_dash.sim import StepRecord

CSV_COLUMNS = (
    ["t"] + [f"eta_{n}" for n in ("x", "y", "z", "psi")]
    + [f"eta_d_{n}" for n in ("x", "y", "z", "psi")]
    + [f"nu_{n}" for n in DOF_NAMES] + [f"nu_cmd_{n}" for n in DOF_NAMES]
    + [f"tau_{n}" for n in ("X", "Y", "Z", "N")] + [f"T{i}" for i in range(1, 6)]
    + [f"at_nu_limit_{n}" for n in DOF_NAMES]
    + [f"at_dnu_limit_{n}" for n in DOF_NAMES]
    + ["solve_time_ms", "status"]
)


def records_csv(records: Sequence[StepRecord]) -> str:
    """One row per control sample (columns ``CSV_COLUMNS``)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for r in records:
        nums = np.concatenate([[r.t], r.eta, r.eta_d, r.nu, r.nu_cmd, r.tau, r.thrust])
        writer.writerow([repr(float(v)) for v in nums] + [int(a) for a in r.limits_active.ravel()]
                        + [repr(r.solve_time_s * 1e3), r.status])
    return buf.getvalue()
