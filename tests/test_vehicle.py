"""Vehicle: kinematics J(psi), angle wrapping, the RK4 integrator's order, and the dynamics.

Reference values come from closed-form solutions (exponential decay, a constant-rate circle,
the quadratic steady-state equation), never from the code's own output.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles import current_body, damping, eta_dot, nu_dot, plant_step
from scipy.integrate import solve_ivp

from uuv_dash.config import VehicleConfig
from uuv_dash.vehicle import VehicleModel, rotation, ssa

PSIS = np.concatenate([np.linspace(-4 * np.pi, 4 * np.pi, 101), [0.0, np.pi / 2, -np.pi, 1e-9]])
RNG = np.random.default_rng(20240601)


def simulate(model: VehicleModel, dt: float, t_end: float, eta: np.ndarray, nu: np.ndarray,
             tau: np.ndarray, **kw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    for _ in range(round(t_end / dt)):
        eta, nu = plant_step(model, eta, nu, tau, dt, **kw)
    return eta, nu


# ---------------------------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("psi", PSIS)
def test_rotation_is_orthonormal(psi: float) -> None:
    j = rotation(psi)
    assert j.shape == (4, 4)
    h = j[:2, :2]
    np.testing.assert_allclose(h.T @ h, np.eye(2), atol=1e-15)
    assert np.linalg.det(h) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(j.T @ j, np.eye(4), atol=1e-15)
    # z and yaw rows/columns are the identity, and the block is decoupled from them
    np.testing.assert_array_equal(j[2:, 2:], np.eye(2))
    np.testing.assert_array_equal(j[:2, 2:], 0.0)
    np.testing.assert_array_equal(j[2:, :2], 0.0)


def test_rotation_maps_surge_onto_the_heading() -> None:
    for psi in PSIS:
        np.testing.assert_allclose(rotation(psi) @ [1, 0, 0, 0], [np.cos(psi), np.sin(psi), 0, 0],
                                   atol=1e-15)
    # psi = 90 deg: surge points along +y (east), sway (starboard) along -x
    np.testing.assert_allclose(rotation(np.pi / 2) @ [0, 1, 0, 0], [-1, 0, 0, 0], atol=1e-15)


def test_eta_dot_is_j_times_nu() -> None:
    for _ in range(50):
        eta = RNG.uniform(-10, 10, 4)
        nu = RNG.uniform(-2, 2, 4)
        np.testing.assert_allclose(eta_dot(eta, nu), rotation(eta[3]) @ nu, rtol=0, atol=1e-14)


def test_current_body_is_j_transpose_of_the_current() -> None:
    for psi in PSIS[::7]:
        vc = RNG.uniform(-1, 1, 3)
        expected = rotation(psi).T @ np.append(vc, 0.0)
        np.testing.assert_allclose(current_body(psi, vc), expected, atol=1e-15)
        assert current_body(psi, vc)[3] == 0.0


def test_ssa_range_and_idempotence() -> None:
    x = np.concatenate([RNG.uniform(-1e3, 1e3, 20_000), np.arange(-20, 21) * np.pi,
                        np.arange(-20, 21) * np.pi / 2])
    w = ssa(x)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_array_equal(ssa(w), w)  # idempotent, exactly
    # same angle: cos and sin are unchanged
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-12)


def test_ssa_boundaries_and_known_values() -> None:
    assert ssa(np.pi) == -np.pi  # the interval is half-open: +pi maps to -pi
    assert ssa(-np.pi) == -np.pi
    assert ssa(0.0) == 0.0
    assert ssa(3 * np.pi / 2) == pytest.approx(-np.pi / 2, abs=1e-15)
    assert ssa(-3 * np.pi / 2) == pytest.approx(np.pi / 2, abs=1e-15)
    assert ssa(7.0) == pytest.approx(7.0 - 2 * np.pi, abs=1e-15)
    assert float(ssa(np.float64(0.25))) == 0.25  # works on scalars, in-range values untouched


@pytest.mark.parametrize("k", [-50, -3, -1, 1, 2, 7, 1000])
def test_ssa_is_2pi_periodic(k: int) -> None:
    x = RNG.uniform(-np.pi + 1e-6, np.pi - 1e-6, 2000)  # keep away from the +-pi seam
    # adding 2 pi k rounds x by up to an ulp of |2 pi k|; that is the whole tolerance
    tol = 4 * np.spacing(2 * np.pi * abs(k) + np.pi)
    np.testing.assert_allclose(ssa(x + 2 * np.pi * k), ssa(x), rtol=0, atol=tol)


def test_ssa_just_below_minus_pi_stays_in_range() -> None:
    x = np.nextafter(-np.pi, -4.0)
    assert -np.pi <= ssa(x) < np.pi


# ---------------------------------------------------------------------------------------------
# RK4: fourth order on the coupled model
# ---------------------------------------------------------------------------------------------


def _ratios(errors: list[float]) -> list[float]:
    return [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]


def test_rk4_order_on_linear_damping_decay() -> None:
    """u(t) = u0 exp(-X_u t / m_u), x(t) = u0 m_u / X_u (1 - exp(-X_u t / m_u)), no quadratic."""
    vcfg = VehicleConfig(quadratic_damping=(0.0, 0.0, 0.0, 0.0))
    model = VehicleModel.from_config(vcfg)
    m_u, x_u = vcfg.mass - vcfg.added_mass[0], vcfg.linear_damping[0]
    assert m_u == 90.0
    u0, t_end = 1.2, 8.0
    decay = math.exp(-x_u * t_end / m_u)
    errors = []
    for dt in (0.8, 0.4, 0.2, 0.1):
        eta, nu = simulate(model, dt, t_end, np.zeros(4), np.array([u0, 0, 0, 0]), np.zeros(4))
        err_u = abs(nu[0] - u0 * decay)
        err_x = abs(eta[0] - u0 * m_u / x_u * (1.0 - decay))
        errors.append(max(err_u, err_x))
        assert eta[1] == 0.0 and nu[1:].tolist() == [0.0, 0.0, 0.0]
    for ratio in _ratios(errors):
        assert 12.0 < ratio < 20.0, errors


def test_rk4_order_on_a_constant_rate_circle() -> None:
    """No damping, no force: nu stays (u, 0, 0, r); x = u/r sin(r t), y = u/r (1 - cos(r t))."""
    zero = (0.0, 0.0, 0.0, 0.0)
    model = VehicleModel.from_config(VehicleConfig(linear_damping=zero, quadratic_damping=zero))
    u, r, t_end = 1.0, 0.5, 10.0
    exact = np.array([u / r * np.sin(r * t_end), u / r * (1 - np.cos(r * t_end)), 0.0, r * t_end])
    errors = []
    for dt in (0.4, 0.2, 0.1, 0.05):
        eta, nu = simulate(model, dt, t_end, np.zeros(4), np.array([u, 0, 0, r]), np.zeros(4))
        np.testing.assert_array_equal(nu, [u, 0, 0, r])
        assert eta[3] == pytest.approx(r * t_end, abs=1e-12)  # psi is integrated exactly
        errors.append(float(np.abs(eta - exact).max()))
    for ratio in _ratios(errors):
        assert 12.0 < ratio < 20.0, errors


def test_rk4_order_on_the_coupled_nonlinear_model() -> None:
    """All four DOF with quadratic damping, turning, against an RK4 run 32x finer.

    Steps are small against the fastest time constant (yaw, M/D ~ 0.25 s), so the error is in
    its asymptotic h^4 regime."""
    model = VehicleModel.from_config(VehicleConfig())
    tau = np.array([80.0, 30.0, -20.0, 5.0])
    nu0 = np.array([0.2, 0.1, -0.05, 0.3])  # no velocity component changes sign on the way
    t_end = 6.0
    ref_eta, ref_nu = simulate(model, 0.025 / 32, t_end, np.zeros(4), nu0, tau)
    assert np.all(np.sign(ref_nu) == np.sign(nu0))
    assert ref_eta[3] > 1.0  # it really turned: the kinematics are coupled through psi
    errors = []
    for dt in (0.1, 0.05, 0.025):
        eta, nu = simulate(model, dt, t_end, np.zeros(4), nu0, tau)
        errors.append(float(np.abs(np.concatenate([eta - ref_eta, nu - ref_nu])).max()))
    for ratio in _ratios(errors):
        assert 12.0 < ratio < 20.0, errors


def test_step_does_not_mutate_its_inputs() -> None:
    model = VehicleModel.from_config(VehicleConfig())
    eta, nu, tau = np.array([1.0, 2, 3, 0.5]), np.array([0.1, 0.2, 0.3, 0.4]), np.ones(4)
    copies = eta.copy(), nu.copy(), tau.copy()
    plant_step(model, eta, nu, tau, 0.1, current=np.array([0.1, 0, 0]), tau_d=np.ones(4))
    for a, b in zip((eta, nu, tau), copies, strict=True):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------------
# Dynamics
# ---------------------------------------------------------------------------------------------


def test_model_from_config_and_mismatch_scales() -> None:
    vcfg = VehicleConfig()
    model = VehicleModel.from_config(vcfg)
    # M = rigid body - added mass (added-mass derivatives are negative): paper-notes §1
    np.testing.assert_array_equal(model.m_diag, [90.0, 110.0, 130.0, 9.0])
    np.testing.assert_array_equal(model.d_lin, [20.0, 30.0, 40.0, 10.0])
    np.testing.assert_array_equal(model.d_quad, [150.0, 250.0, 350.0, 40.0])
    hat = VehicleModel.from_config(vcfg, 1.2, 0.5)
    np.testing.assert_allclose(hat.m_diag, 1.2 * model.m_diag, rtol=1e-15)
    np.testing.assert_allclose(hat.d_lin, 0.5 * model.d_lin, rtol=1e-15)
    np.testing.assert_allclose(hat.d_quad, 0.5 * model.d_quad, rtol=1e-15)


def test_damping_is_odd_and_quadratic() -> None:
    model = VehicleModel.from_config(VehicleConfig())
    nu = np.array([0.5, -0.4, 0.3, -2.0])
    expected = np.array([20 * 0.5 + 150 * 0.25, -(30 * 0.4 + 250 * 0.16), 40 * 0.3 + 350 * 0.09,
                         -(10 * 2.0 + 40 * 4.0)])
    np.testing.assert_allclose(damping(model, nu), expected, rtol=1e-14)
    np.testing.assert_allclose(damping(model, -nu), -expected, rtol=1e-14)


def _steady_root(lin: float, quad: float, tau: float) -> float:
    """Root of lin u + quad u|u| = tau (same sign as tau)."""
    a = abs(tau)
    return math.copysign((-lin + math.sqrt(lin * lin + 4 * quad * a)) / (2 * quad), tau)


@pytest.mark.parametrize("tau_x", [100.0, -60.0, 360.62])
def test_steady_surge_speed_solves_the_damping_equation(tau_x: float) -> None:
    model = VehicleModel.from_config(VehicleConfig())
    eta, nu = simulate(model, 0.05, 60.0, np.zeros(4), np.zeros(4), np.array([tau_x, 0, 0, 0]))
    u_ss = _steady_root(20.0, 150.0, tau_x)
    assert nu[0] == pytest.approx(u_ss, rel=1e-9)
    assert 20.0 * nu[0] + 150.0 * nu[0] * abs(nu[0]) == pytest.approx(tau_x, rel=1e-8)
    np.testing.assert_array_equal(nu[1:], 0.0)
    assert eta[1] == 0.0  # straight line, heading 0


def test_full_thrust_speeds_match_the_sizing_of_the_parameter_set() -> None:
    """paper-notes §1: the set is sized for ~1.5 m/s surge, 0.55 m/s heave, ~2 rad/s yaw at full
    thrust (4 c f_max surge, f_max heave, 4 a f_max yaw with the 45 deg layout)."""
    c = math.cos(math.radians(45))
    arm = 0.35 * c + 0.22 * c
    u = _steady_root(20.0, 150.0, 4 * c * 127.5)
    w = _steady_root(40.0, 350.0, 127.5)
    r = _steady_root(10.0, 40.0, 4 * arm * 127.5)
    assert u == pytest.approx(1.5, abs=0.03)
    assert w == pytest.approx(0.55, abs=0.01)
    assert r == pytest.approx(2.0, abs=0.2)
    model = VehicleModel.from_config(VehicleConfig())
    _, nu = simulate(model, 0.05, 60.0, np.zeros(4), np.zeros(4),
                     np.array([4 * c * 127.5, 0.0, 127.5, 4 * arm * 127.5]))
    np.testing.assert_allclose(nu, [u, 0.0, w, r], rtol=1e-8, atol=1e-12)


def test_zero_state_is_an_equilibrium() -> None:
    model = VehicleModel.from_config(VehicleConfig())
    eta, nu = simulate(model, 0.1, 5.0, np.array([1.0, 2.0, 3.0, 0.4]), np.zeros(4), np.zeros(4))
    np.testing.assert_array_equal(eta, [1.0, 2.0, 3.0, 0.4])
    np.testing.assert_array_equal(nu, 0.0)


def test_vehicle_at_rest_drifts_with_the_current() -> None:
    model = VehicleModel.from_config(VehicleConfig())
    vc = np.array([0.3, -0.2, 0.05])
    psi0 = 0.7
    eta0 = np.array([0.0, 0.0, 0.0, psi0])
    eta, nu = simulate(model, 0.05, 120.0, eta0, np.zeros(4), np.zeros(4), current=vc)
    # relative velocity -> 0: the body moves with the water, yaw is untouched
    assert eta[3] == psi0 and nu[3] == 0.0
    np.testing.assert_allclose(rotation(psi0) @ nu, np.append(vc, 0.0), atol=1e-9)
    np.testing.assert_allclose(nu, current_body(psi0, vc), atol=1e-9)
    # it drifted along the current (started at rest, so it lags the water by a bit)
    drift = eta[:3]
    assert np.dot(drift, vc) / (np.linalg.norm(drift) * np.linalg.norm(vc)) > 0.999
    assert np.linalg.norm(drift) < 120.0 * np.linalg.norm(vc)
    assert np.linalg.norm(drift - 120.0 * vc) < 1.5  # a lag of a few time constants M/D


def test_current_acts_through_the_damping_only() -> None:
    model = VehicleModel.from_config(VehicleConfig())
    vc = np.array([0.4, 0.0, 0.0])
    eta = np.zeros(4)
    # moving with the water: no force at all
    np.testing.assert_allclose(nu_dot(model, eta, np.array([0.4, 0, 0, 0]), np.zeros(4), vc),
                               0.0, atol=1e-15)
    # at rest in the current: drag of the relative velocity -0.4, divided by M
    acc = nu_dot(model, eta, np.zeros(4), np.zeros(4), vc)
    assert acc[0] == pytest.approx((20 * 0.4 + 150 * 0.16) / 90.0, rel=1e-14)


def test_force_disturbance_adds_to_tau() -> None:
    model = VehicleModel.from_config(VehicleConfig())
    eta, nu = np.zeros(4), np.array([0.3, -0.1, 0.2, 0.5])
    tau, tau_d = np.array([10.0, 20.0, -5.0, 1.0]), np.array([-3.0, 4.0, 5.0, -0.5])
    np.testing.assert_allclose(nu_dot(model, eta, nu, tau, tau_d=tau_d),
                               nu_dot(model, eta, nu, tau + tau_d), rtol=1e-15)
    np.testing.assert_allclose(nu_dot(model, eta, nu, tau),
                               (tau - damping(model, nu)) / model.m_diag, rtol=1e-15)


# ---------------------------------------------------------------------------------------------
# The compiled RK4 kernel (what oracles.plant_step and the simulator's period kernel run)
# ---------------------------------------------------------------------------------------------


def _derivative(model: VehicleModel, x: np.ndarray, tau: np.ndarray, current: np.ndarray,
                tau_d: np.ndarray) -> np.ndarray:
    """d/dt [eta; nu] of eqs. 3-4 written here with numpy: J(psi) nu and
    M^-1 (tau + tau_d - D(nu_r) nu_r), nu_r = nu - J(psi)^T [V_c; 0]."""
    eta, nu = x[:4], x[4:]
    j = rotation(eta[3])
    nu_r = nu - j.T @ np.append(current, 0.0)
    damping = (model.d_lin + model.d_quad * np.abs(nu_r)) * nu_r
    return np.concatenate([j @ nu, (tau + tau_d - damping) / model.m_diag])


def _numpy_rk4(model: VehicleModel, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray,
               dt: float, current: np.ndarray, tau_d: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """The classical RK4 step on the stacked state, as in any textbook."""
    def f(x: np.ndarray) -> np.ndarray:
        return _derivative(model, x, tau, current, tau_d)

    x = np.concatenate([eta, nu])
    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:4], x[4:]


@pytest.mark.parametrize("with_current", [True, False])
def test_rk4_kernel_is_the_classical_rk4_of_eqs_3_and_4(with_current: bool) -> None:
    rng = np.random.default_rng(11)
    model = VehicleModel.from_config(VehicleConfig(), 1.3, 0.7)  # not the default numbers
    zero3, zero4 = np.zeros(3), np.zeros(4)
    for _ in range(200):
        eta, nu = rng.uniform(-5, 5, 4), rng.uniform(-1.5, 1.5, 4)
        tau, dt = rng.uniform(-300, 300, 4), rng.uniform(1e-3, 0.1)
        current = rng.uniform(-0.5, 0.5, 3) if with_current else None
        tau_d = rng.uniform(-20, 20, 4) if with_current else None
        got = plant_step(model, eta, nu, tau, dt, current=current, tau_d=tau_d)
        want = _numpy_rk4(model, eta, nu, tau, dt, zero3 if current is None else current,
                          zero4 if tau_d is None else tau_d)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


def test_rk4_kernel_follows_solve_ivp_over_a_short_horizon() -> None:
    """2 s of 0.01 s steps against an adaptive high-order solution of the same ODE: RK4's global
    error here is below 1e-9, far below any modelling error (the horizon turns the vehicle by
    ~0.5 rad and passes through the current's drag)."""
    model = VehicleModel.from_config(VehicleConfig())
    eta0, nu0 = np.array([1.0, -2.0, 0.5, 0.3]), np.array([0.4, -0.2, 0.1, 0.2])
    tau, current, tau_d = np.array([60.0, -40.0, 30.0, 6.0]), np.array([0.3, -0.2, 0.05]), \
        np.array([-5.0, 8.0, 2.0, -1.0])
    eta, nu = simulate(model, 0.01, 2.0, eta0, nu0, tau, current=current, tau_d=tau_d)
    sol = solve_ivp(lambda _t, x: _derivative(model, x, tau, current, tau_d), (0.0, 2.0),
                    np.concatenate([eta0, nu0]), method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success and abs(sol.y[3, -1] - eta0[3]) > 0.4
    np.testing.assert_allclose(np.concatenate([eta, nu]), sol.y[:, -1], rtol=0, atol=1e-8)


def test_rk4_kernel_propagates_non_finite_values_without_raising() -> None:
    """A blown-up state must reach the simulator's "diverged" check: compiled, cos(inf) is NaN
    (Python's math.cos would raise) and NaN flows on, nothing raises."""
    model = VehicleModel.from_config(VehicleConfig())
    nu, tau = np.array([0.1, 0.2, 0.0, 0.1]), np.ones(4)
    eta, nu_next = plant_step(model, np.array([0.0, 0.0, 0.0, np.inf]), nu, tau, 0.01,
                              current=np.array([0.1, 0.0, 0.0]))
    assert np.isnan(eta[:2]).all() and not np.isfinite(eta[3])
    assert np.isnan(nu_next[:2]).all()  # through the relative velocity J(psi)^T V_c
    eta, nu_next = plant_step(model, np.zeros(4), np.array([np.nan, 0.0, 0.0, 0.0]), tau, 0.01)
    assert np.isnan(eta[:2]).all() and np.isnan(nu_next[0])
    _, nu_next = plant_step(model, np.zeros(4), np.zeros(4), np.array([np.inf, 0, 0, 0]), 0.01)
    assert not np.isfinite(nu_next[0]) and np.isfinite(nu_next[1:]).all()
