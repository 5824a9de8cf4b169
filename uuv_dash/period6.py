"""The control period on the 6-DOF plant (``plant.model: "6dof"``), as one compiled kernel.

The same inner steps as the 4-DOF period kernel (``uuv_dash.period``): controller (the adaptive
SMC on the ramped or held velocity command, or the force-level PID) -> allocation
(:func:`~uuv_dash.allocation.allocate_units`, any N thrusters, roll and pitch moments held at
zero where the thrusters make them) -> plant, here :func:`~uuv_dash.plant6.rk4_step6`. The
controllers were designed on the decoupled 4-DOF model and see only the 4-DOF part of the
6-DOF state: (x, y, z, psi) and (u, v, w, r). The plant gets the thrusters' commands times
their efficiencies; their forces follow through each thruster's lag.

State ``x`` (12 + N,) = [eta (6), nu (6), f (N)] (``uuv_dash.plant6``). The force disturbance
tau_d (4,) acts on X, Y, Z, N.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from uuv_dash.allocation import allocate_units, normalised_thrust
from uuv_dash.baselines import pid_force
from uuv_dash.jit import kernel
from uuv_dash.period import PeriodInput, PeriodOutput, PeriodParams, PeriodState
from uuv_dash.plant6 import Plant6, rk4_step6
from uuv_dash.smc import smc_law

if TYPE_CHECKING:
    from uuv_dash.allocation import Thrusters

Array = np.ndarray
POSE4 = np.array([0, 1, 2, 5], dtype=np.int64)
"""x, y, z, psi in eta (and u, v, w, r in nu): what the controllers see."""


@kernel
def period6_steps(x: Array, sigma1: Array, sigma2: Array, tau_est: Array, integral: Array,
                  saturated: bool, eta_m: Array, nu_m: Array, eta_noise: Array,
                  nu_noise: Array, ref_eta: Array, ref_eta_dot: Array, prev_cmd: Array,
                  dnu: Array, cmd: Array, current: Array, tau_d: Array, B_pinv: Array,
                  efficiency: Array, n_inner: int, dt: float, pid: bool, ramp: bool,
                  feedforward: bool, smc_gains: Array, pid_gains: Array, plant: tuple,
                  coriolis: bool, B: Array, slots: Array, f_lo: Array, f_hi: Array,
                  saturate: bool, scaled: bool, hold_slots: Array, hold: Array) -> tuple:
    """One control period of ``n_inner`` steps of ``dt`` (s) on the 6-DOF plant.

    Arguments as the 4-DOF period kernel's, except: ``x`` the plant state (12 + N,);
    ``B_pinv`` (n_inner, N, m) and ``efficiency`` (n_inner, N); ``plant`` the
    :attr:`~uuv_dash.plant6.Plant6.params` tuple and ``coriolis`` its switch; ``B`` (m, N),
    ``slots`` (4,), ``f_lo``, ``f_hi`` (N,) the allocation's (``allocation.Thrusters``);
    ``hold_slots`` (0 or 2,) the rows of K and M in B that a roll and pitch hold commands, with
    the gains ``hold`` (4,) (kp roll, kp pitch, kd roll, kd pitch): K = -kp phi - kd p,
    M = -kp theta - kd q (none: K = M = 0).

    Returns (x, sigma1, sigma2, tau_est, integral, saturated, s, tau_sum, peak, sat_steps,
    delivered_sum, error_sq, delivered_peak, roll_pitch_peak): the advanced state (fresh
    arrays), the SMC surface (4,), sums over the steps of the demanded and delivered (by the
    allocation, before the lag) X, Y, Z, N and of their squared difference (4,), the signed
    peaks of demanded and delivered normalised thrust and the steps past the limit (N,), and
    the largest |phi| and |theta| (2,) over the steps.
    """
    n = B.shape[1]
    x = x.copy()
    integral = integral.copy()
    sigma1, sigma2, tau_est = sigma1.copy(), sigma2.copy(), tau_est.copy()
    s, tau_sum, delivered_sum, error_sq = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    nu_c = cmd.copy()
    rate = dnu / (n_inner * dt) if ramp else np.zeros(4)
    k = 4 + hold_slots.shape[0]
    rows = np.empty(k, np.int64)
    rows[:4] = slots
    rows[4:] = hold_slots
    tau, tau_applied = np.zeros(k), np.empty(k)
    meas_eta, meas_nu = np.empty(4), np.empty(4)
    f, f_cmd, demand = np.empty(n), np.empty(n), np.empty(n)
    applied = np.empty(n)
    peak, delivered_peak = np.zeros(n), np.zeros(n)
    peak_mag, delivered_mag = np.zeros(n), np.zeros(n)
    sat_steps = np.zeros(n, np.int64)
    roll_pitch = np.zeros(2)
    tau_d6 = np.zeros(6)
    for i in range(n_inner):
        if i > 0:  # the controllers measure the 4-DOF part of the state the last step left
            for j in range(4):
                meas_eta[j] = x[POSE4[j]] + (eta_noise[i, j] if eta_noise.shape[0] else 0.0)
                meas_nu[j] = x[6 + POSE4[j]] + (nu_noise[i, j] if nu_noise.shape[0] else 0.0)
            eta_m, nu_m = meas_eta, meas_nu
        if pid:
            pid_force(pid_gains, integral, ref_eta[i], ref_eta_dot[i], eta_m, nu_m, dt, tau[:4])
        else:
            if ramp:
                for j in range(4):
                    nu_c[j] = prev_cmd[j] + (i + 1) / n_inner * dnu[j]
            smc_law(smc_gains, feedforward, sigma1, sigma2, tau_est, nu_c, rate, nu_m, dt,
                    saturated, tau[:4], s)
        if k == 6:  # the roll and pitch hold on the true attitude (an inner loop of its own)
            tau[4] = -hold[0] * x[3] - hold[2] * x[9]
            tau[5] = -hold[1] * x[4] - hold[3] * x[10]
        allocate_units(tau, rows, B, B_pinv[i], efficiency[i], f_lo, f_hi, saturate, scaled,
                       f, f_cmd, tau_applied, demand)
        over = False
        for k in range(n):
            applied[k] = efficiency[i, k] * f_cmd[k]
            d = normalised_thrust(applied[k], f_lo[k], f_hi[k])
            if abs(demand[k]) > peak_mag[k]:
                peak_mag[k], peak[k] = abs(demand[k]), demand[k]
            if abs(d) > delivered_mag[k]:
                delivered_mag[k], delivered_peak[k] = abs(d), d
            if abs(demand[k]) > 1.0:
                sat_steps[k] += 1
                over = True
        saturated = saturate and over
        for j in range(4):
            tau_sum[j] += tau[j]
            delivered_sum[j] += tau_applied[j]
            error_sq[j] += (tau_applied[j] - tau[j]) ** 2
            tau_d6[POSE4[j]] = tau_d[i, j]
        rk4_step6(x, applied, dt, plant, current[i], True, tau_d6, coriolis)
        roll_pitch[0] = max(roll_pitch[0], abs(x[3]))
        roll_pitch[1] = max(roll_pitch[1], abs(x[4]))
    return (x, sigma1, sigma2, tau_est, integral, saturated, s, tau_sum, peak, sat_steps,
            delivered_sum, error_sq, delivered_peak, roll_pitch)


def period6(x6: Array, plant: Plant6, th: Thrusters, p: PeriodParams, state: PeriodState,
            inputs: PeriodInput, hold: Array) -> tuple[Array, PeriodOutput, dict[str, Any]]:
    """One period on the 6-DOF plant from the state ``x6`` (12 + N,): the advanced state, the
    kernel's output in the 4-DOF kernel's form (``state.eta``/``nu`` are ignored: the plant
    state is ``x6``) and the record's 6-DOF fields (``eta6``, ``nu6``, ``roll_pitch``).
    ``hold`` (4,): the roll and pitch hold's gains (``plant.attitude_kp``, ``attitude_kd``);
    all zero, or thrusters that make no K and M, hold K = M = 0."""
    hold_slots = th.attitude_slots if np.any(hold) else th.attitude_slots[:0]
    out = period6_steps(x6, *state[2:], *inputs, p.n_inner, p.dt, p.pid, p.ramp,
                        p.feedforward, p.smc_gains, p.pid_gains, plant.params, plant.coriolis,
                        th.B, th.slots, th.f_lo, th.f_hi, p.saturate, p.scaled, hold_slots,
                        hold)
    x = out[0]
    new = PeriodState(x[POSE4], x[6 + POSE4], *out[1:6])
    return x, PeriodOutput(new, *out[6:13]), {"eta6": x[:6].copy(), "nu6": x[6:12].copy(),
                                              "roll_pitch": out[13]}
