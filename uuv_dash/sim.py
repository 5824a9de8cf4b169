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
        cmd_rate = (cmd - prev_cmd) / period if ramp else np.zeros(4)

        eta, nu, smc_state = self.eta, self.nu, self.smc_state
        tau_sum = np.zeros(4)
        peak = np.zeros(5)
        sat = np.zeros(5, dtype=int)
        s = np.zeros(4)
        saturated = self._saturated
        for i in range(n_inner):
            t_i = self.t + i * dt
            if i > 0:
                eta_m, nu_m = self._measure(eta, nu)
            if self.pid is not None:
                eta_d, eta_d_dot, _ = self.reference.at(t_i)
                tau = self.pid.force(eta_d, eta_d_dot, eta_m, nu_m, dt)
            else:
                nu_c = prev_cmd + (i + 1) / n_inner * (cmd - prev_cmd) if ramp else cmd
                out = self.smc.control(smc_state, nu_c, cmd_rate, nu_m, dt, saturated)
                tau, s, smc_state = out.tau, out.s, out.state
            alloc = self.thrusters.allocate(tau)
            bigger = np.abs(alloc.norm_demand) > np.abs(peak)
            peak = np.where(bigger, alloc.norm_demand, peak)
            over = np.abs(alloc.norm_demand) > 1.0
            sat += over
            saturated = self.cfg.thrusters.saturate and bool(over.any())
            tau_sum += tau
            eta, nu = self.plant.step(eta, nu, alloc.tau_applied, dt, self.current, self.tau_d)

        self.k += 1
        self.t = self.k * period
        if not (np.all(np.isfinite(eta)) and np.all(np.isfinite(nu))):
            self.diverged = True
            status = "diverged"
        else:
            status = plan.status if plan is not None else "ok"
        self.eta, self.nu, self.smc_state = eta, nu, smc_state
        self._saturated = saturated
        dnu = cmd - prev_cmd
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
            s=s, tau_est=smc_state.tau_est,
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


def run_config(cfg: RunConfig, controller: str | None = None) -> list[StepRecord]:
    """Simulate ``cfg`` from its initial state to its duration."""
    return Simulation(cfg, controller).run()
