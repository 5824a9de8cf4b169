"""The closed loop: outer controller -> (SMC) -> allocation -> plant, one control period a step.

Pure and deterministic: no threads, no wall clock in the dynamics (compute times are only
measured and recorded). ``Simulation.step`` advances one control period T = ``mpc.sample_time``:

* ``mpc-smc`` / ``backstepping``: the outer controller turns the measured pose into a velocity
  command nu_c once per period; the adaptive SMC turns it into tau at every inner step,
  with nu_c ramped across the period (``smc.command_hold == "ramp"``) or held;
* ``pid``: a force-level PID at every inner step (it has no velocity command: nu_cmd is NaN).

The inner steps of a period run as one compiled kernel, ``period_kernel``, which calls the
pieces' own kernels (``smc_law``, ``pid_force``, ``allocate_thrust``, ``rk4_step``: the same
code their array APIs wrap). The outer controller, the noise draw and the record stay in Python.

Measurement noise (seeded) corrupts what the controllers see, never the plant's own state.
"""

from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from uuv_dash.allocation import QpAllocator, Thrusters, allocate_with_faults, known_pinv
from uuv_dash.baselines import Backstepping, Pid, pid_force, pose_error
from uuv_dash.config import CONTROLLERS, N_THRUSTERS, RunConfig
from uuv_dash.events import disturbance, efficiencies
from uuv_dash.jit import floats, kernel, prune_stale_caches
from uuv_dash.reference import Reference, make_reference
from uuv_dash.smc import AdaptiveSmc, SmcState, smc_law
from uuv_dash.vehicle import VehicleModel, rk4_step

Array = np.ndarray


class OuterController(Protocol):
    """A velocity planner: MPC or backstepping."""

    def step(self, t: float, eta: Array, nu_prev: Array, reference: Reference) -> Any: ...


class DivergedError(RuntimeError):
    """The plant state became non-finite; the run cannot go on (reset recovers)."""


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
    """(5,) demanded normalised thrust, the signed value at its peak |.| within the period."""
    sat_steps: Array
    """(5,) inner steps of this period in which |demanded thrust| > 1."""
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


def make_outer(cfg: RunConfig, controller: str) -> OuterController | None:
    """The outer controller of ``controller`` (None for the force-level PID)."""
    if controller == "mpc-smc":
        from uuv_dash.mpc import KinematicMpc

        return KinematicMpc(cfg.mpc, cfg.limits)
    if controller == "backstepping":
        return Backstepping(cfg.backstepping)
    return None


class Simulation:
    """A closed-loop run of ``cfg``; ``controller`` overrides ``cfg.controller`` (comparisons)."""

    def __init__(self, cfg: RunConfig, controller: str | None = None) -> None:
        self.controller = controller or cfg.controller
        self.cfg = cfg
        self.outer: OuterController | None = None
        self._build(cfg, new_outer=True)
        self.reset()

    # -- configuration -----------------------------------------------------------------------

    def _build(self, cfg: RunConfig, new_outer: bool) -> None:
        d = cfg.disturbance
        self.plant = VehicleModel.from_config(cfg.vehicle)
        self.model = VehicleModel.from_config(cfg.vehicle, 1.0 + d.mass_mismatch,
                                              1.0 + d.damping_mismatch)
        self.thrusters = Thrusters(cfg.thrusters)
        th = cfg.thrusters
        # the QP runs in Python at every inner step (slower path); without saturation there are
        # no bounds, and its solution is its pseudo-inverse, which the compiled path applies
        self.qp = QpAllocator(self.thrusters.B, th.f_max, np.asarray(th.allocation_weights)) \
            if th.allocation == "qp" else None
        self._pinvs: dict[bytes, Array] = {}  # the allocation's pseudo-inverse per known health
        self._static_rows: dict[tuple[int, int], tuple[Array, Array, Array, Array]] = {}
        self._event_times = sorted(ev.at for ev in cfg.faults.events)
        self.reference = make_reference(cfg.reference)
        self.smc = AdaptiveSmc(cfg.smc, self.model)
        self.pid = Pid(cfg.pid) if self.controller == "pid" else None
        self.current = np.asarray(d.current, dtype=float)
        self.tau_d = np.asarray(d.tau, dtype=float)
        # measurement noise std (4,) of eta and of nu, None for a channel without noise
        self._noise_std = tuple(np.asarray(std, dtype=float) if any(std) else None
                                for std in (d.noise_eta_std, d.noise_nu_std))
        if new_outer:
            self.outer = make_outer(cfg, self.controller)
        elif self.controller == "mpc-smc":
            self.outer.configure(cfg.mpc, cfg.limits)  # type: ignore[union-attr]
        elif self.controller == "backstepping":
            self.outer = Backstepping(cfg.backstepping)

    def set_config(self, cfg: RunConfig) -> None:
        """Apply a new config at a step boundary, keeping the state (t, eta, nu, integrators).

        Weights, gains, limits and plant settings change in place; the MPC rebuilds its QP only
        if Np or Nc changed. The initial state and duration matter only at the next reset.
        """
        old_integral = self.pid.integral if self.pid is not None else None
        self.cfg = cfg
        self._build(cfg, new_outer=False)
        if self.pid is not None and old_integral is not None:
            self.pid.integral = old_integral

    def reset(self) -> None:
        """Back to the initial state at t = 0, with the noise generator re-seeded."""
        ic = self.cfg.initial_state
        self.t = 0.0
        self.k = 0
        self.eta = np.array(ic.eta, dtype=float)
        self.nu = np.array(ic.nu, dtype=float)
        self.nu_cmd = self.nu.copy()  # the "previous command" at t = 0 is the current velocity
        self.smc_state = SmcState()
        self._saturated = False
        self.rng = np.random.default_rng(self.cfg.sim.seed)
        self.diverged = False
        if self.pid is not None:
            self.pid.reset()
        if hasattr(self.outer, "reset"):
            self.outer.reset()  # type: ignore[union-attr]

    @property
    def done(self) -> bool:
        """True once the configured duration has been simulated."""
        return self.t >= self.cfg.sim.duration - 1e-9

    @property
    def failures(self) -> int:
        """Outer-controller solver failures so far (MPC only)."""
        return int(getattr(self.outer, "failures", 0))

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
            raise DivergedError(f"plant state is not finite at t = {self.t:.3f} s; reset")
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
        plan = None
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
        # The inner steps run as one compiled call: on 4- and 5-vectors the interpreter's (or
        # numpy's) cost per operation is many times the arithmetic (docs/performance.md).
        st, plant, thrusters = self.smc_state, self.plant, self.thrusters
        health, pinvs, currents, taus_d = self._plant_rows(n_inner, dt)
        run_period = period_kernel if self.qp is None or not cfg.thrusters.saturate \
            else self._period_qp
        vectors, peak, sat, saturated, delivered_peak = run_period(
            self.eta, self.nu, eta_m, nu_m, eta_noise, nu_noise,
            st.sigma1, st.sigma2, st.tau_est, self._saturated, pid is not None, integral,
            ref_eta, ref_eta_dot, prev_cmd, dnu, cmd, cfg.smc.command_hold == "ramp", n_inner,
            dt, self.smc.gains, cfg.smc.feedforward, _PID_OFF if pid is None else pid.gains,
            plant.coefficients, currents, taus_d, thrusters.B, pinvs, health,
            thrusters.f_max, cfg.thrusters.saturate, cfg.thrusters.allocation == "scaled")
        eta, nu, sigma1, sigma2, tau_est, s, integral, tau_sum = vectors[:TAU_DELIVERED]

        self.k += 1
        self.t = self.k * (n_inner * dt)
        if not all(map(math.isfinite, eta.tolist() + nu.tolist())):
            self.diverged = True
            status = "diverged"
        else:
            status = plan.status if plan is not None else "ok"
        self.eta, self.nu = eta, nu
        if pid is None:
            self.smc_state = SmcState(sigma1, sigma2, tau_est)
        else:
            pid.integral = integral
        self._saturated = saturated
        if self.outer is not None:
            self.nu_cmd = cmd
        eta_d, _, nu_d = self.reference.at(self.t)
        return StepRecord(
            t=self.t, eta=eta, nu=nu, eta_d=eta_d, nu_d=nu_d, nu_cmd=cmd, dnu_cmd=dnu,
            tau=tau_sum / n_inner, thrust=peak, sat_steps=sat,
            predicted=getattr(plan, "predicted_eta", None),
            solve_time_s=float(getattr(plan, "solve_time_s", 0.0)),
            step_time_s=float(getattr(plan, "step_time_s", 0.0)),
            status=status, iterations=int(getattr(plan, "iterations", 0)),
            s=s, tau_est=self.smc_state.tau_est, limits_active=_limits_active(plan),
            tau_delivered=vectors[TAU_DELIVERED] / n_inner, tau_error_sq=vectors[TAU_ERROR_SQ],
            thrust_delivered=delivered_peak, efficiency=health[-1].copy(),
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
            pinvs = np.broadcast_to(self._pinv(known[0]), (n, N_THRUSTERS, 4))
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

    def _period_qp(self, eta0: Array, nu0: Array, eta_m: Array, nu_m: Array,
                   eta_noise: Array, nu_noise: Array, sigma1_0: Array, sigma2_0: Array,
                   tau_est0: Array, saturated: bool, pid: bool, integral0: Array,
                   ref_eta: Array, ref_eta_dot: Array, prev_cmd: Array, dnu: Array,
                   cmd: Array, ramp: bool, n_inner: int, dt: float, smc_gains: Array,
                   feedforward: bool, pid_gains: Array, plant: Array, current: Array,
                   tau_d: Array, B: Array, pinvs: Array, efficiency: Array, f_max: float,
                   saturate: bool, scaled: bool) -> tuple[Array, Array, Array, bool, Array]:
        """:func:`period_kernel` with the qp allocation: the same inner steps, run from Python
        because PIQP is called from Python, one small QP per inner step. Each piece is the
        compiled kernel the period kernel calls (the loop around them is the one thing written
        twice; ``tests/test_allocation_sim.py`` runs it with the pinv allocation and checks it
        gives the period kernel's numbers exactly)."""
        qp = self.qp
        known = efficiency if self.cfg.faults.aware else np.ones_like(efficiency)
        vectors = np.zeros((N_VECTORS, 4))
        eta, nu, integral = vectors[ETA], vectors[NU], vectors[INTEGRAL]
        sigma1, sigma2, tau_est, s = vectors[SIGMA1], vectors[SIGMA2], vectors[TAU_EST], vectors[S]
        eta[:], nu[:], integral[:] = eta0, nu0, integral0
        sigma1[:], sigma2[:], tau_est[:] = sigma1_0, sigma2_0, tau_est0
        nu_c = cmd.copy()
        rate = dnu / (n_inner * dt) if ramp else np.zeros(4)
        tau, tau_applied, f, f_cmd = np.empty(4), np.empty(4), np.empty(5), np.empty(5)
        demands, delivered = np.empty((n_inner, 5)), np.empty((n_inner, 5))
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
            allocate_with_faults(tau, B, pinvs[i], efficiency[i], f_max, saturate, scaled, f,
                                 f_cmd, tau_applied, demands[i])
            if qp is not None:
                if not np.array_equal(qp.efficiency, known[i]):
                    qp.set_efficiency(known[i])
                f_cmd = qp.solve(tau)
                tau_applied = floats(B @ (efficiency[i] * f_cmd))
            delivered[i] = efficiency[i] * f_cmd / f_max
            vectors[TAU_SUM] += tau
            vectors[TAU_DELIVERED] += tau_applied
            vectors[TAU_ERROR_SQ] += (tau_applied - tau) ** 2
            saturated = saturate and bool(np.any(np.abs(demands[i]) > 1.0))
            rk4_step(eta, nu, tau_applied, dt, plant, current[i], True, tau_d[i])
        peak, sat_steps = thrust_summary(demands)
        return vectors, peak, sat_steps, saturated, thrust_summary(delivered)[0]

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


def signed_peak(values: Array) -> Array:
    """Per column of ``values`` (n, m) the entry of largest magnitude (the first of equal ones),
    0 where all are 0 or there are no rows; NaN entries are passed over."""
    return thrust_summary(floats(values))[0]


@kernel
def thrust_summary(values: Array) -> tuple[Array, Array]:
    """(:func:`signed_peak`, count of entries with |value| > 1) per column of ``values``
    (n, m), shapes (m,) and (m,) int: for normalised thrust, the peak and the saturated steps."""
    peak, count = np.zeros(values.shape[1]), np.zeros(values.shape[1], np.int64)
    mag = np.zeros(values.shape[1])  # of the peak so far; a NaN never compares greater
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            m = abs(values[i, j])
            if m > mag[j]:
                mag[j], peak[j] = m, values[i, j]
            if m > 1.0:
                count[j] += 1
    return peak, count


ETA, NU, SIGMA1, SIGMA2, TAU_EST, S, INTEGRAL, TAU_SUM, TAU_DELIVERED, TAU_ERROR_SQ = range(10)
N_VECTORS = 10
"""Rows of the (N_VECTORS, 4) vectors :func:`period_kernel` returns."""


@kernel
def period_kernel(eta0: Array, nu0: Array, eta_m: Array, nu_m: Array, eta_noise: Array,
                  nu_noise: Array, sigma1_0: Array, sigma2_0: Array, tau_est0: Array,
                  saturated: bool, pid: bool, integral0: Array, ref_eta: Array,
                  ref_eta_dot: Array, prev_cmd: Array, dnu: Array, cmd: Array, ramp: bool,
                  n_inner: int, dt: float, smc_gains: Array, feedforward: bool,
                  pid_gains: Array, plant: Array, current: Array, tau_d: Array, B: Array,
                  pinvs: Array, efficiency: Array, f_max: float, saturate: bool, scaled: bool,
                  ) -> tuple[Array, Array, Array, bool, Array]:
    """The ``n_inner`` inner steps of ``dt`` (s) of one control period: controller ->
    allocation -> RK4 plant at each, in that order. The inputs are not changed.

    State in: the true eta0, nu0 (4,); what the controllers see at the first inner step,
    eta_m, nu_m (4,); the noise of the later ones, rows 1.. of eta_noise, nu_noise (n_inner, 4),
    or (0, 4) for none (``Simulation._noise``); the SMC state sigma1_0, sigma2_0, tau_est0 (4,)
    and the anti-windup flag ``saturated`` of the step before.

    Controller: the adaptive SMC (:func:`~uuv_dash.smc.smc_law`, eqs. 20-26, gains (7, 4))
    tracking nu_c ramped from ``prev_cmd`` by ``dnu`` across the period (``ramp``, with the
    ramp's rate as nu_c_dot) or held at ``cmd`` (rate 0); or, if ``pid``, the force-level PID
    (:func:`~uuv_dash.baselines.pid_force`, gains (3, 4), its integral0 (4,)) on the reference
    rows ref_eta, ref_eta_dot (n_inner, 4). Then the allocation
    (:func:`~uuv_dash.allocation.allocate_with_faults`, B (4, 5), the allocation's
    pseudo-inverse pinvs[i] (5, 4) and the thrusters' efficiencies efficiency[i] (5,) of step i,
    f_max in N; clipped if ``saturate``, or shrunk as one vector if also ``scaled``) and the plant
    (:func:`~uuv_dash.vehicle.rk4_step`, eqs. 3-4, coefficients (3, 4), earth-frame current[i]
    (3,) and force disturbance tau_d[i] (4,) of step i). While a demanded thrust is past f_max
    (saturation on), the next step's SMC integrators hold (anti-windup).

    Returns (vectors, peak, sat_steps, saturated, delivered_peak): ``vectors`` (N_VECTORS, 4)
    with rows (ETA ... TAU_ERROR_SQ) eta, nu, sigma1, sigma2, tau_est after the period (the
    SMC's as given under the PID), the SMC's last surface s (zeros under the PID), the PID's
    integral (as given under the SMC), the sums over the inner steps of the demanded tau, of
    the delivered tau and of their squared difference; per thruster (5,) the signed peak of the
    normalised demand and the number of inner steps with |demand| > 1; the last step's
    anti-windup flag; and per thruster the signed peak of the delivered normalised thrust.
    """
    vectors = np.zeros((N_VECTORS, 4))  # the state is advanced in these rows, inputs kept
    eta, nu, integral, tau_sum = vectors[ETA], vectors[NU], vectors[INTEGRAL], vectors[TAU_SUM]
    tau_delivered, tau_error_sq = vectors[TAU_DELIVERED], vectors[TAU_ERROR_SQ]
    sigma1, sigma2, tau_est, s = vectors[SIGMA1], vectors[SIGMA2], vectors[TAU_EST], vectors[S]
    eta[:], nu[:], integral[:] = eta0, nu0, integral0
    sigma1[:], sigma2[:], tau_est[:] = sigma1_0, sigma2_0, tau_est0
    nu_c = cmd.copy()  # the held command, or the ramp's value at each step
    rate = dnu / (n_inner * dt) if ramp else np.zeros(4)
    tau, tau_applied = np.empty(4), np.empty(4)
    measured_eta, measured_nu = np.empty(4), np.empty(4)  # the later steps' noisy measurements
    f, f_applied, demands = np.empty(5), np.empty(5), np.empty((n_inner, 5))
    delivered = np.empty((n_inner, 5))
    for i in range(n_inner):
        if i > 0:  # measured from the state the step before left
            eta_m, nu_m = eta, nu
            if eta_noise.shape[0]:
                for j in range(4):
                    measured_eta[j] = eta[j] + eta_noise[i, j]
                eta_m = measured_eta
            if nu_noise.shape[0]:
                for j in range(4):
                    measured_nu[j] = nu[j] + nu_noise[i, j]
                nu_m = measured_nu
        if pid:
            pid_force(pid_gains, integral, ref_eta[i], ref_eta_dot[i], eta_m, nu_m, dt, tau)
        else:
            if ramp:
                for j in range(4):
                    nu_c[j] = prev_cmd[j] + (i + 1) / n_inner * dnu[j]
            smc_law(smc_gains, feedforward, sigma1, sigma2, tau_est, nu_c, rate, nu_m, dt,
                    saturated, tau, s)
        allocate_with_faults(tau, B, pinvs[i], efficiency[i], f_max, saturate, scaled, f,
                             f_applied, tau_applied, demands[i])
        tau_sum += tau
        for j in range(4):
            tau_delivered[j] += tau_applied[j]
            tau_error_sq[j] += (tau_applied[j] - tau[j]) ** 2
        for k in range(5):
            delivered[i, k] = efficiency[i, k] * f_applied[k] / f_max
        over = False
        for k in range(5):
            if abs(demands[i, k]) > 1.0:
                over = True
        saturated = saturate and over
        rk4_step(eta, nu, tau_applied, dt, plant, current[i], True, tau_d[i])
    peak, sat_steps = thrust_summary(demands)
    return vectors, peak, sat_steps, saturated, thrust_summary(delivered)[0]


def _limits_active(plan: Any) -> Array:
    """StepRecord.limits_active of an outer controller's result (the MPC's, or none)."""
    active_nu = getattr(plan, "active_nu", None)
    if active_nu is None:
        return np.zeros((2, 4), dtype=bool)
    return np.stack((active_nu[0], plan.active_dnu[0]))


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
    for controller in CONTROLLERS:
        Simulation(cfg, controller).step()
    prune_stale_caches()  # the folders earlier edits of the kernels' files left behind
    return time.perf_counter() - start
