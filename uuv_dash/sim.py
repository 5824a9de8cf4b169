"""The closed loop: outer controller -> (SMC) -> allocation -> plant, one control period a step.

Pure and deterministic: no threads, no wall clock in the dynamics (compute times are only
measured and recorded). ``Simulation.step`` advances one control period T = ``mpc.sample_time``:

* ``mpc-smc`` / ``backstepping``: the outer controller turns the measured pose into a velocity
  command nu_c once per period; the adaptive SMC turns it into tau at every inner step,
  with nu_c ramped across the period (``smc.command_hold == "ramp"``) or held;
* ``pid``: a force-level PID at every inner step (it has no velocity command: nu_cmd is NaN).

The inner steps of a period run as one compiled kernel, ``period.period_kernel``, which calls the
pieces' own kernels (``smc_law``, ``pid_force``, ``allocate_with_faults``, ``rk4_step``: the
same code their array APIs wrap); with the ``qp`` allocation the same steps run from Python
(PIQP is called from Python; docs/plant.md). The outer controller, the noise draw and the
record stay in Python.

Measurement noise (seeded) corrupts what the controllers see, never the plant's own state.
"""

from __future__ import annotations

import bisect
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uuv_dash.allocation import QpAllocator, Thrusters, allocate_units, known_pinv
from uuv_dash.baselines import Pid, pid_force, pose_error
from uuv_dash.changes import Change, classify
from uuv_dash.config import RunConfig, for_controller
from uuv_dash.controllers import OuterController, OuterResult
from uuv_dash.divergence import divergence
from uuv_dash.events import disturbance, efficiencies
from uuv_dash.jit import floats, prune_stale_caches
from uuv_dash.period import (
    PeriodInput,
    PeriodParams,
    PeriodState,
    _period_steps,
    period_kernel,
    thrust_summary,
)
from uuv_dash.period6 import period6
from uuv_dash.plant6 import Plant6
from uuv_dash.reference import make_reference
from uuv_dash.registry import CONTROLLERS
from uuv_dash.smc import AdaptiveSmc, SmcState, smc_law
from uuv_dash.vehicle import VehicleModel, rk4_step

Array = np.ndarray


class DivergedError(RuntimeError):
    """The plant state diverged (``divergence``); the run cannot go on (reset recovers)."""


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
            return self._step()

    def _step(self) -> StepRecord:
        cfg = self.cfg
        n_inner, dt = cfg.inner_steps, cfg.sim.inner_dt
        eta_noise, nu_noise = self._noise(n_inner)
        eta_m = self.eta + eta_noise[0] if len(eta_noise) else self.eta
        nu_m = self.nu + nu_noise[0] if len(nu_noise) else self.nu
        prev_cmd = self.nu_cmd
        plan: OuterResult | None = None
        if self.outer is not None:
            plan = self.outer.step(self.t, eta_m, prev_cmd, self.reference)
            cmd = floats(plan.nu_cmd)
        else:
            cmd = np.full(4, np.nan)
        dnu = cmd - prev_cmd
        pid = self.pid
        if pid is not None:  # the reference at every inner step, in one evaluation
            ref = self.reference.window(self.t + dt * np.arange(n_inner))
            ref_eta, ref_eta_dot, integral = floats(ref.eta), floats(ref.eta_dot), pid.integral
        else:
            ref_eta, ref_eta_dot, integral = _NO_ROWS, _NO_ROWS, _ZEROS
        st = self.smc_state
        health, pinvs, currents, taus_d = self._plant_rows(n_inner, dt)
        state = PeriodState(self.eta, self.nu, st.sigma1, st.sigma2, st.tau_est, integral,
                            self._saturated)
        inputs = PeriodInput(eta_m, nu_m, eta_noise, nu_noise, ref_eta, ref_eta_dot, prev_cmd,
                             dnu, cmd, currents, taus_d, pinvs, health)
        six: dict[str, Any] = {}
        if self.plant6 is not None:
            self.x6, out, six = period6(self.x6, self.plant6, self.thrusters, self._params,
                                        state, inputs, floats(self.cfg.plant.attitude))
        else:
            out = period_kernel(state, inputs, self._params, self._steps)
        new, s, peak, sat = out.state, out.s, out.peak, out.sat_steps
        eta, nu = new.eta, new.nu

        self.k += 1
        self.t = self._t0 + self.k * (n_inner * dt)
        self.divergence = divergence(eta, nu)  # the one rule (not finite, or blown up)
        if self.divergence:
            self.diverged = True
            status = "diverged"
        else:
            status = plan.status if plan is not None else "ok"
        self.eta, self.nu = eta, nu
        if pid is None:
            self.smc_state = SmcState(new.sigma1, new.sigma2, new.tau_est)
        else:
            pid.integral = new.integral
        self._saturated = new.saturated
        if self.outer is not None:
            self.nu_cmd = cmd
        eta_d, nu_d = self.reference.at_period(self._t0, n_inner * dt, self.k)  # at self.t
        delivered = {"tau_delivered": out.tau_delivered_sum / n_inner,
                     "tau_error_sq": out.tau_error_sq, "thrust_delivered": out.delivered_peak,
                     "efficiency": health[-1].copy()}
        if plan is None:
            return StepRecord(
                t=self.t, eta=eta, nu=nu, eta_d=eta_d, nu_d=nu_d, nu_cmd=cmd, dnu_cmd=dnu,
                tau=out.tau_sum / n_inner, thrust=peak, sat_steps=sat, predicted=None,
                solve_time_s=0.0, step_time_s=0.0, status=status, iterations=0, s=s,
                tau_est=self.smc_state.tau_est, limits_active=_NO_LIMITS, **delivered, **six)
        return StepRecord(
            t=self.t, eta=eta, nu=nu, eta_d=eta_d, nu_d=nu_d, nu_cmd=cmd, dnu_cmd=dnu,
            tau=out.tau_sum / n_inner, thrust=peak, sat_steps=sat, predicted=plan.predicted_eta,
            solve_time_s=float(plan.solve_time_s), step_time_s=float(plan.step_time_s),
            status=status, iterations=int(plan.iterations), s=s,
            tau_est=self.smc_state.tau_est, limits_active=_limits_active(plan),
            activity=plan.activity, **delivered, **six,
        )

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

    def run(self, duration: float | None = None) -> list[StepRecord]:
        """Step until ``duration`` (default: the config's) or divergence; returns the records."""
        end = self.cfg.sim.duration if duration is None else duration
        records: list[StepRecord] = []
        while self.t < end - 1e-9 and not self.diverged:
            records.append(self.step())
        return records

    def position_error(self) -> float:
        """Current distance (m) to the reference point."""
        eta_d, _, _ = self.reference.at(self.t)
        return float(np.linalg.norm(pose_error(eta_d, self.eta)[:3]))


_NO_ROWS = np.zeros((0, 4))
"""No noise or no reference rows: the (0, 4) stand-in the period kernel takes."""
_ZEROS = np.zeros(4)
_PID_OFF = np.zeros((3, 4))
_NO_LIMITS = np.zeros((2, 4), dtype=bool)
_NO_LIMITS.setflags(write=False)  # shared by every record without an outer controller


def _limits_active(plan: OuterResult) -> Array:
    """StepRecord.limits_active of an outer controller's result (all False without limits)."""
    if plan.active_nu is None or plan.active_dnu is None:
        return np.zeros((2, 4), dtype=bool)
    return np.array((plan.active_nu[0], plan.active_dnu[0]))  # np.stack, without its checks


def run_config(cfg: RunConfig, controller: str | None = None) -> list[StepRecord]:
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
