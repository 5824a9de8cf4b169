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

import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from uuv_dash.allocation import Thrusters, allocate_thrust
from uuv_dash.baselines import Backstepping, Pid, pid_force, pose_error
from uuv_dash.config import CONTROLLERS, RunConfig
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
    activity: Array | None = None
    """(8, Nc) int8 the MPC's constraint activity over its whole plan (``uuv_dash.activity``),
    None for the baselines."""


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
        vectors, peak, sat, saturated = period_kernel(
            self.eta, self.nu, eta_m, nu_m, eta_noise, nu_noise,
            st.sigma1, st.sigma2, st.tau_est, self._saturated, pid is not None, integral,
            ref_eta, ref_eta_dot, prev_cmd, dnu, cmd, cfg.smc.command_hold == "ramp", n_inner,
            dt, self.smc.gains, cfg.smc.feedforward, _PID_OFF if pid is None else pid.gains,
            plant.coefficients, self.current, self.tau_d, thrusters.B, thrusters.B_pinv,
            thrusters.f_max, cfg.thrusters.saturate)
        eta, nu, sigma1, sigma2, tau_est, s, integral, tau_sum = vectors  # rows ETA ... TAU_SUM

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
            activity=getattr(plan, "activity", None),
        )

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


ETA, NU, SIGMA1, SIGMA2, TAU_EST, S, INTEGRAL, TAU_SUM = range(8)
"""Rows of the (8, 4) vectors :func:`period_kernel` returns."""


@kernel
def period_kernel(eta0: Array, nu0: Array, eta_m: Array, nu_m: Array, eta_noise: Array,
                  nu_noise: Array, sigma1_0: Array, sigma2_0: Array, tau_est0: Array,
                  saturated: bool, pid: bool, integral0: Array, ref_eta: Array,
                  ref_eta_dot: Array, prev_cmd: Array, dnu: Array, cmd: Array, ramp: bool,
                  n_inner: int, dt: float, smc_gains: Array, feedforward: bool,
                  pid_gains: Array, plant: Array, current: Array, tau_d: Array, B: Array,
                  B_pinv: Array, f_max: float, saturate: bool,
                  ) -> tuple[Array, Array, Array, bool]:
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
    (:func:`~uuv_dash.allocation.allocate_thrust`, B (4, 5), B^+ (5, 4), f_max in N, clipped if
    ``saturate``) and the plant (:func:`~uuv_dash.vehicle.rk4_step`, eqs. 3-4, coefficients
    (3, 4), earth-frame current (3,), force disturbance tau_d (4,)). While a demanded thrust is
    past f_max (saturation on), the next step's SMC integrators hold (anti-windup).

    Returns (vectors, peak, sat_steps, saturated): ``vectors`` (8, 4) with rows (ETA ...
    TAU_SUM) eta, nu, sigma1, sigma2, tau_est after the period (the SMC's as given under the
    PID), the SMC's last surface s (zeros under the PID), the PID's integral (as given under
    the SMC) and the sum of the demanded tau over the inner steps; per thruster (5,) the
    signed peak of the normalised demand and the number of inner steps with |demand| > 1; and
    the last step's anti-windup flag.
    """
    vectors = np.zeros((8, 4))  # the state is advanced in these rows, the inputs are kept
    eta, nu, integral, tau_sum = vectors[ETA], vectors[NU], vectors[INTEGRAL], vectors[TAU_SUM]
    sigma1, sigma2, tau_est, s = vectors[SIGMA1], vectors[SIGMA2], vectors[TAU_EST], vectors[S]
    eta[:], nu[:], integral[:] = eta0, nu0, integral0
    sigma1[:], sigma2[:], tau_est[:] = sigma1_0, sigma2_0, tau_est0
    nu_c = cmd.copy()  # the held command, or the ramp's value at each step
    rate = dnu / (n_inner * dt) if ramp else np.zeros(4)
    tau, tau_applied = np.empty(4), np.empty(4)
    measured_eta, measured_nu = np.empty(4), np.empty(4)  # the later steps' noisy measurements
    f, f_applied, demands = np.empty(5), np.empty(5), np.empty((n_inner, 5))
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
        allocate_thrust(tau, B, B_pinv, f_max, saturate, f, f_applied, tau_applied,
                        demands[i])
        tau_sum += tau
        over = False
        for k in range(5):
            if abs(demands[i, k]) > 1.0:
                over = True
        saturated = saturate and over
        rk4_step(eta, nu, tau_applied, dt, plant, current, True, tau_d)
    peak, sat_steps = thrust_summary(demands)
    return vectors, peak, sat_steps, saturated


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
