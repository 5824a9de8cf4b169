"""The closed loop: outer controller -> (SMC) -> allocation -> plant, one control period a step.

Pure and deterministic: no threads, no wall clock in the dynamics (compute times are only
measured and recorded). ``Simulation.step`` advances one control period T = ``mpc.sample_time``:

* ``mpc-smc`` / ``backstepping``: the outer controller turns the measured pose into a velocity
  command nu_c once per period; the adaptive SMC turns it into tau at every inner step,
  with nu_c ramped across the period (``smc.command_hold == "ramp"``) or held;
* ``pid``: a force-level PID at every inner step (it has no velocity command: nu_cmd is NaN).

Measurement noise (seeded) corrupts what the controllers see, never the plant's own state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from uuv_dash.allocation import Thrusters
from uuv_dash.baselines import Backstepping, Pid, pose_error
from uuv_dash.config import RunConfig
from uuv_dash.reference import Reference, make_reference
from uuv_dash.smc import AdaptiveSmc, SmcState
from uuv_dash.vehicle import VehicleModel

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

    def _measure(self, eta: Array, nu: Array) -> tuple[Array, Array]:
        d = self.cfg.disturbance
        if any(d.noise_eta_std):
            eta = eta + self.rng.normal(0.0, d.noise_eta_std)
        if any(d.noise_nu_std):
            nu = nu + self.rng.normal(0.0, d.noise_nu_std)
        return eta, nu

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
        period = n_inner * dt
        eta_m, nu_m = self._measure(self.eta, self.nu)
        prev_cmd = self.nu_cmd
        plan = None
        if self.outer is not None:
            plan = self.outer.step(self.t, eta_m, prev_cmd, self.reference)
            cmd = np.asarray(plan.nu_cmd, dtype=float)
        else:
            cmd = np.full(4, np.nan)
        ramp = cfg.smc.command_hold == "ramp"
        dnu = cmd - prev_cmd
        cmd_rate = (dnu / period if ramp else np.zeros(4)).tolist()

        # The inner loop runs on plain floats: on 4- and 5-vectors numpy's fixed cost per call
        # is many times the arithmetic (see docs/performance.md). Same operations, same order.
        eta, nu = self.eta.tolist(), self.nu.tolist()
        eta_mf, nu_mf = eta_m.tolist(), nu_m.tolist()
        if ramp:  # nu_c at each inner step, ramped from the previous command to the new one
            fracs = np.arange(1, n_inner + 1) / n_inner
            commands = (prev_cmd + fracs[:, None] * dnu).tolist()
        else:
            commands = [cmd.tolist()] * n_inner
        st = self.smc_state
        smc = (st.sigma1.tolist(), st.sigma2.tolist(), st.tau_est.tolist())
        current, tau_d = self.current.tolist(), self.tau_d.tolist()
        # The loop's callees, looked up once (ten times a period adds up at this rate).
        plant_step, allocate = _float_step(self.plant), self.thrusters.allocate_floats
        control, pid = self.smc.control_floats, self.pid
        if pid is not None:  # the reference at every inner step, in one evaluation
            ref = self.reference.window(self.t + dt * np.arange(n_inner))
        forces: list[list[float]] = []  # demanded tau and normalised thrust per inner step
        demands: list[list[float]] = []
        s = [0.0] * 4
        saturated = self._saturated
        saturate = cfg.thrusters.saturate
        noisy = any(cfg.disturbance.noise_eta_std) or any(cfg.disturbance.noise_nu_std)
        for i in range(n_inner):
            if i > 0:
                if noisy:
                    e_m, n_m = self._measure(np.array(eta), np.array(nu))
                    eta_mf, nu_mf = e_m.tolist(), n_m.tolist()
                else:
                    eta_mf, nu_mf = eta, nu
            if pid is not None:
                tau = pid.force(ref.eta[i], ref.eta_dot[i], np.array(eta_mf), np.array(nu_mf),
                                dt).tolist()
            else:
                tau, s, smc = control(smc, commands[i], cmd_rate, nu_mf, dt, saturated)
            demand, tau_applied = allocate(tau)
            forces.append(tau)
            demands.append(demand)
            saturated = saturate and any([abs(x) > 1.0 for x in demand])
            eta, nu = plant_step(eta, nu, tau_applied, dt, current, tau_d)
        peak, sat = _thrust_summary(np.array(demands))

        self.k += 1
        self.t = self.k * period
        eta_a, nu_a = np.array(eta), np.array(nu)
        if not (all(map(math.isfinite, eta)) and all(map(math.isfinite, nu))):
            self.diverged = True
            status = "diverged"
        else:
            status = plan.status if plan is not None else "ok"
        self.eta, self.nu = eta_a, nu_a
        if self.pid is None:
            self.smc_state = SmcState(*(np.array(v) for v in smc))
        self._saturated = saturated
        if self.outer is not None:
            self.nu_cmd = cmd
        eta_d, _, nu_d = self.reference.at(self.t)
        return StepRecord(
            t=self.t, eta=eta_a, nu=nu_a, eta_d=eta_d, nu_d=nu_d, nu_cmd=cmd, dnu_cmd=dnu,
            tau=np.add.reduce(np.array(forces), axis=0) / n_inner, thrust=peak, sat_steps=sat,
            predicted=getattr(plan, "predicted_eta", None),
            solve_time_s=float(getattr(plan, "solve_time_s", 0.0)),
            step_time_s=float(getattr(plan, "step_time_s", 0.0)),
            status=status, iterations=int(getattr(plan, "iterations", 0)),
            s=np.array(s), tau_est=self.smc_state.tau_est,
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


def signed_peak(values: Array) -> Array:
    """Per column of ``values`` (n, m) the entry of largest magnitude (the first of equal ones),
    0 where all are 0 or there are no rows; NaN entries are passed over."""
    if len(values) == 0:
        return np.zeros(values.shape[1:])
    mag = np.abs(values)
    mag[np.isnan(mag)] = -1.0
    rows, cols = mag.argmax(axis=0), np.arange(values.shape[1])
    return np.where(mag[rows, cols] > 0.0, values[rows, cols], 0.0)


def _thrust_summary(demand: Array) -> tuple[Array, Array]:
    """(signed peak, steps with |demand| > 1) of a period's normalised thrust (inner steps, 5)."""
    return signed_peak(demand), (np.abs(demand) > 1.0).sum(axis=0)


def _float_step(plant: Any) -> Callable[..., tuple[list[float], list[float]]]:
    """The plant's integrator on lists of floats (``VehicleModel.step_floats``). A stand-in
    plant with only the array ``step`` (tests inject faults so) is wrapped to the same form."""
    fast = getattr(plant, "step_floats", None)
    if fast is not None:
        return fast

    def step(eta: list[float], nu: list[float], tau: Sequence[float], dt: float,
             current: list[float], tau_d: list[float]) -> tuple[list[float], list[float]]:
        e, n = plant.step(np.array(eta), np.array(nu), np.array(tau), dt, np.array(current),
                          np.array(tau_d))
        return np.asarray(e, dtype=float).tolist(), np.asarray(n, dtype=float).tolist()

    return step


def run_config(cfg: RunConfig, controller: str | None = None) -> list[StepRecord]:
    """Simulate ``cfg`` from its initial state to its duration."""
    return Simulation(cfg, controller).run()
