"""Rolling history of one run and its immutable view (:class:`RunView`) for the render loop.

The simulation thread appends one :class:`~uuv_dash.sim.StepRecord` per control period to a
:class:`RunHistory`; :meth:`RunHistory.view` copies the rolling windows into fresh read-only
arrays, so a published view never changes behind the reader's back.

The windows are fixed-capacity numpy rings rather than ``deque`` s of small arrays: a view is
then one ``np.roll``-like copy per ring (microseconds) instead of stacking hundreds of rows on
every publish, and memory stays flat however long the run goes.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass

import numpy as np

from uuv_dash.config import RunConfig
from uuv_dash.metrics import limit_violations
from uuv_dash.sim import StepRecord
from uuv_dash.vehicle import ssa

Array = np.ndarray

_FIELDS = (("t", 1), ("eta", 4), ("eta_d", 4), ("nu", 4), ("nu_d", 4), ("nu_cmd", 4),
           ("dnu_cmd", 4), ("thrust", 0), ("tau", 4), ("tau_delivered", 4), ("attitude", 2))
"""One row of the signal ring (one control period): each field and its width (the thrust's
is the vehicle's number of thrusters)."""


def columns(n_thrusters: int) -> dict[str, tuple[int, int]]:
    """Field -> its (start, end) columns in a row, for a vehicle of ``n_thrusters``."""
    out, at = {}, 0
    for name, width in _FIELDS:
        width = width or n_thrusters
        out[name] = (at, at + width)
        at += width
    return out


class Ring:
    """Fixed-capacity FIFO of rows of ``width`` floats; the oldest row is dropped when full."""

    def __init__(self, capacity: int, width: int) -> None:
        self.buf = np.zeros((capacity, width))
        self.capacity = capacity
        self.count = 0  # rows appended in total

    def append(self, row: Array) -> None:
        """Store one row (width,)."""
        self.buf[self.count % self.capacity] = row
        self.count += 1

    def clear(self) -> None:
        self.count = 0

    def array(self) -> Array:
        """The stored rows, oldest first, as a new read-only array (n, width)."""
        n = min(self.count, self.capacity)
        start = self.count % self.capacity if self.count > self.capacity else 0
        if start:
            out = np.concatenate([self.buf[start:n], self.buf[:start]])
        else:
            out = self.buf[:n].copy()
        out.flags.writeable = False
        return out


@dataclass(frozen=True)
class RunView:
    """What the dashboard shows of one run (main or comparison). Arrays are read-only copies.

    Window arrays hold the last ``n`` control periods, oldest first; vectors are in the order
    (x, y, z, psi) for poses and (u, v, w, r) for velocities.
    """

    controller: str
    t: Array
    """(n,) sample times, s."""
    eta: Array
    """(n, 4) pose, m and rad (earth frame, z down)."""
    eta_d: Array
    """(n, 4) reference pose."""
    nu: Array
    """(n, 4) body velocity, m/s and rad/s."""
    nu_d: Array
    nu_cmd: Array
    """(n, 4) velocity command (NaN for the force-level PID)."""
    dnu_cmd: Array
    """(n, 4) command change per sample (the speed jump)."""
    thrust: Array
    """(n, N) demanded normalised thrust of the N thrusters; |.| > 1 means saturation."""
    error: Array
    """(n, 4) tracking error eta_d - eta, heading wrapped to [-pi, pi)."""
    trail: Array
    """(m, 3) travelled positions (a longer window than the plots')."""
    predicted: Array | None
    """(Np + 1, 4) latest MPC predicted pose, None for the baselines or before the first step."""
    steps: int
    """Control periods simulated since the last reset."""
    solve_p50: float
    """Median outer-controller solve time over the recent window, s (NaN before a step)."""
    solve_p95: float
    solve_max: float
    """Largest solve time since the reset, s."""
    step_p50: float
    """Median wall time of the whole outer step, s."""
    step_p95: float
    status: str
    """Solver status of the latest step ("" before the first)."""
    not_solved: int
    """Steps whose status was not a success."""
    failures: int
    """Solver failures reported by the simulation."""
    violations: int
    """Control samples whose command or its change left the limits by more than 1e-9."""
    peak_thrust: float
    """Largest |demanded normalised thrust| since the reset."""
    peak_thruster: int
    """Index (0..N-1) of the thruster that reached ``peak_thrust``."""
    halted: str
    """Why this run stopped stepping ("" while healthy)."""
    limits_binding: Array = dataclasses.field(default_factory=lambda: np.zeros((2, 4)))
    """(2, 4) share of the recent steps (the timing window) in which the command was at its
    absolute limit (row 0) or its change at the rate limit (row 1), per DOF u, v, w, r."""
    tau: Array = dataclasses.field(default_factory=lambda: np.zeros((0, 4)))
    """(n, 4) mean demanded generalised force per period (X, Y, Z in N, N in N m)."""
    tau_delivered: Array = dataclasses.field(default_factory=lambda: np.zeros((0, 4)))
    """(n, 4) mean force the thrusters delivered, B (e f) (docs/plant.md)."""
    activity: Array | None = None
    """(8, Nc) int8 constraint activity of the latest MPC plan (``uuv_dash.activity``), None
    for the baselines or before the first step."""
    attitude: Array = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    """(n, 2) roll and pitch (phi, theta, rad) at the end of each period; zeros on the 4-DOF
    plant, which has none."""
    peak_attitude: Array = dataclasses.field(default_factory=lambda: np.zeros(2))
    """(2,) the largest |roll| and |pitch| (rad) within any period since the reset."""
    now: int | None = None
    """Where "now" is in the window: None, its last sample (a live run, whose window ends
    now); an index into it for a replay, whose window also holds the periods after the
    replay's time, so that the plots show what comes around it with a cursor at ``t[now]``."""

    @property
    def _now(self) -> int:
        return -1 if self.now is None else self.now

    @property
    def eta_now(self) -> Array:
        """Latest pose (4,) (the replay's, at ``now``), or NaNs before the first step."""
        return self.eta[self._now] if len(self.t) else np.full(4, np.nan)

    @property
    def thrust_now(self) -> Array:
        """Latest demanded normalised thrust (N,), zeros before the first step."""
        return self.thrust[self._now] if len(self.t) else np.zeros(self.thrust.shape[1])

    @property
    def attitude_now(self) -> Array:
        """Latest roll and pitch (2,) in rad, zeros before the first step (or in a view that
        has none, e.g. a replay)."""
        return self.attitude[self._now] if len(self.attitude) else np.zeros(2)

    def past(self) -> RunView:
        """This view with its window cut at ``now`` (itself when ``now`` is its end): what
        a plot without a cursor draws (of a replay's window, the part up to its time)."""
        if self.now is None:
            return self
        end = self.now + 1
        cut = {name: getattr(self, name)[:end] for name in WINDOW_FIELDS}
        return dataclasses.replace(self, now=None, **cut)


WINDOW_FIELDS = ("t", "eta", "eta_d", "nu", "nu_d", "nu_cmd", "dnu_cmd", "thrust", "error",
                 "tau", "tau_delivered", "attitude")
""":class:`RunView`'s window arrays (one row per period of the window)."""


_OK_STATUS = ("ok", "solved")


class RunHistory:
    """Mutable history of one run; owned and written by the simulation thread only."""

    def __init__(self, controller: str, window: int = 400, trail: int = 4000,
                 timing_window: int = 600, n_thrusters: int = 5) -> None:
        self.controller = controller
        self.cols = columns(n_thrusters)
        self.signals = Ring(window, self.cols["attitude"][1])
        self.trail = Ring(trail, 3)
        self.solve_times: deque[float] = deque(maxlen=timing_window)
        self.step_times: deque[float] = deque(maxlen=timing_window)
        self.binding: deque[Array] = deque(maxlen=timing_window)
        self.clear()

    def clear(self, start: Array | None = None) -> None:
        """Forget everything (a reset); ``start`` (4,) seeds the trail with the initial pose."""
        self.signals.clear()
        self.trail.clear()
        self.solve_times.clear()
        self.step_times.clear()
        self.binding.clear()
        self.predicted: Array | None = None
        self.activity: Array | None = None
        self.status = ""
        self.not_solved = 0
        self.failures = 0
        self.violations = 0
        self.peak_thrust = 0.0
        self.peak_thruster = 0
        self.peak_attitude = np.zeros(2)
        self.solve_max = float("nan")
        self.halted = ""
        if start is not None:
            self.trail.append(np.asarray(start, dtype=float)[:3])

    def add(self, rec: StepRecord, cfg: RunConfig, failures: int) -> None:
        """Append one control period's record; ``cfg`` is the config it ran with."""
        attitude = np.zeros(2) if rec.eta6 is None else rec.eta6[3:5]
        row = np.concatenate([[rec.t], rec.eta, rec.eta_d, rec.nu, rec.nu_d, rec.nu_cmd,
                              rec.dnu_cmd, rec.thrust, rec.tau, rec.tau_delivered, attitude])
        if rec.roll_pitch is not None:  # the period's largest, not only its end
            self.peak_attitude = np.maximum(self.peak_attitude, rec.roll_pitch)
        self.signals.append(row)
        self.trail.append(rec.eta[:3])
        self.predicted = None if rec.predicted is None else np.array(rec.predicted, dtype=float)
        self.activity = rec.activity  # a fresh array per step, never written again
        self.solve_times.append(rec.solve_time_s)
        self.step_times.append(rec.step_time_s)
        self.binding.append(rec.limits_active)
        self.solve_max = (rec.solve_time_s if not self.solve_max >= rec.solve_time_s
                          else self.solve_max)
        self.status = rec.status
        self.not_solved += rec.status.lower() not in _OK_STATUS
        self.failures = failures
        self.violations += int(limit_violations(rec.nu_cmd[None], rec.dnu_cmd[None],
                                                cfg.limits)[0])
        peak = np.abs(rec.thrust)
        i = int(np.argmax(peak))
        if peak[i] > self.peak_thrust:
            self.peak_thrust, self.peak_thruster = float(peak[i]), i

    @property
    def steps(self) -> int:
        return self.signals.count

    def view(self) -> RunView:
        """An immutable copy for the render loop."""
        rows = self.signals.array()
        cols = {k: rows[:, a:b] for k, (a, b) in self.cols.items()}
        error = cols["eta_d"] - cols["eta"]
        error[:, 3] = ssa(error[:, 3])
        error.flags.writeable = False
        predicted = self.predicted
        if predicted is not None:
            predicted = predicted.copy()
            predicted.flags.writeable = False
        solve = np.asarray(self.solve_times)
        step = np.asarray(self.step_times)
        p50, p95 = np.percentile(solve, [50, 95]) if len(solve) else (np.nan, np.nan)
        s50, s95 = np.percentile(step, [50, 95]) if len(step) else (np.nan, np.nan)
        binding = (np.mean(np.asarray(self.binding), axis=0) if self.binding
                   else np.zeros((2, 4)))
        binding.flags.writeable = False
        return RunView(
            controller=self.controller, t=cols["t"][:, 0], eta=cols["eta"], eta_d=cols["eta_d"],
            nu=cols["nu"], nu_d=cols["nu_d"], nu_cmd=cols["nu_cmd"], dnu_cmd=cols["dnu_cmd"],
            thrust=cols["thrust"], error=error, trail=self.trail.array(), predicted=predicted,
            steps=self.steps, solve_p50=float(p50), solve_p95=float(p95),
            solve_max=self.solve_max, step_p50=float(s50), step_p95=float(s95),
            status=self.status, not_solved=self.not_solved, failures=self.failures,
            violations=self.violations, peak_thrust=self.peak_thrust,
            peak_thruster=self.peak_thruster, halted=self.halted, limits_binding=binding,
            tau=cols["tau"], tau_delivered=cols["tau_delivered"],
            activity=self.activity, attitude=cols["attitude"],
            peak_attitude=self.peak_attitude.copy(),
        )
