"""A run's records in preallocated arrays: what the simulator writes each control period.

The compiled period kernel writes a period's record straight into one row of a float array
allocated for the whole run (``RunLog.rows``, the layout of :func:`columns`); the Python objects
a period makes (the outer controller's result, the status, the 6-DOF fields) go into lists
beside it. A :class:`StepRecord` is built from a row only when someone asks for one, its arrays
views of the row; :class:`Records`, what ``Simulation.run`` returns, gives whole columns
(``column``) to the metrics and the CSV without building a record per period. Each record
field's values are the floats the period kernel computed, bit for bit
(``tests/test_records_golden.py``).

Why: every array a compiled kernel returns is boxed into a fresh numpy array (~0.5 us each,
13 per period), and a record of 20 fields plus its stacking for the metrics cost more than the
plant's own arithmetic (docs/performance.md).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, overload

import numpy as np

from uuv_dash.divergence import verdict
from uuv_dash.jit import kernel

Array = np.ndarray


@dataclass(frozen=True)
class StepRecord:
    """One control period, ending at time ``t`` (s). Vectors are (4,) unless noted."""

    t: float
    eta: Array
    """True pose at the end of the period."""
    nu: Array
    eta_d: Array
    """Reference pose at ``t``."""
    nu_d: Array
    nu_cmd: Array
    """Velocity command applied in this period (NaN for pid)."""
    dnu_cmd: Array
    """Change of the command from the previous period: the speed jump."""
    tau: Array
    """Mean demanded generalised force over the period."""
    thrust: Array
    """(N,) demanded normalised thrust, the signed value at its peak |.| within the period."""
    sat_steps: Array
    """(N,) inner steps of this period in which |demanded thrust| > 1."""
    predicted: Array | None
    """(Np + 1, 4) MPC predicted pose over the horizon, None for the baselines."""
    solve_time_s: float
    """The outer controller's solver time (PIQP's own for the MPC)."""
    step_time_s: float
    """Wall time of the whole outer step."""
    status: str
    iterations: int
    s: Array
    """SMC sliding variable at the end of the period (zeros for pid)."""
    tau_est: Array
    """SMC adaptive estimate at the end of the period (zeros for pid)."""
    limits_active: Array = field(default_factory=lambda: np.zeros((2, 4), dtype=bool))
    """(2, 4) bool per DOF: row 0, the command is at its absolute limit (eq. 12, or at the bound
    it ramps back along); row 1, its change is at the rate limit (eq. 13). The MPC's active
    bounds of its first step; all False for the baselines, which have no limits."""
    tau_delivered: Array = field(default_factory=lambda: np.zeros(4))
    """Mean generalised force the thrusters delivered over the period, B (e * f), (4,)."""
    tau_error_sq: Array = field(default_factory=lambda: np.zeros(4))
    """Sum over the period's inner steps of (delivered - demanded tau)^2 per DOF (4,)."""
    thrust_delivered: Array = field(default_factory=lambda: np.zeros(5))
    """(5,) delivered normalised thrust e_i f_i / f_max, the signed value at its peak |.|."""
    efficiency: Array = field(default_factory=lambda: np.ones(5))
    """(5,) the thrusters' efficiencies in the period's last inner step (docs/plant.md)."""
    activity: Array | None = None
    """(8, Nc) int8 the MPC's constraint activity over its whole plan (``uuv_dash.activity``),
    None for the baselines."""
    eta6: Array | None = None
    """Under plant.model 6dof: the whole pose (x, y, z, phi, theta, psi) and velocity (6,);
    None under 4dof."""
    nu6: Array | None = None
    roll_pitch: Array | None = None
    """Under 6dof: the largest |phi| and |theta| (rad) within the period (2,)."""


# The columns of a row: t, then 4-vectors, then the saturation flag, then N-vectors.
VECTORS4 = ("eta", "nu", "eta_d", "nu_d", "nu_cmd", "dnu_cmd", "tau", "s", "tau_est",
            "sigma1", "sigma2", "integral", "tau_delivered", "tau_error_sq")
"""The row's 4-vectors in their order after ``t``: the record's, and the period's new SMC
integrators and PID integral (the state the next period starts from)."""
VECTORS_N = ("thrust", "sat_steps", "thrust_delivered", "efficiency")
SATURATED = 1 + 4 * len(VECTORS4)
"""The column of the anti-windup flag (0 or 1) the period left."""


def columns(n_thrusters: int) -> dict[str, slice]:
    """Where each field sits in a row, for ``n_thrusters`` thrusters."""
    out = {"t": slice(0, 1)}
    for i, name in enumerate(VECTORS4):
        out[name] = slice(1 + 4 * i, 5 + 4 * i)
    out["saturated"] = slice(SATURATED, SATURATED + 1)
    for i, name in enumerate(VECTORS_N):
        out[name] = slice(SATURATED + 1 + n_thrusters * i, SATURATED + 1 + n_thrusters * (i + 1))
    return out


def width(n_thrusters: int) -> int:
    """Floats per row."""
    return SATURATED + 1 + len(VECTORS_N) * n_thrusters


_COL = {name: 1 + 4 * i for i, name in enumerate(VECTORS4)}
ETA, NU, ETA_D, NU_D, NU_CMD, DNU = (_COL[n] for n in ("eta", "nu", "eta_d", "nu_d", "nu_cmd",
                                                       "dnu_cmd"))
TAU, S, TAU_EST, SIGMA1, SIGMA2, INTEGRAL = (_COL[n] for n in ("tau", "s", "tau_est", "sigma1",
                                                               "sigma2", "integral"))
TAU_DELIVERED, TAU_ERROR_SQ = _COL["tau_delivered"], _COL["tau_error_sq"]
THRUST = SATURATED + 1
"""The first N-vector's column; the others follow it N apart (``VECTORS_N``)."""


@kernel
def store(row: Array, t: float, eta_d: Array, nu_d: Array, cmd: Array, prev_cmd: Array,
          efficiency: Array, n_inner: int, tau_sum: Array, delivered_sum: Array,
          saturated: bool) -> int:
    """The record fields of a period that its kernel did not write into ``row`` (the layout of
    :func:`columns`): ``t`` (s), the reference ``eta_d``, ``nu_d`` (4,) at t, the command
    ``cmd`` and its change from ``prev_cmd``, the last inner step's ``efficiency`` (N,), the
    means of the demanded and delivered force from their sums over the ``n_inner`` steps,
    the anti-windup flag. Returns the divergence verdict of the row's eta and nu
    (:func:`~uuv_dash.divergence.verdict`)."""
    row[0] = t
    n = efficiency.shape[0]
    for j in range(4):
        row[ETA_D + j] = eta_d[j]
        row[NU_D + j] = nu_d[j]
        row[NU_CMD + j] = cmd[j]
        row[DNU + j] = cmd[j] - prev_cmd[j]
        row[TAU + j] = tau_sum[j] / n_inner
        row[TAU_DELIVERED + j] = delivered_sum[j] / n_inner
    row[SATURATED] = 1.0 if saturated else 0.0
    for k in range(n):
        row[THRUST + 3 * n + k] = efficiency[k]
    return verdict(row[ETA:ETA + 4], row[NU:NU + 4])


@kernel
def store_state(row: Array, eta: Array, nu: Array, sigma1: Array, sigma2: Array,
                tau_est: Array, integral: Array, s: Array, peak: Array, sat_steps: Array,
                error_sq: Array, delivered_peak: Array) -> None:
    """The period's new state and the fields its kernel writes (:func:`period.period_row`),
    for the periods run by a kernel that returns them instead (the 6-DOF plant, the qp
    allocation)."""
    n = peak.shape[0]
    for j in range(4):
        row[ETA + j] = eta[j]
        row[NU + j] = nu[j]
        row[SIGMA1 + j] = sigma1[j]
        row[SIGMA2 + j] = sigma2[j]
        row[TAU_EST + j] = tau_est[j]
        row[INTEGRAL + j] = integral[j]
        row[S + j] = s[j]
        row[TAU_ERROR_SQ + j] = error_sq[j]
    for k in range(n):
        row[THRUST + k] = peak[k]
        row[THRUST + n + k] = sat_steps[k]
        row[THRUST + 2 * n + k] = delivered_peak[k]


class RunLog:
    """The rows of up to ``capacity`` periods of ``n_thrusters`` thrusters, and their objects:
    ``plans`` (the outer controller's result or None), ``statuses``, ``six`` (the 6-DOF fields
    or None). ``used`` rows are filled."""

    def __init__(self, capacity: int, n_thrusters: int) -> None:
        self.rows = np.zeros((capacity, width(n_thrusters)))
        self.cols = columns(n_thrusters)
        self.plans: list[Any] = []
        self.statuses: list[str] = []
        self.six: list[dict[str, Array] | None] = []
        self.used = 0

    def record(self, i: int) -> StepRecord:
        """Row ``i`` as a record (its arrays are views of the row)."""
        r, c = self.rows[i], self.cols
        plan, six = self.plans[i], self.six[i] or {}
        common = dict(
            t=float(r[0]), eta=r[c["eta"]], nu=r[c["nu"]], eta_d=r[c["eta_d"]],
            nu_d=r[c["nu_d"]], nu_cmd=r[c["nu_cmd"]], dnu_cmd=r[c["dnu_cmd"]],
            tau=r[c["tau"]], thrust=r[c["thrust"]],
            sat_steps=r[c["sat_steps"]].astype(np.int64), status=self.statuses[i],
            s=r[c["s"]], tau_est=r[c["tau_est"]], tau_delivered=r[c["tau_delivered"]],
            tau_error_sq=r[c["tau_error_sq"]], thrust_delivered=r[c["thrust_delivered"]],
            efficiency=r[c["efficiency"]], **six)
        if plan is None:
            return StepRecord(predicted=None, solve_time_s=0.0, step_time_s=0.0, iterations=0,
                              limits_active=_NO_LIMITS, **common)
        return StepRecord(predicted=plan.predicted_eta, solve_time_s=float(plan.solve_time_s),
                          step_time_s=float(plan.step_time_s), iterations=int(plan.iterations),
                          limits_active=limits_active(plan), activity=plan.activity, **common)


_NO_LIMITS = np.zeros((2, 4), dtype=bool)
_NO_LIMITS.setflags(write=False)  # shared by every record without an outer controller


def limits_active(plan: Any) -> Array:
    """StepRecord.limits_active of an outer controller's result (all False without limits)."""
    if plan.active_nu is None or plan.active_dnu is None:
        return np.zeros((2, 4), dtype=bool)
    return np.array((plan.active_nu[0], plan.active_dnu[0]))  # np.stack, without its checks


class Records(Sequence[StepRecord]):
    """The records of a run: a sequence of :class:`StepRecord` (each built on first access and
    kept), and whole fields at once (:meth:`column`), read from the log's arrays."""

    def __init__(self, parts: list[tuple[RunLog, int, int]]) -> None:
        self._parts = [(log, a, b) for log, a, b in parts if b > a]
        self._index = [(log, i) for log, a, b in self._parts for i in range(a, b)]
        self._built: dict[int, StepRecord] = {}

    def __len__(self) -> int:
        return len(self._index)

    @overload
    def __getitem__(self, i: int) -> StepRecord: ...

    @overload
    def __getitem__(self, i: slice) -> list[StepRecord]: ...

    def __getitem__(self, i: int | slice) -> StepRecord | list[StepRecord]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError("record index out of range")
        rec = self._built.get(i)
        if rec is None:
            log, row = self._index[i]
            rec = self._built[i] = log.record(row)
        return rec

    def __iter__(self) -> Iterator[StepRecord]:
        return (self[i] for i in range(len(self)))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Sequence) and list(self) == list(other)

    __hash__ = None  # type: ignore[assignment]

    def __add__(self, other: Sequence[StepRecord]) -> list[StepRecord]:
        return [*self, *other]

    def __radd__(self, other: Sequence[StepRecord]) -> list[StepRecord]:
        return [*other, *self]

    def __repr__(self) -> str:
        return f"Records({len(self)} periods)"

    def column(self, name: str) -> Array:
        """One field of every record as a float array (n, ...), the values
        ``np.array([getattr(r, name) for r in records], dtype=float)`` gives."""
        if name in ("eta", "nu", "eta_d", "nu_d", "nu_cmd", "dnu_cmd", "tau", "s", "tau_est",
                    "tau_delivered", "tau_error_sq", "thrust", "sat_steps",
                    "thrust_delivered", "efficiency", "t"):
            parts = [log.rows[a:b, log.cols[name]] for log, a, b in self._parts]
            out = np.concatenate(parts) if parts else np.zeros((0, 4))
            return out[:, 0].copy() if name == "t" else out
        if name in ("solve_time_s", "step_time_s"):
            return np.array([0.0 if p is None else float(getattr(p, name))
                             for p in self.plans()], dtype=float)
        return np.array([getattr(r, name) for r in self], dtype=float)

    @property
    def six_dof(self) -> bool:
        """True if any period ran on the 6-DOF plant (its records have ``roll_pitch``)."""
        return any(x is not None for log, a, b in self._parts for x in log.six[a:b])

    def arrays(self) -> dict[str, Any]:
        """``records.record_arrays`` of these records (4-DOF runs): the same arrays, from the
        log's columns."""
        out: dict[str, Any] = {name: self.column(name) for name in
                               ("eta", "eta_d", "nu", "nu_cmd", "tau", "thrust")}
        out["t"] = self.column("t")
        no = np.zeros((2, 4), dtype=bool)
        out["limits_active"] = np.array([no if p is None else limits_active(p)
                                         for p in self.plans()], dtype=bool
                                        ).reshape(len(self), 2, 4)
        out["solve_time_ms"] = self.column("solve_time_s") * 1e3
        out["status"] = self.statuses()
        return out

    def plans(self) -> list[Any]:
        """The outer controller's result of every period (None without one)."""
        return [log.plans[i] for log, a, b in self._parts for i in range(a, b)]

    def statuses(self) -> list[str]:
        """Every period's status."""
        return [log.statuses[i] for log, a, b in self._parts for i in range(a, b)]
