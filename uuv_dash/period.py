"""The compiled control period: the inner steps of one period as one numba kernel.

``period_kernel(state, inputs, params)`` takes three NamedTuples (``PeriodState``,
``PeriodInput``, ``PeriodParams``: the constants built once per config by
``sim.Simulation``) and returns a ``PeriodOutput``. It calls the pieces' own kernels
(``smc_law``, ``pid_force``, ``allocate_units``, ``rk4_step``: the same code their array
APIs wrap). ``thrust_summary`` / ``signed_peak`` summarise normalised thrust for the records
and for ``metrics``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from uuv_dash.allocation import allocate_units, normalised_thrust
from uuv_dash.baselines import pid_force
from uuv_dash.jit import floats, kernel
from uuv_dash.runlog import (
    DNU,
    ETA,
    INTEGRAL,
    NU,
    SIGMA1,
    SIGMA2,
    TAU_ERROR_SQ,
    TAU_EST,
    THRUST,
    store,
)
from uuv_dash.runlog import S as S_COL
from uuv_dash.smc import smc_law
from uuv_dash.vehicle import rk4_step

Array = np.ndarray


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
    current: Array
    """(n_inner, 3) earth-frame current (m/s) at each inner step (``Simulation._plant_rows``)."""
    tau_d: Array
    """(n_inner, 4) body-frame force disturbance at each inner step."""
    B_pinv: Array
    """(n_inner, N, m) the allocation's pseudo-inverse at each inner step: of the thruster
    efficiencies it knows (docs/plant.md)."""
    efficiency: Array
    """(n_inner, N) the thrusters' efficiencies (0 dead .. 1 healthy) the plant applies."""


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
    B: Array
    """(m, N) allocation matrix (``allocation.Thrusters.B``: the rows X, Y, Z, N, and K, M
    where the thrusters make them), ``slots`` (4,) the rows of X, Y, Z, N in it, ``f_lo`` and
    ``f_hi`` (N,) the thrust limits (N)."""
    slots: Array
    f_lo: Array
    f_hi: Array
    saturate: bool
    scaled: bool
    """The ``scaled`` allocation (B^+ tau shrunk as one vector) rather than per-thruster
    clipping; the ``qp`` one runs the inner steps in Python (``Simulation._period_qp``)."""


class PeriodOutput(NamedTuple):
    """What :func:`period_kernel` returns: fresh arrays, the inputs are not changed."""

    state: PeriodState
    s: Array
    """(4,) the SMC's surface after the last inner step (zeros under the PID)."""
    tau_sum: Array
    """(4,) sum of the demanded tau over the inner steps."""
    peak: Array
    """(N,) signed peak of the normalised thrust demand."""
    sat_steps: Array
    """(N,) inner steps with |demand| > 1."""
    tau_delivered_sum: Array
    """(4,) sum of the delivered force B (e * f) over the inner steps."""
    tau_error_sq: Array
    """(4,) sum over the inner steps of (delivered - demanded tau)^2."""
    delivered_peak: Array
    """(N,) signed peak of the delivered normalised thrust of e_i f_i."""


def signed_peak(values: Array) -> Array:
    """Per column of ``values`` (n, m) the entry of largest magnitude (the first of equal ones),
    0 where all are 0 or there are no rows; NaN entries are passed over."""
    return thrust_summary(floats(values))[0]


@kernel
def thrust_summary(values: Array) -> tuple[Array, Array]:
    """(:func:`signed_peak`, count of entries with |value| > 1) per column of ``values``
    (n, m), shapes (m,) and (m,) int: for normalised thrust, the peak and the saturated steps."""
    peak, count = np.zeros(values.shape[1]), np.zeros(values.shape[1], np.int64)
    summary_into(values, peak, count)
    return peak, count


@kernel
def summary_into(values: Array, peak: Array, count: Array) -> None:
    """:func:`thrust_summary` written into ``peak`` and ``count`` (m,) (int or float)."""
    peak[:] = 0.0
    count[:] = 0
    mag = np.zeros(values.shape[1])  # of the peak so far; a NaN never compares greater
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            m = abs(values[i, j])
            if m > mag[j]:
                mag[j], peak[j] = m, values[i, j]
            if m > 1.0:
                count[j] += 1


def period_kernel(state: PeriodState, inputs: PeriodInput, params: PeriodParams,
                  steps: Callable[..., tuple[Any, ...]] | None = None) -> PeriodOutput:
    """The ``n_inner`` inner steps of ``dt`` (s) of one control period: controller ->
    allocation -> RK4 plant at each, in that order, from ``state`` (the true plant state and
    the controllers' integrators before the period) to the returned one; the inputs are not
    changed.

    Controller: the adaptive SMC (:func:`~uuv_dash.smc.smc_law`, eqs. 20-26) tracking nu_c
    ramped from ``prev_cmd`` by ``dnu`` across the period (``ramp``, with the ramp's rate as
    nu_c_dot) or held at ``cmd`` (rate 0); or, if ``pid``, the force-level PID
    (:func:`~uuv_dash.baselines.pid_force`) on the reference rows. The controllers see the
    measured eta_m, nu_m at the first inner step and the true state plus that step's noise row
    at the later ones. Then the allocation (:func:`~uuv_dash.allocation.allocate_units`
    with that step's pseudo-inverse and thruster efficiencies; clipped at f_max if
    ``saturate``, or shrunk as one vector if also ``scaled``) and the plant
    (:func:`~uuv_dash.vehicle.rk4_step`, eqs. 3-4, with that step's current and force
    disturbance). While a demanded thrust is past f_max (saturation on), the next step's SMC
    integrators hold (anti-windup). ``steps`` replaces the compiled steps (the qp allocation's
    Python loop, :meth:`Simulation._period_qp`, which takes the same fields).

    The one place where the bundles meet the compiled code's positional parameters: numba's
    dispatcher types a named tuple in Python, at ~13 us a call against ~4 us for the same
    arrays as separate arguments (docs/performance.md), so the kernel takes the fields in the
    bundles' order under the fields' names (tests/test_sim.py checks both).
    """
    out = (steps or _period_steps)(*state, *inputs, *params)
    return PeriodOutput(PeriodState(*out[:7]), *out[7:])


@kernel
def _period_steps(eta: Array, nu: Array, sigma1: Array, sigma2: Array, tau_est: Array,
                  integral: Array, saturated: bool, eta_m: Array, nu_m: Array,
                  eta_noise: Array, nu_noise: Array, ref_eta: Array, ref_eta_dot: Array,
                  prev_cmd: Array, dnu: Array, cmd: Array, current: Array, tau_d: Array,
                  B_pinv: Array, efficiency: Array, n_inner: int, dt: float, pid: bool,
                  ramp: bool, feedforward: bool, smc_gains: Array, pid_gains: Array,
                  plant: Array, B: Array, slots: Array, f_lo: Array, f_hi: Array,
                  saturate: bool, scaled: bool,
                  ) -> tuple[Array, Array, Array, Array, Array, Array, bool, Array, Array,
                             Array, Array, Array, Array, Array]:
    """:func:`period_kernel` on the fields of its bundles; returns those of PeriodState, then
    the rest of PeriodOutput's, as fresh arrays (:func:`period_into` writes them into given
    ones)."""
    n = B.shape[1]
    out = (np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4),
           np.empty(4), np.empty(4), np.empty(n), np.empty(n, np.int64), np.empty(4),
           np.empty(4), np.empty(n))
    saturated = period_into(eta, nu, sigma1, sigma2, tau_est, integral, saturated, eta_m,
                            nu_m, eta_noise, nu_noise, ref_eta, ref_eta_dot, prev_cmd, dnu,
                            cmd, current, tau_d, B_pinv, efficiency, n_inner, dt, pid, ramp,
                            feedforward, smc_gains, pid_gains, plant, B, slots, f_lo, f_hi,
                            saturate, scaled, *out)
    return (out[0], out[1], out[2], out[3], out[4], out[5], saturated, out[6], out[7],
            out[8], out[9], out[10], out[11], out[12])


@kernel
def period_into(eta: Array, nu: Array, sigma1: Array, sigma2: Array, tau_est: Array,
                integral: Array, saturated: bool, eta_m: Array, nu_m: Array,
                eta_noise: Array, nu_noise: Array, ref_eta: Array, ref_eta_dot: Array,
                prev_cmd: Array, dnu: Array, cmd: Array, current: Array, tau_d: Array,
                B_pinv: Array, efficiency: Array, n_inner: int, dt: float, pid: bool,
                ramp: bool, feedforward: bool, smc_gains: Array, pid_gains: Array,
                plant: Array, B: Array, slots: Array, f_lo: Array, f_hi: Array,
                saturate: bool, scaled: bool, eta_out: Array, nu_out: Array,
                sigma1_out: Array, sigma2_out: Array, tau_est_out: Array,
                integral_out: Array, s: Array, tau_sum: Array, peak: Array,
                sat_steps: Array, delivered_sum: Array, error_sq: Array,
                delivered_peak: Array) -> bool:
    """The period's inner steps, written into the ``*_out`` arrays (the advanced state, each
    (4,)) and the rest of PeriodOutput's fields (``s`` ... ``delivered_peak``; ``sat_steps``
    may be int or float); the inputs are not changed. Returns the anti-windup flag. The one
    loop of the 4-DOF period: :func:`_period_steps` and the simulator's record rows
    (``uuv_dash.runlog``) both call it."""
    eta, nu, integral = _copied(eta, eta_out), _copied(nu, nu_out), _copied(integral,
                                                                            integral_out)
    sigma1, sigma2 = _copied(sigma1, sigma1_out), _copied(sigma2, sigma2_out)
    tau_est = _copied(tau_est, tau_est_out)  # the state is advanced in these
    s[:] = 0.0
    tau_sum[:] = 0.0
    delivered_sum[:] = 0.0
    error_sq[:] = 0.0
    nu_c = cmd.copy()  # the held command, or the ramp's value at each step
    rate = dnu / (n_inner * dt) if ramp else np.zeros(4)
    tau, tau_applied = np.empty(4), np.empty(4)
    measured_eta, measured_nu = np.empty(4), np.empty(4)  # the later steps' noisy measurements
    n = B.shape[1]
    f, f_applied, demands = np.empty(n), np.empty(n), np.empty((n_inner, n))
    delivered = np.empty((n_inner, n))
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
        allocate_units(tau, slots, B, B_pinv[i], efficiency[i], f_lo, f_hi, saturate, scaled,
                       f, f_applied, tau_applied, demands[i])
        tau_sum += tau
        for j in range(4):
            delivered_sum[j] += tau_applied[j]
            error_sq[j] += (tau_applied[j] - tau[j]) ** 2
        for k in range(n):
            delivered[i, k] = normalised_thrust(efficiency[i, k] * f_applied[k], f_lo[k],
                                                f_hi[k])
        over = False
        for k in range(n):
            if abs(demands[i, k]) > 1.0:
                over = True
        saturated = saturate and over
        rk4_step(eta, nu, tau_applied, dt, plant, current[i], True, tau_d[i])
    summary_into(demands, peak, sat_steps)
    summary_into(delivered, delivered_peak, np.empty(n))
    return saturated


@kernel
def _copied(src: Array, dst: Array) -> Array:
    """``dst`` holding a copy of ``src``."""
    dst[:] = src
    return dst


@kernel
def period_row(rows: Array, row: int, t: float, eta_d: Array, nu_d: Array, ref_row: int,
               eta: Array, nu: Array, sigma1: Array, sigma2: Array, tau_est: Array,
               integral: Array, saturated: bool, eta_m: Array, nu_m: Array,
               eta_noise: Array, nu_noise: Array, ref_eta: Array, ref_eta_dot: Array,
               prev_cmd: Array, cmd: Array, current: Array, tau_d: Array,
               B_pinv: Array, efficiency: Array, n_inner: int, dt: float, pid: bool,
               ramp: bool, feedforward: bool, smc_gains: Array, pid_gains: Array,
               plant: Array, B: Array, slots: Array, f_lo: Array, f_hi: Array,
               saturate: bool, scaled: bool) -> tuple[bool, int]:
    """One period (:func:`period_into`, the bundles' fields without ``dnu``, which is
    ``cmd - prev_cmd``) written as record row ``row`` of ``rows`` (``uuv_dash.runlog``): the
    advanced state, the record's fields, the end time ``t`` (s) and the reference at it, row
    ``ref_row`` of the blocks ``eta_d``, ``nu_d`` (``Reference.period_block``). Returns the
    anti-windup flag and the divergence verdict of the new state (``divergence.verdict``)."""
    r = rows[row]
    n = B.shape[1]
    dnu = r[DNU:DNU + 4]  # the dnu_cmd column, written here first
    for j in range(4):
        dnu[j] = cmd[j] - prev_cmd[j]
    tau_sum, delivered_sum = np.empty(4), np.empty(4)
    sat = period_into(eta, nu, sigma1, sigma2, tau_est, integral, saturated, eta_m, nu_m,
                      eta_noise, nu_noise, ref_eta, ref_eta_dot, prev_cmd, dnu, cmd, current,
                      tau_d, B_pinv, efficiency, n_inner, dt, pid, ramp, feedforward,
                      smc_gains, pid_gains, plant, B, slots, f_lo, f_hi, saturate, scaled,
                      r[ETA:ETA + 4], r[NU:NU + 4], r[SIGMA1:SIGMA1 + 4],
                      r[SIGMA2:SIGMA2 + 4], r[TAU_EST:TAU_EST + 4],
                      r[INTEGRAL:INTEGRAL + 4], r[S_COL:S_COL + 4], tau_sum,
                      r[THRUST:THRUST + n], r[THRUST + n:THRUST + 2 * n], delivered_sum,
                      r[TAU_ERROR_SQ:TAU_ERROR_SQ + 4], r[THRUST + 2 * n:THRUST + 3 * n])
    code = store(r, t, eta_d[ref_row], nu_d[ref_row], cmd, prev_cmd, efficiency[n_inner - 1],
                 n_inner, tau_sum, delivered_sum, sat)
    return sat, code
