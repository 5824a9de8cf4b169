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
from typing import NamedTuple

import numpy as np

from uuv_dash.allocation import Thrusters, allocate_thrust
from uuv_dash.baselines import Pid, pid_force, pose_error
from uuv_dash.changes import Change, classify
from uuv_dash.config import RunConfig
from uuv_dash.controllers import CONTROLLERS, OuterController, OuterResult
from uuv_dash.jit import floats, kernel, prune_stale_caches
from uuv_dash.reference import make_reference
from uuv_dash.smc import AdaptiveSmc, SmcState, smc_law
from uuv_dash.vehicle import VehicleModel, rk4_step

Array = np.ndarray


class DivergedError(RuntimeError):
    """The plant state became non-finite; the run cannot go on (reset recovers)."""


class PeriodState(NamedTuple):
    """The state :func:`period_kernel` advances over one control period; vectors (4,)."""

    eta: Array
    """True pose (m, rad), earth frame."""
    nu: Array
    """True velocity (m/s, rad/s), body frame."""
    sigma1: Array
    """SMC integrators and adaptive estimate (``smc.SmcState``), kept as given under the PID."""
    sigma2: Array
    tau_est: Array
    integral: Array
    """The PID's integral of the pose error, kept as given under the SMC."""
    saturated: bool
    """Anti-windup flag of the last inner step: a demanded thrust was past f_max."""


class PeriodInput(NamedTuple):
    """What one period's inner steps see besides the state; vectors (4,)."""

    eta_m: Array
    """Pose and velocity the controllers measure at the first inner step."""
    nu_m: Array
    eta_noise: Array
    """(n_inner, 4) measurement noise of the inner steps (row i for step i; row 0 is already in
    eta_m), or (0, 4) for none; likewise ``nu_noise``."""
    nu_noise: Array
    ref_eta: Array
    """(n_inner, 4) reference pose and its rate at each inner step (PID), else (0, 4)."""
    ref_eta_dot: Array
    prev_cmd: Array
    """The previous period's velocity command, the increment to this one and this one."""
    dnu: Array
    cmd: Array


class PeriodParams(NamedTuple):
    """The constants of the inner loop, built once per config (``Simulation._build``)."""

    n_inner: int
    dt: float
    """Inner step (s)."""
    pid: bool
    """True: the force-level PID runs the inner steps, else the adaptive SMC."""
    ramp: bool
    """SMC command ramped across the period (True) or held."""
    feedforward: bool
    smc_gains: Array
    """(7, 4) ``AdaptiveSmc.gains``."""
    pid_gains: Array
    """(3, 4) kp, ki, kd (zeros under the SMC)."""
    plant: Array
    """(3, 4) ``VehicleModel.coefficients`` of the true plant."""
    current: Array
    """(3,) earth-frame current (m/s)."""
    tau_d: Array
    """(4,) body-frame force disturbance."""
    B: Array
    """(4, 5) allocation matrix, B^+ (5, 4) its pseudo-inverse, f_max (N) the thrust limit."""
    B_pinv: Array
    f_max: float
    saturate: bool


class PeriodOutput(NamedTuple):
    """What :func:`period_kernel` returns: fresh arrays, the inputs are not changed."""

    state: PeriodState
    s: Array
    """(4,) the SMC's surface after the last inner step (zeros under the PID)."""
    tau_sum: Array
    """(4,) sum of the demanded tau over the inner steps."""
    peak: Array
    """(5,) signed peak of the normalised thrust demand."""
    sat_steps: Array
    """(5,) inner steps with |demand| > 1."""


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


class Simulation:
    """A closed-loop run of ``cfg``; ``controller`` overrides ``cfg.controller`` (comparisons).
    The controller is any entry of :data:`~uuv_dash.controllers.CONTROLLERS`."""

    def __init__(self, cfg: RunConfig, controller: str | None = None) -> None:
        self._override = controller
        self._start(cfg)

    def _start(self, cfg: RunConfig) -> None:
        """A new controller and the rest of ``cfg``'s components, at t = 0."""
        self.controller = self._override or cfg.controller
        self.spec = CONTROLLERS[self.controller]
        self.cfg = cfg
        self.outer: OuterController | None = self.spec.make(cfg)
        self._build(cfg)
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
        self.thrusters = Thrusters(cfg.thrusters)
        self.reference = make_reference(cfg.reference)
        self.smc = AdaptiveSmc(cfg.smc, self.model)
        self.current = np.asarray(d.current, dtype=float)
        self.tau_d = np.asarray(d.tau, dtype=float)
        # measurement noise std (4,) of eta and of nu, None for a channel without noise
        self._noise_std = tuple(np.asarray(std, dtype=float) if any(std) else None
                                for std in (d.noise_eta_std, d.noise_nu_std))
        th = self.thrusters
        self._params = PeriodParams(
            cfg.inner_steps, cfg.sim.inner_dt, self.pid is not None,
            cfg.smc.command_hold == "ramp", cfg.smc.feedforward, self.smc.gains,
            _PID_OFF if self.pid is None else self.pid.gains, self.plant.coefficients,
            self.current, self.tau_d, th.B, th.B_pinv, float(th.f_max), cfg.thrusters.saturate)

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
        self._build(cfg)
        if self.outer is not None:
            self.outer.configure(cfg)
        return change

    def reset(self) -> None:
        """Back to the initial state at t = 0, with the noise generator re-seeded."""
        ic = self.cfg.initial_state
        self.t = 0.0
        self._t0 = 0.0  # t = _t0 + k T: exact multiples of T, rebased when T changes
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
        out = period_kernel(
            PeriodState(self.eta, self.nu, st.sigma1, st.sigma2, st.tau_est, integral,
                        self._saturated),
            PeriodInput(eta_m, nu_m, eta_noise, nu_noise, ref_eta, ref_eta_dot, prev_cmd, dnu,
                        cmd),
            self._params)
        new, s, peak, sat = out.state, out.s, out.peak, out.sat_steps
        eta, nu = new.eta, new.nu

        self.k += 1
        self.t = self._t0 + self.k * (n_inner * dt)
        if not all(map(math.isfinite, eta.tolist() + nu.tolist())):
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
        eta_d, _, nu_d = self.reference.at(self.t)
        if plan is None:
            return StepRecord(
                t=self.t, eta=eta, nu=nu, eta_d=eta_d, nu_d=nu_d, nu_cmd=cmd, dnu_cmd=dnu,
                tau=out.tau_sum / n_inner, thrust=peak, sat_steps=sat, predicted=None,
                solve_time_s=0.0, step_time_s=0.0, status=status, iterations=0, s=s,
                tau_est=self.smc_state.tau_est, limits_active=_NO_LIMITS)
        return StepRecord(
            t=self.t, eta=eta, nu=nu, eta_d=eta_d, nu_d=nu_d, nu_cmd=cmd, dnu_cmd=dnu,
            tau=out.tau_sum / n_inner, thrust=peak, sat_steps=sat, predicted=plan.predicted_eta,
            solve_time_s=float(plan.solve_time_s), step_time_s=float(plan.step_time_s),
            status=status, iterations=int(plan.iterations), s=s,
            tau_est=self.smc_state.tau_est, limits_active=_limits_active(plan),
            activity=plan.activity,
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
_NO_LIMITS = np.zeros((2, 4), dtype=bool)
_NO_LIMITS.setflags(write=False)  # shared by every record without an outer controller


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


def period_kernel(state: PeriodState, inputs: PeriodInput, params: PeriodParams,
                  ) -> PeriodOutput:
    """The ``n_inner`` inner steps of ``dt`` (s) of one control period: controller ->
    allocation -> RK4 plant at each, in that order, from ``state`` (the true plant state and
    the controllers' integrators before the period) to the returned one; the inputs are not
    changed.

    Controller: the adaptive SMC (:func:`~uuv_dash.smc.smc_law`, eqs. 20-26) tracking nu_c
    ramped from ``prev_cmd`` by ``dnu`` across the period (``ramp``, with the ramp's rate as
    nu_c_dot) or held at ``cmd`` (rate 0); or, if ``pid``, the force-level PID
    (:func:`~uuv_dash.baselines.pid_force`) on the reference rows. The controllers see the
    measured eta_m, nu_m at the first inner step and the true state plus that step's noise row
    at the later ones. Then the allocation (:func:`~uuv_dash.allocation.allocate_thrust`,
    clipped at f_max if ``saturate``) and the plant (:func:`~uuv_dash.vehicle.rk4_step`, eqs.
    3-4, with the current and the force disturbance). While a demanded thrust is past f_max
    (saturation on), the next step's SMC integrators hold (anti-windup).

    The one place where the bundles meet the compiled code's positional parameters: numba's
    dispatcher types a named tuple in Python, at ~13 us a call against ~4 us for the same
    arrays as separate arguments (docs/performance.md), so the kernel takes the fields in the
    bundles' order under the fields' names (tests/test_sim.py checks both).
    """
    out = _period_steps(*state, *inputs, *params)
    return PeriodOutput(PeriodState(*out[:7]), *out[7:])


@kernel
def _period_steps(eta: Array, nu: Array, sigma1: Array, sigma2: Array, tau_est: Array,
                  integral: Array, saturated: bool, eta_m: Array, nu_m: Array,
                  eta_noise: Array, nu_noise: Array, ref_eta: Array, ref_eta_dot: Array,
                  prev_cmd: Array, dnu: Array, cmd: Array, n_inner: int, dt: float, pid: bool,
                  ramp: bool, feedforward: bool, smc_gains: Array, pid_gains: Array,
                  plant: Array, current: Array, tau_d: Array, B: Array, B_pinv: Array,
                  f_max: float, saturate: bool,
                  ) -> tuple[Array, Array, Array, Array, Array, Array, bool, Array, Array,
                             Array, Array]:
    """:func:`period_kernel` on the fields of its bundles; returns those of PeriodState, then
    the rest of PeriodOutput's."""
    eta, nu, integral = eta.copy(), nu.copy(), integral.copy()  # the state is advanced in these
    sigma1, sigma2, tau_est = sigma1.copy(), sigma2.copy(), tau_est.copy()
    s, tau_sum = np.zeros(4), np.zeros(4)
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
    return eta, nu, sigma1, sigma2, tau_est, integral, saturated, s, tau_sum, peak, sat_steps


def _limits_active(plan: OuterResult) -> Array:
    """StepRecord.limits_active of an outer controller's result (all False without limits)."""
    if plan.active_nu is None or plan.active_dnu is None:
        return np.zeros((2, 4), dtype=bool)
    return np.stack((plan.active_nu[0], plan.active_dnu[0]))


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
