"""A run's records as CSV: one row per control sample, the columns of ``docs/cli.md``.

The rows are written from the records' arrays (``record_arrays``), so a recording read back
(``uuv_dash.recording.reader``, the same arrays) gives the very same CSV.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from uuv_dash.config import DOF_NAMES

if TYPE_CHECKING:
    from uuv_dash.sim import StepRecord


def csv_columns(n_thrusters: int = 5, six_dof: bool = False) -> list[str]:
    """The CSV's columns for a vehicle of ``n_thrusters`` thrusters: one ``T<i>`` each; under
    the 6-DOF plant ``eta_phi``, ``eta_theta``, ``nu_p`` and ``nu_q`` follow them."""
    cols = (["t"] + [f"eta_{n}" for n in ("x", "y", "z", "psi")]
            + [f"eta_d_{n}" for n in ("x", "y", "z", "psi")]
            + [f"nu_{n}" for n in DOF_NAMES] + [f"nu_cmd_{n}" for n in DOF_NAMES]
            + [f"tau_{n}" for n in ("X", "Y", "Z", "N")]
            + [f"T{i}" for i in range(1, n_thrusters + 1)])
    if six_dof:
        cols += ["eta_phi", "eta_theta", "nu_p", "nu_q"]
    return (cols + [f"at_nu_limit_{n}" for n in DOF_NAMES]
            + [f"at_dnu_limit_{n}" for n in DOF_NAMES] + ["solve_time_ms", "status"])


CSV_COLUMNS = csv_columns()
ARRAY_FIELDS = ("t", "eta", "eta_d", "nu", "nu_cmd", "tau", "thrust", "limits_active",
                "solve_time_ms", "status")
"""The record fields the CSV is made of (and, under the 6-DOF plant, ``roll_pitch_rates``:
(n, 4) phi, theta, p, q)."""


def record_arrays(records: Sequence[StepRecord]) -> dict[str, Any]:
    """``ARRAY_FIELDS`` of ``records`` stacked: (n,), (n, 4), (n, N), (n, 2, 4) and a list."""
    from uuv_dash.runlog import Records

    if isinstance(records, Records) and len(records) and not records.six_dof:
        return records.arrays()
    n_thr = len(records[0].thrust) if records else 5
    out: dict[str, Any] = {
        name: np.array([getattr(r, name) for r in records], dtype=float).reshape(
            len(records), *((n_thr,) if name == "thrust" else (4,)))
        for name in ("eta", "eta_d", "nu", "nu_cmd", "tau", "thrust")}
    out["t"] = np.array([r.t for r in records], dtype=float)
    out["limits_active"] = np.array([r.limits_active for r in records], dtype=bool
                                    ).reshape(len(records), 2, 4)
    out["solve_time_ms"] = np.array([r.solve_time_s * 1e3 for r in records], dtype=float)
    out["status"] = [r.status for r in records]
    if records and records[0].eta6 is not None:
        out["roll_pitch_rates"] = np.array(
            [[r.eta6[3], r.eta6[4], r.nu6[3], r.nu6[4]] for r in records], dtype=float)
    return out


def arrays_csv(arrays: dict[str, Any]) -> str:
    """One row per control sample (columns ``csv_columns(N)``) of ``record_arrays``-shaped
    arrays."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    six = "roll_pitch_rates" in arrays
    writer.writerow(csv_columns(arrays["thrust"].shape[1], six))
    nums = np.column_stack([arrays["t"], arrays["eta"], arrays["eta_d"], arrays["nu"],
                            arrays["nu_cmd"], arrays["tau"], arrays["thrust"],
                            *([arrays["roll_pitch_rates"]] if six else [])])
    limits = arrays["limits_active"].reshape(len(nums), 8).astype(int)
    for row, lim, solve, status in zip(nums, limits, arrays["solve_time_ms"],
                                       arrays["status"], strict=True):
        writer.writerow([repr(float(v)) for v in row] + [int(a) for a in lim]
                        + [repr(float(solve)), status])
    return buf.getvalue()


def records_csv(records: Sequence[StepRecord]) -> str:
    """One row per control sample (columns :func:`csv_columns` of the run's thrusters and
    plant)."""
    return arrays_csv(record_arrays(records))
