"""Baselines: the kinematic backstepping law and the force-level PID (paper-notes §4).

Independent facts used: the paper's speed jump at t = 0 on the spiral (u_c = -11.5, v_c = -12),
the heading-step yaw command on the polyline (-k3 pi/4), and that the backstepping law with a
perfect inner loop makes the earth-frame pose error decay as exp(-k t) exactly (J(psi) rotated
by e_psi is J(psi_d), so eta_err_dot = -k eta_err).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles import eta_dot, pid_step

from uuv_dash.baselines import Backstepping, Pid, pid_force, pose_error
from uuv_dash.config import BacksteppingConfig, PidConfig, RunConfig, SpiralReference
from uuv_dash.controllers import OuterResult
from uuv_dash.metrics import metrics, stack
from uuv_dash.reference import Reference, Spiral, Waypoints, make_reference
from uuv_dash.sim import Simulation
from uuv_dash.vehicle import rotation, ssa, wrap_angle


def test_pose_error_wraps_heading_only() -> None:
    eta_d = np.array([1.0, 2.0, 3.0, 20.0])
    eta = np.array([0.5, -1.0, 3.5, 20.0 - 6 * math.pi + 0.1])
    e = pose_error(eta_d, eta)
    np.testing.assert_allclose(e, [0.5, 3.0, -0.5, -0.1], atol=1e-12)
    np.testing.assert_array_equal(eta_d, [1.0, 2.0, 3.0, 20.0])  # inputs untouched


# ---------------------------------------------------------------------------------------------
# Backstepping
# ---------------------------------------------------------------------------------------------


def test_backstepping_first_spiral_command_is_the_papers_jump(spiral_cfg: RunConfig) -> None:
    bs = Backstepping(spiral_cfg.backstepping)
    ref = make_reference(spiral_cfg.reference)
    eta_d, _, nu_d = ref.at(0.0)
    cmd = bs.command(eta_d, nu_d, np.array(spiral_cfg.initial_state.eta))
    # e = (-1, -1, 0, 0): u_c = 0.5 - 12 = -11.5, v_c = -12, w_c = w_d, r_c = r_d
    np.testing.assert_allclose(cmd, [-11.5, -12.0, 0.1, 0.5], rtol=0, atol=1e-15)
    plan = bs.step(0.0, np.array(spiral_cfg.initial_state.eta), np.zeros(4), ref)
    assert isinstance(plan, OuterResult) and plan.status == "ok"
    np.testing.assert_array_equal(plan.nu_cmd, cmd)
    assert plan.predicted_eta is None


def test_backstepping_yaw_command_at_the_polyline_heading_step(polyline_cfg: RunConfig) -> None:
    bs = Backstepping(polyline_cfg.backstepping)
    ref = make_reference(polyline_cfg.reference)
    eta_on_path = np.array([6.0, 3.0, 3.0, math.pi / 4])  # at the corner, old heading
    eta_d, _, nu_d = ref.at(10.0 + 1e-9)  # new heading 0
    cmd = bs.command(eta_d, nu_d, eta_on_path)
    assert cmd[3] == pytest.approx(-12.0 * math.pi / 4, abs=1e-6)  # about -9.4 rad/s
    assert cmd[3] == pytest.approx(-9.42, abs=0.01)


def test_backstepping_on_the_reference_commands_the_feed_forward() -> None:
    bs = Backstepping(BacksteppingConfig())
    rng = np.random.default_rng(5)
    for _ in range(20):
        eta = rng.uniform(-5, 5, 4)
        nu_d = rng.uniform(-1, 1, 4)
        # on the reference up to a whole number of turns in the heading
        eta_d = eta + np.array([0.0, 0.0, 0.0, 2 * math.pi * rng.integers(-3, 4)])
        np.testing.assert_allclose(bs.command(eta_d, nu_d, eta), nu_d, atol=1e-12)


def test_backstepping_gains_act_on_the_body_frame_error() -> None:
    bs = Backstepping(BacksteppingConfig(k=(2.0, 3.0, 5.0)))
    psi = 0.7
    eta = np.array([0.0, 0.0, 0.0, psi])
    eta_d = np.array([1.0, 0.5, -0.2, psi + 0.1])
    cmd = bs.command(eta_d, np.zeros(4), eta)
    e_body = rotation(psi).T @ (eta_d - eta)
    np.testing.assert_allclose(cmd, [2 * e_body[0], 2 * e_body[1], 3 * -0.2, 5 * 0.1],
                               atol=1e-14)


@pytest.mark.parametrize("ref", [
    Spiral(SpiralReference()),
    # fixed heading on a straight line: the reference has a sway velocity v_d != 0
    Waypoints(np.array([(0.0, 0.0, 0.0), (20.0, 10.0, 2.0)]), np.array([0.8]), "fixed", 0.3),
], ids=["spiral", "fixed-heading-line"])
def test_backstepping_with_a_perfect_inner_loop_decays_exponentially(ref: Reference) -> None:
    k = (1.0, 2.0, 0.5)
    bs = Backstepping(BacksteppingConfig(k=k))
    eta0 = np.array([1.0, 0.0, 0.3, 0.4])

    def rate(t: float, eta: np.ndarray) -> np.ndarray:
        eta_d, _, nu_d = ref.at(t)
        return eta_dot(eta, bs.command(eta_d, nu_d, eta))  # nu = nu_c exactly

    dt, eta, t = 0.005, eta0.copy(), 0.0
    for _ in range(400):  # 2 s of RK4 on the kinematics
        k1 = rate(t, eta)
        k2 = rate(t + dt / 2, eta + dt / 2 * k1)
        k3 = rate(t + dt / 2, eta + dt / 2 * k2)
        k4 = rate(t + dt, eta + dt * k3)
        eta = eta + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    err0 = pose_error(ref.at(0.0)[0], eta0)
    err = pose_error(ref.at(t)[0], eta)
    gains = np.array([k[0], k[0], k[1], k[2]])
    np.testing.assert_allclose(err, err0 * np.exp(-gains * t), rtol=1e-6, atol=1e-9)


# ---------------------------------------------------------------------------------------------
# PID
# ---------------------------------------------------------------------------------------------


def test_pid_force_and_integral() -> None:
    cfg = PidConfig(kp=(100.0, 50.0, 20.0, 10.0), ki=(5.0, 4.0, 3.0, 2.0), kd=(1.0, 2.0, 3.0, 4.0))
    pid = Pid(cfg)
    psi = 0.3
    eta = np.array([0.0, 0.0, 1.0, psi])
    nu = np.array([0.2, -0.1, 0.0, 0.05])
    eta_d, eta_d_dot = np.array([1.0, 0.5, 1.5, psi + 0.2]), np.array([0.3, 0.1, 0.0, 0.0])
    e = eta_d - eta
    j = rotation(psi)
    kp, kd = np.array(cfg.kp), np.array(cfg.kd)
    tau1 = pid_step(pid, eta_d, eta_d_dot, eta, nu, 0.01)
    np.testing.assert_allclose(tau1, j.T @ (kp * e + kd * (eta_d_dot - j @ nu)), rtol=1e-13)
    np.testing.assert_allclose(pid.integral, 0.01 * e, rtol=1e-14)
    tau2 = pid_step(pid, eta_d, eta_d_dot, eta, nu, 0.01)  # now the integral contributes
    np.testing.assert_allclose(tau2 - tau1, j.T @ (np.array(cfg.ki) * 0.01 * e), rtol=1e-10)
    pid.reset()
    np.testing.assert_array_equal(pid.integral, 0.0)


def test_pid_wraps_the_heading_error() -> None:
    pid = Pid(PidConfig(kp=(0.0, 0.0, 0.0, 10.0), ki=(0.0,) * 4, kd=(0.0,) * 4))
    tau = pid_step(pid, np.array([0, 0, 0, 3.0]), np.zeros(4), np.array([0, 0, 0, -3.0]),
                    np.zeros(4), 0.01)
    assert tau[3] == pytest.approx(10.0 * (6.0 - 2 * math.pi), rel=1e-12)  # -2.83, not +60


# ---------------------------------------------------------------------------------------------
# Closed loop on the paper's spiral (saturation on, the preset as shipped)
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def backstepping_run(spiral_cfg: RunConfig) -> tuple[Simulation, list]:
    sim = Simulation(spiral_cfg, "backstepping")
    return sim, sim.run()


@pytest.fixture(scope="module")
def pid_run(spiral_cfg: RunConfig) -> tuple[Simulation, list]:
    sim = Simulation(spiral_cfg, "pid")
    return sim, sim.run()


def test_backstepping_converges_on_the_spiral(backstepping_run: tuple[Simulation, list]) -> None:
    sim, records = backstepping_run
    assert records[-1].t == pytest.approx(30.0, abs=1e-9)
    assert sim.position_error() < 0.05
    assert records[-1].status == "ok"


def test_backstepping_speed_jump_on_the_spiral(backstepping_run: tuple[Simulation, list],
                                               spiral_cfg: RunConfig) -> None:
    _, records = backstepping_run
    np.testing.assert_allclose(records[0].nu_cmd, [-11.5, -12.0, 0.1, 0.5], atol=1e-15)
    np.testing.assert_allclose(records[0].dnu_cmd, [-11.5, -12.0, 0.1, 0.5], atol=1e-15)
    nu_cmd = stack(records, "nu_cmd")
    u_limit = spiral_cfg.limits.nu_max[0]
    assert u_limit == 3.0
    assert np.abs(nu_cmd[:, 0]).max() > 3 * u_limit  # "well above the vehicle's maximum"
    m = metrics(records, spiral_cfg, "backstepping")
    assert m["max_abs_nu_cmd"][0] == pytest.approx(11.5, abs=1e-12)
    assert m["cmd_limit_violations"] > 0


def test_pid_still_has_error_at_30s(pid_run: tuple[Simulation, list],
                                    backstepping_run: tuple[Simulation, list]) -> None:
    sim, records = pid_run
    assert records[-1].t == pytest.approx(30.0, abs=1e-9)
    assert sim.position_error() > 0.1
    np.testing.assert_array_equal(stack(records, "nu_cmd"), np.nan)  # no velocity command
    # and far worse than backstepping after the transient
    err_pid = np.array([np.linalg.norm(r.eta[:3] - r.eta_d[:3]) for r in records[100:]])
    err_bs = np.array([np.linalg.norm(r.eta[:3] - r.eta_d[:3]) for r in backstepping_run[1][100:]])
    assert err_pid.mean() > 10 * err_bs.mean()


def test_pid_kernel_is_the_documented_law() -> None:
    """pid_force on random gains and states against tau = J^T (kp e + ki int e + kd (eta_d_dot
    - J nu)) in numpy, e with the wrapped heading error; the integral advances in place."""
    rng = np.random.default_rng(17)
    for _ in range(300):
        gains = rng.uniform(0.0, 200.0, (3, 4))
        integral = rng.normal(0.0, 0.5, 4)
        eta_d, eta_d_dot = rng.uniform(-20, 20, 4), rng.normal(0, 1, 4)
        eta, nu, dt = rng.uniform(-20, 20, 4), rng.normal(0, 1, 4), rng.uniform(1e-3, 0.05)
        e = pose_error(eta_d, eta)
        j = rotation(eta[3])
        want = j.T @ (gains[0] * e + gains[1] * integral + gains[2] * (eta_d_dot - j @ nu))
        state, tau = integral.copy(), np.full(4, np.nan)
        pid_force(gains, state, eta_d, eta_d_dot, eta, nu, dt, tau)
        np.testing.assert_allclose(tau, want, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(state, integral + dt * e, rtol=1e-14, atol=1e-15)


def test_compiled_angle_wrap_is_ssa_exactly() -> None:
    x = np.concatenate([np.random.default_rng(2).uniform(-1e4, 1e4, 5000),
                        np.arange(-20, 21) * math.pi, np.arange(-20, 21) * math.pi / 2,
                        [np.nextafter(-math.pi, -4.0), math.pi, -math.pi, 0.0, 1e300]])
    np.testing.assert_array_equal([wrap_angle(v) for v in x], ssa(x))
