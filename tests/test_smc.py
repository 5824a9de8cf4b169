"""Adaptive SMC inner loop in a loop built here: AdaptiveSmc -> the RK4 plant step, dt 0.01.

Expected behaviour is derived from the control law (smc.py docstring, docs/paper.md):

* exact model: M s_dot = -K s - (tau_est + d), tau_est_dot = Gamma s, and
  e'' + 2 Lambda e' + Lambda^2 e = s'' per DOF, so the closed loop is linear with characteristic
  polynomial (p + Lambda)^2 (M p^2 + K p + Gamma) whatever the (cancelled) damping is;
* at any equilibrium e = 0, sigma1 = 0 and tau + d = D(nu_c) nu_c, so
  tau_est -> -d - (D_hat(nu_c) - D(nu_c)) nu_c  (M_hat drops out: nu_dot = nu_c_dot = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from oracles import damping, plant_step, smc_control
from scipy.linalg import expm

from uuv_dash.config import SmcConfig, VehicleConfig
from uuv_dash.smc import AdaptiveSmc, SmcState, smc_law
from uuv_dash.vehicle import VehicleModel

DT = 0.01
VCFG = VehicleConfig()
PLANT = VehicleModel.from_config(VCFG)
M = PLANT.m_diag  # (90, 110, 130, 9)
# Fast, explicit gains for the convergence tests (independent of the tuned defaults):
# Lambda = 4, K = 4 M, Gamma = 4 M put every closed-loop pole at -4 or -2 (double).
FAST = SmcConfig(lam=(4.0,) * 4, k=tuple(4.0 * M), gamma=tuple(4.0 * M))
NU_C = np.array([0.5, 0.2, -0.1, 0.3])
TAU_D = np.array([30.0, -20.0, 15.0, 3.0])


@dataclass
class Trace:
    t: np.ndarray
    e: np.ndarray
    s: np.ndarray
    tau_est: np.ndarray
    tau: np.ndarray
    lyapunov: np.ndarray


def closed_loop(cfg: SmcConfig, model: VehicleModel, nu_c: np.ndarray, t_end: float,
                tau_d: np.ndarray | None = None, dt: float = DT) -> Trace:
    """Constant command nu_c from rest at t = 0; the plant is the nominal FALCON model."""
    smc = AdaptiveSmc(cfg, model)
    state, eta, nu = SmcState(), np.zeros(4), np.zeros(4)
    d = np.zeros(4) if tau_d is None else tau_d
    gamma = np.asarray(cfg.gamma)
    rows: list[tuple[np.ndarray, ...]] = []
    for _ in range(round(t_end / dt)):
        out = smc_control(smc, state, nu_c, np.zeros(4), nu, dt)
        with np.errstate(divide="ignore", invalid="ignore"):
            v = 0.5 * np.sum(PLANT.m_diag * out.s**2) + 0.5 * np.sum(
                np.where(gamma > 0, (state.tau_est + d) ** 2 / gamma, 0.0))
        state = out.state
        eta, nu = plant_step(PLANT, eta, nu, out.tau, dt, tau_d=tau_d)
        rows.append((nu_c - nu, out.s, state.tau_est, out.tau, np.array(v)))
    e, s, te, tau, v = (np.array(c) for c in zip(*rows, strict=True))
    return Trace(dt * np.arange(1, len(e) + 1), e, s, te, tau, v)


def at(trace: Trace, t: float) -> int:
    return round(t / DT) - 1


def linear_error(cfg: SmcConfig, nu_c: np.ndarray, t: np.ndarray) -> np.ndarray:
    """e(t) of the continuous closed loop with an exact model, from e(0) = nu_c, via expm."""
    out = np.zeros((len(t), 4))
    for i in range(4):
        lam, k, g, m = cfg.lam[i], cfg.k[i], cfg.gamma[i], M[i]
        sv = np.array([1.0, 2 * lam, lam**2, 0.0])  # s = e + 2 lam sigma1 + lam^2 sigma2
        a = np.zeros((4, 4))  # state (e, sigma1, sigma2, tau_est)
        a[0] = np.array([-2 * lam, -(lam**2), 0.0, -1.0 / m]) - k / m * sv
        a[1, 0] = a[2, 1] = 1.0
        a[3] = g * sv
        x0 = np.array([nu_c[i], 0.0, 0.0, 0.0])
        out[:, i] = [(expm(a * tk) @ x0)[0] for tk in t]
    return out


def poles(cfg: SmcConfig) -> list[np.ndarray]:
    return [np.roots(np.polymul(np.polymul([1, lam], [1, lam]), [m, k, g]))
            for lam, k, g, m in zip(cfg.lam, cfg.k, cfg.gamma, M, strict=True)]


# ---------------------------------------------------------------------------------------------
# One step: the law as documented
# ---------------------------------------------------------------------------------------------


def test_one_step_is_the_documented_law() -> None:
    cfg = SmcConfig(lam=(1.0, 2.0, 3.0, 4.0), k=(10.0, 20.0, 30.0, 4.0),
                    gamma=(1.0, 2.0, 3.0, 0.5))
    model = VehicleModel.from_config(VCFG, 1.1, 0.9)
    lam, k, g = (np.array(x) for x in (cfg.lam, cfg.k, cfg.gamma))
    st = SmcState(np.array([0.1, -0.2, 0.3, 0.0]), np.array([0.01, 0.02, -0.03, 0.04]),
                  np.array([5.0, -4.0, 3.0, -2.0]))
    nu_c, nu_c_dot, nu = np.array([0.5, 0.1, -0.2, 0.3]), np.array([0.2, 0.0, -0.1, 0.5]), \
        np.array([0.4, 0.2, 0.0, -0.1])
    out = smc_control(AdaptiveSmc(cfg, model), st, nu_c, nu_c_dot, nu, 0.02)
    e = nu_c - nu
    s = e + 2 * lam * st.sigma1 + lam**2 * st.sigma2
    d_hat = (0.9 * np.array(VCFG.linear_damping)
             + 0.9 * np.array(VCFG.quadratic_damping) * np.abs(nu)) * nu
    tau = 1.1 * M * (nu_c_dot + 2 * lam * e + lam**2 * st.sigma1) + d_hat + st.tau_est + k * s
    np.testing.assert_allclose(out.s, s, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(out.tau, tau, rtol=1e-13)
    # forward-Euler integrators
    np.testing.assert_allclose(out.state.sigma1, st.sigma1 + 0.02 * e, rtol=1e-14)
    np.testing.assert_allclose(out.state.sigma2, st.sigma2 + 0.02 * st.sigma1, rtol=1e-14)
    np.testing.assert_allclose(out.state.tau_est, st.tau_est + 0.02 * g * s, rtol=1e-14)
    # the input state is not touched
    np.testing.assert_array_equal(st.sigma1, [0.1, -0.2, 0.3, 0.0])

    # no feed-forward: nu_c_dot is ignored
    no_ff = smc_control(AdaptiveSmc(SmcConfig(lam=cfg.lam, k=cfg.k, gamma=cfg.gamma,
                                              feedforward=False), model),
                        st, nu_c, nu_c_dot, nu, 0.02)
    np.testing.assert_allclose(no_ff.tau, tau - 1.1 * M * nu_c_dot, rtol=1e-13)


def test_saturated_step_holds_the_integrators() -> None:
    smc = AdaptiveSmc(FAST, PLANT)
    st = SmcState(np.ones(4), 2 * np.ones(4), 3 * np.ones(4))
    free = smc_control(smc, st, NU_C, np.zeros(4), np.zeros(4), DT)
    held = smc_control(smc, st, NU_C, np.zeros(4), np.zeros(4), DT, saturated=True)
    np.testing.assert_array_equal(held.tau, free.tau)  # the force is the same...
    np.testing.assert_array_equal(held.s, free.s)
    assert held.state is st  # ...but nothing is integrated (conditional-integration anti-windup)
    assert not np.array_equal(free.state.tau_est, st.tau_est)


# ---------------------------------------------------------------------------------------------
# Closed loop, exact model
# ---------------------------------------------------------------------------------------------


def test_fast_gains_put_the_poles_where_designed() -> None:
    for p in poles(FAST):
        np.testing.assert_allclose(np.sort(p.real), [-4, -4, -2, -2], atol=1e-6)


def test_nominal_velocity_step_is_tracked() -> None:
    nu_c = np.array([0.5, 0.0, 0.0, 0.0])  # u_c: 0 -> 0.5 m/s at t = 0
    tr = closed_loop(FAST, PLANT, nu_c, 8.0)
    assert np.abs(tr.e[at(tr, 4.0):]).max() < 1e-3
    assert np.abs(tr.e[-1]).max() < 1e-5
    np.testing.assert_array_equal(tr.e[:, 1:], 0.0)  # the other DOF are not disturbed
    # no uncertainty to learn: the estimate returns to zero
    assert abs(tr.tau_est[-1, 0]) < 1e-2


def test_exact_model_loop_converges_to_the_designed_linear_system() -> None:
    """With the (cancelled) nonlinear plant, e(t) approaches the continuous linear closed loop of
    the documented equations as dt -> 0, at first order (forward-Euler integrators). Uses the
    tuned defaults, so their (slow) modes are checked too."""
    cfg = SmcConfig()
    times = (0.5, 1.0, 2.0, 4.0)
    expected = linear_error(cfg, NU_C, np.array(times))
    errors = []
    for dt in (0.01, 0.005):
        tr = closed_loop(cfg, PLANT, NU_C, 4.0, dt=dt)
        idx = [round(t / dt) - 1 for t in times]
        errors.append(float(np.abs(tr.e[idx] - expected).max()))
    assert errors[0] < 5e-3 * np.abs(NU_C).max()  # 0.5 % of the step at the default dt
    assert 1.7 < errors[0] / errors[1] < 2.3, errors


def test_lyapunov_function_decreases() -> None:
    """V = 1/2 s'Ms + 1/2 (tau_est + d)' Gamma^-1 (tau_est + d), V_dot = -s'Ks <= 0."""
    tr = closed_loop(FAST, PLANT, NU_C, 10.0, tau_d=TAU_D)
    v = tr.lyapunov[:: round(0.1 / DT)]  # per 0.1 s: the discretisation wiggle is far smaller
    assert np.all(np.diff(v) <= 1e-9 * v[0])
    assert v[-1] < 1e-6 * v[0]


def test_exact_model_estimate_is_minus_the_disturbance() -> None:
    tr = closed_loop(FAST, PLANT, NU_C, 15.0, tau_d=TAU_D)
    assert np.abs(tr.e[at(tr, 8.0):]).max() < 1e-4
    np.testing.assert_allclose(tr.tau_est[-1], -TAU_D, rtol=1e-5)
    assert np.abs(tr.s[-1]).max() < 1e-6


# ---------------------------------------------------------------------------------------------
# Mismatch and disturbance
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("mass_scale", "damping_scale"), [(1.2, 1.2), (0.8, 1.2), (1.2, 0.8)])
def test_mismatch_and_disturbance_leave_no_steady_state_error(mass_scale: float,
                                                              damping_scale: float) -> None:
    model = VehicleModel.from_config(VCFG, mass_scale, damping_scale)
    tr = closed_loop(FAST, model, NU_C, 20.0, tau_d=TAU_D)
    assert np.abs(tr.e[at(tr, 12.0):]).max() < 1e-4
    assert np.abs(tr.e[-1]).max() < 1e-6
    # the estimate holds the disturbance *and* the damping-model error at nu_c
    expected = -TAU_D - (damping(model, NU_C) - damping(PLANT, NU_C))
    np.testing.assert_allclose(tr.tau_est[-1], expected, rtol=1e-5, atol=1e-6)
    assert np.abs(tr.tau_est[-1] + TAU_D).max() > 1.0  # i.e. measurably not just -tau_d


def test_adaptation_is_what_reaches_the_sliding_surface() -> None:
    """Gamma = 0: sigma2 (a double integral of e) still removes the velocity error -- the surface
    carries integral action of its own -- but s settles at tau_est_ss / K instead of 0 and
    tau_est stays 0. With Gamma > 0 the estimate takes the lumped uncertainty over and s -> 0."""
    model = VehicleModel.from_config(VCFG, 1.2, 1.2)
    lumped = -TAU_D - (damping(model, NU_C) - damping(PLANT, NU_C))
    no_adapt = SmcConfig(lam=FAST.lam, k=FAST.k, gamma=(0.0,) * 4)
    off = closed_loop(no_adapt, model, NU_C, 20.0, tau_d=TAU_D)
    on = closed_loop(FAST, model, NU_C, 20.0, tau_d=TAU_D)
    np.testing.assert_array_equal(off.tau_est, 0.0)
    np.testing.assert_allclose(off.s[-1], lumped / np.array(FAST.k), rtol=1e-5)
    assert np.abs(off.s[-1]).min() > 1e-2
    assert np.abs(on.s[-1]).max() < 1e-6
    assert np.abs(off.e[-1]).max() < 1e-5  # no steady-state velocity error either way



# ---------------------------------------------------------------------------------------------
# The compiled law (what AdaptiveSmc.control and the simulator's period kernel run)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("feedforward", [True, False])
@pytest.mark.parametrize("saturated", [False, True])
def test_smc_kernel_is_the_law_of_the_docstring(feedforward: bool, saturated: bool) -> None:
    """smc_law on random gains, mismatched models and states against the module docstring's
    formulas evaluated here with numpy; it writes tau and s and advances the state in place
    (holds it while saturated), touching nothing else."""
    rng = np.random.default_rng(3 + 2 * feedforward + saturated)
    for _ in range(100):
        cfg = SmcConfig(lam=tuple(rng.uniform(0.1, 5.0, 4)), k=tuple(rng.uniform(0.0, 500.0, 4)),
                        gamma=tuple(rng.uniform(0.0, 100.0, 4)), feedforward=feedforward)
        model = VehicleModel.from_config(VCFG, rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5))
        sigma1, sigma2, tau_est = rng.normal(0, 0.3, 4), rng.normal(0, 0.1, 4), \
            rng.normal(0, 30.0, 4)
        nu_c, nu_c_dot, nu = rng.normal(0, 1.0, 4), rng.normal(0, 2.0, 4), rng.normal(0, 1.0, 4)
        dt = rng.uniform(1e-3, 0.05)
        lam, k, gamma = (np.array(v) for v in (cfg.lam, cfg.k, cfg.gamma))
        e = nu_c - nu
        s = e + 2 * lam * sigma1 + lam**2 * sigma2
        ff = nu_c_dot if feedforward else 0.0
        tau = (model.m_diag * (ff + 2 * lam * e + lam**2 * sigma1) + damping(model, nu)
               + tau_est + k * s)
        held = (sigma1, sigma2, tau_est)
        advanced = (sigma1 + dt * e, sigma2 + dt * sigma1, tau_est + dt * gamma * s)
        inputs = [a.copy() for a in (nu_c, nu_c_dot, nu)]
        state = [a.copy() for a in (sigma1, sigma2, tau_est)]
        tau_k, s_k = np.full(4, np.nan), np.full(4, np.nan)
        smc_law(AdaptiveSmc(cfg, model).gains, feedforward, *state, *inputs, dt, saturated,
                tau_k, s_k)
        np.testing.assert_allclose(s_k, s, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(tau_k, tau, rtol=1e-12, atol=1e-9)
        for got, want in zip(state, held if saturated else advanced, strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        for got, given in zip(inputs, (nu_c, nu_c_dot, nu), strict=True):
            np.testing.assert_array_equal(got, given)


def test_control_wraps_the_kernel_without_touching_its_state() -> None:
    smc = AdaptiveSmc(FAST, PLANT)
    st = SmcState(np.ones(4), 2 * np.ones(4), 3 * np.ones(4))
    out = smc_control(smc, st, NU_C, 0.0, np.zeros(4), DT)  # a scalar rate is broadcast
    for value, given in zip((st.sigma1, st.sigma2, st.tau_est), (1.0, 2.0, 3.0), strict=True):
        np.testing.assert_array_equal(value, given)
    np.testing.assert_allclose(out.state.sigma1, 1.0 + DT * NU_C, rtol=1e-15)
    assert out.tau.shape == out.s.shape == (4,)
