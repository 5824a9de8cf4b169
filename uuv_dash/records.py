"""A run's records as CSV: one row per control sample, the columns of ``docs/cli.md``."""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence

import numpy as np

from uuv_dash.config import DOF_NAMES
from uuv_dash.sim import StepRecord


def csv_columns(n_thrusters: int = 5, six_dof: bool = False) -> list[str]:
    """The CSV's columns: one ``T<i>`` per thruster; under the 6-DOF plant ``eta_phi``,
    ``eta_theta``, ``nu_p`` and ``nu_q`` follow the pose and velocity columns."""
    cols = (["t"] + [f"eta_{n}" for n in ("x", "y", "z", "psi")]
            + [f"eta_d_{n}" for n in ("x", "y", "z", "psi")]
            + [f"nu_{n}" for n in DOF_NAMES] + [f"nu_cmd_{n}" for n in DOF_NAMES]
            + [f"tau_{n}" for n in ("X", "Y", "Z", "N")]
            + [f"T{i}" for i in range(1, n_thrusters + 1)])
    if six_dof:
        cols += ["eta_phi", "eta_theta", "nu_p", "nu_q"]
    return (cols + [f"at_nu_limit_{n}" for n in DOF_NAMES]
            + [f"at_dnu_limit_{n}" for n in DOF_NAMES] + ["solve_time_ms", "status"])


CSV_COLUMNS = tuple(csv_columns())
"""The columns of a FALCON run on the 4-DOF plant."""


def records_csv(records: Sequence[StepRecord]) -> str:
    """One row per control sample (columns :func:`csv_columns` of the run's thrusters and
    plant)."""
    six = bool(records) and records[0].eta6 is not None
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(csv_columns(len(records[0].thrust) if records else 5, six))
    for r in records:
        parts = [[r.t], r.eta, r.eta_d, r.nu, r.nu_cmd, r.tau, r.thrust]
        if six:
            assert r.eta6 is not None and r.nu6 is not None
            parts.append([r.eta6[3], r.eta6[4], r.nu6[3], r.nu6[4]])
        nums = np.concatenate(parts)
        writer.writerow([repr(float(v)) for v in nums] + [int(a) for a in r.limits_active.ravel()]
                        + [repr(r.solve_time_s * 1e3), r.status])
    return buf.getvalue()
