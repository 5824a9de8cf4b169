"""The closed loop: outer controller -> (SMC) -> allocation -> plant, one control period a step.

Pure and deterministic: no threads, no wall clock in the dynamics (compute times are only
measured and recorded). ``Simulation.step`` advances one control period T = ``mpc.sample_time``:

* ``mpc-smc`` / ``backstepping``: the outer controller turns the measured pose into a velocity
  command nu_c once per period; the adaptive SMC turns it into tau at every inner step,
  with nu_c ramped across the period (``smc.command_hold == "ramp"``) or held;
* ``pid``: a force-level PID at every inner step (it has no velocity command: nu_cmd is NaN).

The inner steps of a period run as one compiled kernel, ``period.period_row``, which calls the
pieces' own kernels (``smc_law``, ``pid_force``, ``allocate_units``, ``rk4_step``: the
same code their array APIs wrap) and writes the period's record into a row of arrays
preallocated for the run (``uuv_dash.runlog``: ``run`` returns them as ``Records``, ``step``
builds the one ``StepRecord``); with the ``qp`` allocation the same steps run from Python
(PIQP is called from Python; docs/plant.md), and the 6-DOF plant has its own kernel
(``period6``). The outer controller and the noise draw stay in Python.

Measurement noise (seeded) corrupts what the controllers see, never the plant's own state.
"""

from __future__ import annotations

import bisect
import math
import time
from typing import Any

import numpy as np

from uuv_dash import runlog
from uuv_dash.allocation import QpAllocator, Thrusters, allocate_units, known_pinv
from uuv_dash.baselines import Pid, pid_force, pose_error
from uuv_dash.changes import Change, classify
from uuv_dash.config import RunConfig, for_controller
from uuv_dash.controllers import OuterController, OuterResult
from uuv_dash.divergence import REASONS
from uuv_dash.events import disturbance, efficiencies
from uuv_dash.jit import floats, prune_stale_caches
from uuv_dash.period import (
    PeriodInput,
    PeriodOutput,
    PeriodParams,
    PeriodState,
    _period_steps,
    period_row,
    thrust_summary,
)
from uuv_dash.period6 import period6
from uuv_dash.plant6 import Plant6
from uuv_dash.reference import make_reference
from uuv_dash.registry import CONTROLLERS
from uuv_dash.runlog import Records, RunLog, StepRecord, limits_active, store, store_state
from uuv_dash.smc import AdaptiveSmc, SmcState, smc_law
from uuv_dash.vehicle import VehicleModel, rk4_step

Array = np.ndarray


class DivergedError(RuntimeError):
    """The plant state diverged (``divergence``); the run cannot go on (reset recovers)."""


class Simulation:
    """A closed-loop run of ``cfg``; ``controller`` overrides ``cfg.controller`` (comparisons).
    The controller is any entry of :data:`~uuv_dash.registry.CONTROLLERS`.

    ``cfg`` is kept as given (``self.cfg``: what changes are classified against); the plant,
    the inner loop and the controller are built from ``self.run_cfg``, ``cfg`` with the
    running controller's ``controller_overrides`` applied (a calibrated preset's gains for
    backstepping, say), so every caller, the dashboard's comparison run included, runs a
    controller with the values its preset declares for it."""

    def __init__(self, cfg: RunConfig, controller: str | None = None) -> None:
        self._override = controller
        self._start(cfg)

    def _start(self, cfg: RunConfig) -> None:
        """A new controller and the rest of ``cfg``'s components, at t = 0."""
        self.controller = self._override or cfg.controller
        self.spec = CONTROLLERS[self.controller]
        self.cfg = cfg
        self.run_cfg = for_controller(cfg, self.controller)
        self.outer: OuterController | None = self.spec.make(self.run_cfg)
        self._build(self.run_cfg)
        self.reset()

    # -- configuration -----------------------------------------------------------------------

    def _build(self, cfg: RunConfig) -> None:
        """The plant, the model, the allocation, the reference, the SMC or the PID of ``cfg``
        and the inner loop's constants; the PID's integral is kept."""
        integral = getattr(getattr(self, "pid", None), "integral", None)
        self.pid = Pid(cfg.pid) if self.spec.inner == "pid" else None
        if self.pid is not None and integral is not None:
            self.pid.integral = integral
        d = cfg.disturbance
        self.plant = VehicleModel.from_config(cfg.vehicle)
        self.model = VehicleModel.from_config(cfg.vehicle, 1.0 + d.mass_mismatch,
                                              1.0 + d.damping_mismatch)
        self.thrusters = Thrusters(cfg.thrusters, cfg.units)
        # the 6-DOF truth model (plant.model "6dof"); the 4-DOF one otherwise
        self.plant6 = Plant6(cfg.vehicle_data) if cfg.plant.model == "6dof" else None
        self.reference = make_reference(cfg.reference)
        self.smc = AdaptiveSmc(cfg.smc, self.model)
        self.current = np.asarray(d.current, dtype=float)
        self.tau_d = np.asarray(d.tau, dtype=float)
        # measurement noise std (4,) of eta and of nu, None for a channel without noise
        self._noise_std = tuple(np.asarray(std, dtype=float) if any(std) else None
                                for std in (d.noise_eta_std, d.noise_nu_std))
        self._noisy = any(std is not None for std in self._noise_std)
        self._width = runlog.width(self.thrusters.n)
        th, alloc = self.thrusters, cfg.thrusters
        self._params = PeriodParams(
            cfg.inner_steps, cfg.sim.inner_dt, self.pid is not None,
            cfg.smc.command_hold == "ramp", cfg.smc.feedforward, self.smc.gains,
            _PID_OFF if self.pid is None else self.pid.gains, self.plant.coefficients,
            th.B, th.slots, th.f_lo, th.f_hi, alloc.saturate, alloc.allocation == "scaled")
        # The QP runs in Python at every inner step (the slower path); without saturation there
        # are no bounds, and its solution is its pseudo-inverse, which the compiled path applies.
        # K and M, where allocated, are held at zero with the largest of the weights.
        weights = np.full(th.B.shape[0], max(alloc.allocation_weights))
        weights[th.slots] = alloc.allocation_weights
        self.qp = QpAllocator(th.B, th.f_hi, weights, f_min=th.f_lo) \
            if alloc.allocation == "qp" else None
        self._steps = self._period_qp if self.qp is not None and alloc.saturate \
            else _period_steps
        self._pinvs: dict[bytes, Array] = {}  # the allocation's pseudo-inverse per known health
        self._static_rows: dict[tuple[int, int], tuple[Array, Array, Array, Array]] = {}
        self._event_times = sorted(ev.at for ev in cfg.faults.events)
        # no schedule and no fault event: the same rows in every period, per inner step count
        self._fixed_rows: dict[int, tuple[Array, Array, Array, Array]] | None = \
            {} if not cfg.disturbance.schedule and not self._event_times else None

    def set_config(self, cfg: RunConfig) -> Change:
        """Apply a new config at a step boundary as :func:`~uuv_dash.changes.classify` says,
        and return its class: ``hot`` and ``rebuild`` keep the state (t, eta, nu, the SMC and
        PID integrators, the controller's plan; a rebuild restarts the time grid at the
        current t), ``restart`` goes back to t = 0 with a new controller.

        A comparison run (``controller`` given) keeps its own controller whatever
        ``cfg.controller`` says.
        """
        change = classify(self.cfg, cfg)
        if change is Change.NONE:
            return change
        if change is Change.RESTART:
            self._start(cfg)
            return change
        if change is Change.REBUILD:  # the period changed: count steps from here
            self._t0, self.k = self.t, 0
        self.cfg = cfg
        self.run_cfg = for_controller(cfg, self.controller)
        self._build(self.run_cfg)
        if self.outer is not None:
            self.outer.configure(self.run_cfg)
        return change

    def reset(self) -> None:
        """Back to the initial state at t = 0, with the noise generator re-seeded."""
        ic = self.cfg.initial_state
        self.t = 0.0
        self._t0 = 0.0  # t = _t0 + k T: exact multiples of T, rebased when T changes
        self.k = 0
        self.eta = np.array(ic.eta4, dtype=float)
        self.nu = np.array(ic.nu4, dtype=float)
        # the 6-DOF plant's state [eta (6), nu (6), thrust (N)], thrusters at rest
        self.x6 = np.concatenate((ic.eta6, ic.nu6, np.zeros(self.thrusters.n))) \
            if self.plant6 is not None else None
        self.nu_cmd = self.nu.copy()  # the "previous command" at t = 0 is the current velocity
        self.smc_state = SmcState()
        self._log: RunLog | None = None  # the records' rows: a new run, a new log
        self._saturated = False
        self.rng = np.random.default_rng(self.cfg.sim.seed)
        self.diverged = False
        self.divergence = ""
        """Why the run diverged (``divergence.divergence``; "" while it has not)."""
        if self.pid is not None:
            self.pid.reset()
        if self.outer is not None:
            self.outer.reset()

    @property
    def done(self) -> bool:
        """True once the configured duration has been simulated."""
        return self.t >= self.cfg.sim.duration - 1e-9

    @property
    def failures(self) -> int:
        """Outer-controller solver failures so far (MPC only)."""
        return int(getattr(self.outer, "failures", 0))  # not part of the controller Protocol

    # -- stepping ----------------------------------------------------------------------------

    def _noise(self, n: int) -> tuple[Array, Array]:
        """The measurement noise of one period, for eta and for nu: (n, 4) each, row 0 for the
        outer controller's measurement and row i for inner step i's; (0, 4) for a channel
        whose standard deviations are all zero (it is not drawn at all).

        One draw in the order the measurements are made (eta, then nu, at each), which is the
        order in which one ``rng.normal(0, std)`` per measurement and channel would draw them;
        each value is formed as Generator.normal forms it, 0 + std z.
        """
        eta_std, nu_std = self._noise_std
        if eta_std is None and nu_std is None:
            return _NO_ROWS, _NO_ROWS
        z = self.rng.standard_normal((n, (eta_std is not None) + (nu_std is not None), 4))
        return (_NO_ROWS if eta_std is None else 0.0 + eta_std * z[:, 0],
                _NO_ROWS if nu_std is None else 0.0 + nu_std * z[:, -1])  # nu's draws last

    def step(self) -> StepRecord:
        """Advance one control period and return its record."""
        if self.diverged:
            raise DivergedError(f"{self.divergence} at t = {self.t:.3f} s; reset")
        # A blow-up is reported through the record's status, not as numpy warnings on stderr.
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            log, row = self._advance()
        return log.record(row)

    def run(self, duration: float | None = None) -> Records:
        """Step until ``duration`` (default: the config's) or divergence; returns the records
        (built from the run's arrays: ``Records.column`` gives a whole field)."""
        end = self.cfg.sim.duration if duration is None else duration
        parts: list[list[Any]] = []
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            while self.t < end - 1e-9 and not self.diverged:
                log, row = self._advance()
                if parts and parts[-1][0] is log:
                    parts[-1][2] = row + 1
                else:
                    parts.append([log, row, row + 1])
        return Records([(log, a, b) for log, a, b in parts])

    @property
    def smc_state(self) -> SmcState:
        """The SMC's integrators and estimate after the last period (views of its record row)."""
        if self._smc_state is None:
            self._smc_state = SmcState(*self._smc)
        return self._smc_state

    @smc_state.setter
    def smc_state(self, state: SmcState) -> None:
        self._smc_state, self._smc = state, (state.sigma1, state.sigma2, state.tau_est)

    def _new_log(self) -> RunLog:
        """A log for the next periods, when there is none, it is full or the thrusters changed
        (the records of the old one keep it): rows for the rest of the configured run."""
        periods = self.cfg.sim.duration / (self.cfg.inner_steps * self.cfg.sim.inner_dt)
        self._log = RunLog(max(64, min(1 << 16, math.ceil(periods) + 2)), self.thrusters.n)
        return self._log

    def _advance(self) -> tuple[RunLog, int]:
        """One control period, written to a log row; returns (the log, the row)."""
        cfg = self.cfg
        n_inner, dt = cfg.inner_steps, cfg.sim.inner_dt
        if self._noisy:
            eta_noise, nu_noise = self._noise(n_inner)
            eta_m = self.eta + eta_noise[0] if len(eta_noise) else self.eta
            nu_m = self.nu + nu_noise[0] if len(nu_noise) else self.nu
        else:
            eta_noise, nu_noise, eta_m, nu_m = _NO_ROWS, _NO_ROWS, self.eta, self.nu
        prev_cmd = self.nu_cmd
        plan: OuterResult | None = None
        if self.outer is not None:
            plan = self.outer.step(self.t, eta_m, prev_cmd, self.reference)
            cmd = floats(plan.nu_cmd)
        else:
            cmd = _NAN4
        pid = self.pid
        if pid is not None:  # the reference at every inner step, in one evaluation
            ref = self.reference.window(self.t + dt * np.arange(n_inner))
            ref_eta, ref_eta_dot, integral = floats(ref.eta), floats(ref.eta_dot), pid.integral
        else:
            ref_eta, ref_eta_dot, integral = _NO_ROWS, _NO_ROWS, _ZEROS
        rows = self._fixed_rows.get(n_inner) if self._fixed_rows is not None else None
        health, pinvs, currents, taus_d = rows or self._plant_rows(n_inner, dt)
        log = self._log
        if log is None or log.used == len(log.rows) or log.rows.shape[1] != self._width:
            log = self._new_log()
        i = log.used
        k = self.k + 1
        t = self._t0 + k * (n_inner * dt)
        eta_d, nu_d, j = self.reference.period_block(self._t0, n_inner * dt, k)  # at t
        sigma1, sigma2, tau_est = self._smc
        six: dict[str, Any] | None = None
        if self.plant6 is None and self._steps is _period_steps:
            saturated, code = period_row(
                log.rows, i, t, eta_d, nu_d, j, self.eta, self.nu, sigma1, sigma2, tau_est,
                integral, self._saturated, eta_m, nu_m, eta_noise, nu_noise, ref_eta,
                ref_eta_dot, prev_cmd, cmd, currents, taus_d, pinvs, health, *self._params)
        else:
            saturated, code, six = self._period_python(
                log.rows[i], t, eta_d[j], nu_d[j], health, PeriodState(
                    self.eta, self.nu, sigma1, sigma2, tau_est, integral, self._saturated),
                PeriodInput(eta_m, nu_m, eta_noise, nu_noise, ref_eta, ref_eta_dot, prev_cmd,
                            cmd - prev_cmd, cmd, currents, taus_d, pinvs, health))
        self.k, self.t = k, t
        row = log.rows[i]
        self.eta, self.nu = row[_ETA], row[_NU]
        if pid is None:
            self._smc, self._smc_state = (row[_SIGMA1], row[_SIGMA2], row[_TAU_EST]), None
        else:
            pid.integral = row[_INTEGRAL]
        self._saturated = saturated
        if self.outer is not None:
            self.nu_cmd = cmd
        self.divergence = REASONS[code]  # the one rule (not finite, or blown up)
        if code:
            self.diverged = True
        log.plans.append(plan)
        log.statuses.append("diverged" if code else plan.status if plan is not None else "ok")
        log.six.append(six)
        log.used += 1
        return log, i

    def _period_python(self, row: Array, t: float, eta_d: Array, nu_d: Array, health: Array,
                       state: PeriodState, inputs: PeriodInput,
                       ) -> tuple[bool, int, dict[str, Any] | None]:
        """A period run by a kernel that returns its results (the 6-DOF plant, or the qp
        allocation's Python loop), written into ``row`` as :func:`period.period_row` writes
        it; returns (the anti-windup flag, the divergence verdict, the 6-DOF fields)."""
        six: dict[str, Any] | None = None
        if self.plant6 is not None:
            self.x6, out, six = period6(self.x6, self.plant6, self.thrusters, self._params,
                                        state, inputs, floats(self.cfg.plant.attitude))
        else:
            out = PeriodOutput(*_split(self._steps(*state, *inputs, *self._params)))
        new = out.state
        store_state(row, floats(new.eta), floats(new.nu), new.sigma1, new.sigma2, new.tau_est,
                    new.integral, out.s, out.peak, floats(out.sat_steps), out.tau_error_sq,
                    out.delivered_peak)
        code = store(row, t, eta_d, nu_d, inputs.cmd, inputs.prev_cmd, health[-1],
                     self.cfg.inner_steps, out.tau_sum, out.tau_delivered_sum, new.saturated)
        return bool(new.saturated), code, six

    def _plant_rows(self, n: int, dt: float) -> tuple[Array, Array, Array, Array]:
        """What the plant and the allocation see at each of the period's ``n`` inner steps
        (each at its start time): the thrusters' efficiencies (n, 5), the pseudo-inverse the
        allocation uses (n, 5, 4) (of the efficiencies it knows, docs/plant.md), the
        earth-frame current (n, 3) and the force disturbance (n, 4). Without a schedule they
        stay the same from one fault event to the next: built once each (the kernel only reads
        them)."""
        if not self.cfg.disturbance.schedule:
            # the rows only change when an event falls inside the period: between events they
            # are those of the number of events already past
            start, last = self.t, self.t + dt * (n - 1)
            if not any(start < at <= last for at in self._event_times):
                key = (n, bisect.bisect_right(self._event_times, start))
                rows = self._static_rows.get(key)
                if rows is None:
                    rows = self._static_rows[key] = self._rows(np.full(n, start), n)
                if self._fixed_rows is not None:
                    self._fixed_rows[n] = rows
                return rows
        return self._rows(self.t + dt * np.arange(n), n)

    def _rows(self, times: Array, n: int) -> tuple[Array, Array, Array, Array]:
        faults, d = self.cfg.faults, self.cfg.disturbance
        health = efficiencies(faults, times)
        known = health if faults.aware else np.ones_like(health)
        if (known == known[0]).all():  # constant across the period: one matrix
            pinvs = np.broadcast_to(self._pinv(known[0]), (n, *self.thrusters.B_pinv.shape))
        else:
            pinvs = np.stack([self._pinv(row) for row in known])
        if d.schedule:
            currents, taus_d = disturbance(d, times)
        else:
            currents = np.broadcast_to(self.current, (n, 3))
            taus_d = np.broadcast_to(self.tau_d, (n, 4))
        return floats(health), floats(pinvs), floats(currents), floats(taus_d)

    def _pinv(self, known: Array) -> Array:
        """The allocation's pseudo-inverse (5, 4) for the known efficiencies ``known`` (5,):
        B^+ when healthy, (B diag(e))^+ (:func:`~uuv_dash.allocation.known_pinv`), or for the
        qp method its own unconstrained solution (the same unless B diag(e) lost rank)."""
        key = known.tobytes()
        pinv = self._pinvs.get(key)
        if pinv is None:
            if self.qp is not None:
                self.qp.set_efficiency(known)
                pinv = floats(self.qp.M)
            elif (known == 1.0).all():
                pinv = self.thrusters.B_pinv
            else:
                pinv = known_pinv(self.thrusters.B, known)
            pinv = self._pinvs[key] = pinv
        return pinv

    def _period_qp(self, eta: Array, nu: Array, sigma1: Array, sigma2: Array, tau_est: Array,
                   integral: Array, saturated: bool, eta_m: Array, nu_m: Array,
                   eta_noise: Array, nu_noise: Array, ref_eta: Array, ref_eta_dot: Array,
                   prev_cmd: Array, dnu: Array, cmd: Array, current: Array, tau_d: Array,
                   B_pinv: Array, efficiency: Array, n_inner: int, dt: float, pid: bool,
                   ramp: bool, feedforward: bool, smc_gains: Array, pid_gains: Array,
                   plant: Array, B: Array, slots: Array, f_lo: Array, f_hi: Array,
                   saturate: bool, scaled: bool) -> tuple[Any, ...]:
        """:func:`_period_steps` with the qp allocation: the same inner steps, run from Python
        because PIQP is called from Python, one small QP per inner step. Each piece is the
        compiled kernel the period kernel calls (the loop around them is the one thing written
        twice; ``tests/test_allocation_sim.py`` runs it with the pinv allocation and checks it
        gives the period kernel's numbers exactly)."""
        qp = self.qp
        known = efficiency if self.cfg.faults.aware else np.ones_like(efficiency)
        eta, nu, integral = eta.copy(), nu.copy(), integral.copy()
        sigma1, sigma2, tau_est = sigma1.copy(), sigma2.copy(), tau_est.copy()
        s, tau_sum, delivered_sum, error_sq = (np.zeros(4) for _ in range(4))
        nu_c = cmd.copy()
        rate = dnu / (n_inner * dt) if ramp else np.zeros(4)
        n = B.shape[1]
        tau, tau_applied, f, f_cmd = np.empty(4), np.empty(4), np.empty(n), np.empty(n)
        demands, delivered = np.empty((n_inner, n)), np.empty((n_inner, n))
        target = np.zeros(B.shape[0])  # X, Y, Z, N in their slots, K and M held at zero
        for i in range(n_inner):
            if i > 0:
                eta_m = eta + eta_noise[i] if eta_noise.shape[0] else eta
                nu_m = nu + nu_noise[i] if nu_noise.shape[0] else nu
            if pid:
                pid_force(pid_gains, integral, ref_eta[i], ref_eta_dot[i], floats(eta_m),
                          floats(nu_m), dt, tau)
            else:
                if ramp:
                    nu_c = prev_cmd + (i + 1) / n_inner * dnu
                smc_law(smc_gains, feedforward, sigma1, sigma2, tau_est, floats(nu_c), rate,
                        floats(nu_m), dt, saturated, tau, s)
            allocate_units(tau, slots, B, B_pinv[i], efficiency[i], f_lo, f_hi, saturate,
                           scaled, f, f_cmd, tau_applied, demands[i])
            if qp is not None:
                if not np.array_equal(qp.efficiency, known[i]):
                    qp.set_efficiency(known[i])
                target[slots] = tau
                f_cmd = qp.solve(target)
                tau_applied = floats(B @ (efficiency[i] * f_cmd))[slots]
            x = efficiency[i] * f_cmd
            delivered[i] = np.where(x >= 0.0, x / f_hi, x / -f_lo)
            tau_sum += tau
            delivered_sum += tau_applied
            error_sq += (tau_applied - tau) ** 2
            saturated = saturate and bool(np.any(np.abs(demands[i]) > 1.0))
            rk4_step(eta, nu, tau_applied, dt, plant, current[i], True, tau_d[i])
        peak, sat_steps = thrust_summary(demands)
        return (eta, nu, sigma1, sigma2, tau_est, integral, saturated, s, tau_sum, peak,
                sat_steps, delivered_sum, error_sq, thrust_summary(delivered)[0])

    def position_error(self) -> float:
        """Current distance (m) to the reference point."""
        eta_d, _, _ = self.reference.at(self.t)
        return float(np.linalg.norm(pose_error(eta_d, self.eta)[:3]))


_NO_ROWS = np.zeros((0, 4))
"""No noise or no reference rows: the (0, 4) stand-in the period kernel takes."""
_ZEROS = np.zeros(4)
_PID_OFF = np.zeros((3, 4))
_NAN4 = np.full(4, np.nan)
"""The command of a controller without one (pid); only read."""
_ETA, _NU, _SIGMA1, _SIGMA2, _TAU_EST, _INTEGRAL = (
    slice(c, c + 4) for c in (runlog.ETA, runlog.NU, runlog.SIGMA1, runlog.SIGMA2,
                              runlog.TAU_EST, runlog.INTEGRAL))


def _split(out: tuple[Any, ...]) -> tuple[Any, ...]:
    """A period kernel's flat tuple as PeriodOutput's fields (the state bundled)."""
    return (PeriodState(*out[:7]), *out[7:])


_limits_active = limits_active
"""The records' ``limits_active`` (``uuv_dash.runlog``), under its earlier name."""


def run_config(cfg: RunConfig, controller: str | None = None) -> Records:
    """Simulate ``cfg`` from its initial state to its duration."""
    return Simulation(cfg, controller).run()


def compile_kernels() -> float:
    """Compile, or load from numba's cache, every kernel a run uses, by one control period of
    each controller on the default config; returns the seconds it took. The first process
    after an install or an edit of a kernel's file pays several seconds here; later ones a
    fraction of one. Callers that must not stall later (the dashboard) call it up front."""
    start = time.perf_counter()
    cfg = RunConfig()
    for controller in ("mpc-smc", "backstepping", "pid"):  # the built-ins cover every kernel
        Simulation(cfg, controller).step()
    prune_stale_caches()  # the folders earlier edits of the kernels' files left behind
    return time.perf_counter() - start
