"""Thrust allocation: B and its pseudo-inverse, the sign pattern of the FALCON layout, saturation.

Layout (paper-notes §1): T1 front-port (+lx, -ly) at +alpha, T2 front-starboard (+lx, +ly) at
-alpha, T3 rear-starboard (-lx, +ly) at +alpha, T4 rear-port (-lx, -ly) at -alpha, T5 vertical.
The expected B is rebuilt here from positions and directions (moment N = x F_y - y F_x), not
copied from the formula in the code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from oracles import allocate, max_tau

from uuv_dash.allocation import Thrusters, allocate_thrust, thrust_matrix
from uuv_dash.config import ThrusterConfig

RNG = np.random.default_rng(7)


def b_from_geometry(alpha_deg: float, lx: float, ly: float) -> np.ndarray:
    a = math.radians(alpha_deg)
    pos = [(lx, -ly), (lx, ly), (-lx, ly), (-lx, -ly)]
    dirs = [(math.cos(a), math.sin(a)), (math.cos(a), -math.sin(a)),
            (math.cos(a), math.sin(a)), (math.cos(a), -math.sin(a))]
    b = np.zeros((4, 5))
    for i, ((x, y), (fx, fy)) in enumerate(zip(pos, dirs, strict=True)):
        b[:, i] = [fx, fy, 0.0, x * fy - y * fx]
    b[2, 4] = 1.0
    return b


@pytest.mark.parametrize(("alpha", "lx", "ly"), [(45.0, 0.35, 0.22), (31.0, 0.35, 0.22),
                                                 (60.0, 1.0, 0.1), (5.0, 0.01, 10.0)])
def test_thrust_matrix_matches_the_geometry(alpha: float, lx: float, ly: float) -> None:
    cfg = ThrusterConfig(alpha_deg=alpha, lx=lx, ly=ly)
    np.testing.assert_allclose(thrust_matrix(cfg), b_from_geometry(alpha, lx, ly), atol=1e-15)


@pytest.mark.parametrize("alpha", [5.0, 31.0, 45.0, 85.0])
def test_b_times_pinv_is_identity(alpha: float) -> None:
    th = Thrusters(ThrusterConfig(alpha_deg=alpha))
    assert th.B.shape == (4, 5) and th.B_pinv.shape == (5, 4)
    np.testing.assert_allclose(th.B @ th.B_pinv, np.eye(4), atol=1e-12)


def test_feasible_tau_is_reproduced_exactly() -> None:
    th = Thrusters(ThrusterConfig())
    for _ in range(200):
        tau = RNG.uniform(-1.0, 1.0, 4) * [100.0, 100.0, 50.0, 30.0]
        alloc = allocate(th, tau)
        assert np.all(np.abs(alloc.f_demand) <= th.f_max)  # feasible: nothing saturates
        np.testing.assert_allclose(th.B @ alloc.f_demand, tau, rtol=0, atol=1e-11)
        np.testing.assert_allclose(alloc.tau_applied, tau, rtol=0, atol=1e-11)
        np.testing.assert_array_equal(alloc.f_applied, alloc.f_demand)
        np.testing.assert_array_equal(alloc.norm_demand, alloc.f_demand / 127.5)


def test_pinv_gives_the_minimum_norm_thrust() -> None:
    th = Thrusters(ThrusterConfig())
    tau = np.array([50.0, -20.0, 10.0, 5.0])
    f = allocate(th, tau).f_demand
    # any other solution differs by a null-space vector of B; pinv's is orthogonal to it
    null = np.linalg.svd(th.B)[2][-1]
    np.testing.assert_allclose(th.B @ null, 0.0, atol=1e-12)
    assert abs(f @ null) < 1e-12
    assert np.linalg.norm(f) < np.linalg.norm(f + 0.1 * null)


def test_sign_pattern_of_pure_forces() -> None:
    th = Thrusters(ThrusterConfig())

    def sign(tau: list[float]) -> list[int]:
        return np.sign(np.round(allocate(th, np.array(tau)).f_demand, 12)).astype(int).tolist()

    # pure positive yaw moment (bow to starboard): T1, T4 push, T2, T3 pull (paper-notes §1)
    assert sign([0, 0, 0, 10]) == [1, -1, -1, 1, 0]
    assert sign([10, 0, 0, 0]) == [1, 1, 1, 1, 0]  # surge: all four forward
    assert sign([0, 10, 0, 0]) == [1, -1, 1, -1, 0]  # sway to starboard: T1/T3 diagonal pair
    assert sign([0, 0, 10, 0]) == [0, 0, 0, 0, 1]  # heave: only the vertical thruster
    f = allocate(th, np.array([0.0, 0.0, 0.0, 10.0])).f_demand
    np.testing.assert_allclose(np.abs(f[:4]), abs(f[0]), rtol=1e-12)  # symmetric magnitudes


def test_max_tau_values() -> None:
    th = Thrusters(ThrusterConfig())
    c = math.cos(math.radians(45.0))
    arm = 0.35 * c + 0.22 * c  # lx sin(a) + ly cos(a)
    # each horizontal thruster carries a quarter of a pure force; heave is T5 alone
    expected = [4 * c * 127.5, 4 * c * 127.5, 127.5, 4 * arm * 127.5]
    np.testing.assert_allclose(max_tau(th), expected, rtol=1e-12)
    assert max_tau(th)[0] == pytest.approx(360.62, abs=0.01)
    assert max_tau(th)[3] == pytest.approx(205.56, abs=0.01)
    # exactly at max_tau one thruster sits at f_max; a little more saturates it
    for i, tmax in enumerate(max_tau(th)):
        tau = np.zeros(4)
        tau[i] = tmax
        assert np.abs(allocate(th, tau).norm_demand).max() == pytest.approx(1.0, rel=1e-12)
        tau[i] = 1.01 * tmax
        assert np.abs(allocate(th, tau).norm_demand).max() > 1.0


def test_saturation_on_clips_applied_but_logs_the_demand() -> None:
    th = Thrusters(ThrusterConfig(saturate=True))
    tau = np.array([900.0, -300.0, -400.0, 50.0])
    alloc = allocate(th, tau)
    np.testing.assert_allclose(th.B @ alloc.f_demand, tau, atol=1e-10)  # demand is unclipped
    assert np.abs(alloc.f_demand).max() > 127.5
    np.testing.assert_array_equal(alloc.f_applied, np.clip(alloc.f_demand, -127.5, 127.5))
    assert np.abs(alloc.f_applied).max() == 127.5
    assert alloc.f_applied[4] == -127.5
    np.testing.assert_allclose(alloc.tau_applied, th.B @ alloc.f_applied, atol=1e-12)
    np.testing.assert_array_equal(alloc.norm_demand, alloc.f_demand / 127.5)
    assert np.abs(alloc.norm_demand).max() > 1.0  # the logged value shows the saturation


def test_clipping_keeps_unsaturated_thrusters() -> None:
    th = Thrusters(ThrusterConfig(saturate=True))
    alloc = allocate(th, np.array([10.0, 0.0, 500.0, 0.0]))  # only T5 over the limit
    np.testing.assert_array_equal(alloc.f_applied[:4], alloc.f_demand[:4])
    assert alloc.f_applied[4] == 127.5
    np.testing.assert_allclose(alloc.tau_applied, [10.0, 0.0, 127.5, 0.0], atol=1e-12)


def test_saturation_off_passes_the_demand_through() -> None:
    th = Thrusters(ThrusterConfig(saturate=False))
    tau = np.array([900.0, -300.0, -400.0, 50.0])
    alloc = allocate(th, tau)
    np.testing.assert_array_equal(alloc.f_applied, alloc.f_demand)
    np.testing.assert_allclose(alloc.tau_applied, tau, atol=1e-12)
    np.testing.assert_allclose(th.B @ alloc.f_applied, tau, atol=1e-10)


def test_normalisation_uses_f_max() -> None:
    th = Thrusters(ThrusterConfig(f_max=50.0))
    alloc = allocate(th, np.array([0.0, 0.0, 25.0, 0.0]))
    np.testing.assert_allclose(alloc.norm_demand, [0, 0, 0, 0, 0.5], atol=1e-15)
    np.testing.assert_allclose(max_tau(th)[2], 50.0, rtol=1e-12)



# ---------------------------------------------------------------------------------------------
# The compiled allocation (what Thrusters.allocate and the simulator's period kernel run)
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("saturate", [True, False])
def test_allocation_kernel_is_pinv_and_clip(saturate: bool) -> None:
    """allocate_thrust against numpy's B^+ tau, np.clip and B f on random forces, most of them
    past the limits; with saturation off the applied force is the demanded one."""
    cfg = ThrusterConfig(alpha_deg=37.0, lx=0.4, ly=0.3, f_max=90.0, saturate=saturate)
    th = Thrusters(cfg)
    pinv = np.linalg.pinv(thrust_matrix(cfg))
    for _ in range(300):
        tau = RNG.uniform(-1.0, 1.0, 4) * [500.0, 500.0, 200.0, 150.0]
        f, f_applied, tau_applied, norm = (np.full(n, np.nan) for n in (5, 5, 4, 5))
        given = tau.copy()
        allocate_thrust(tau, th.B, th.B_pinv, cfg.f_max, saturate, f, f_applied, tau_applied,
                        norm)
        np.testing.assert_array_equal(tau, given)
        np.testing.assert_allclose(f, pinv @ tau, rtol=1e-12, atol=1e-11)
        np.testing.assert_array_equal(norm, f / cfg.f_max)
        if saturate:
            np.testing.assert_array_equal(f_applied, np.clip(f, -cfg.f_max, cfg.f_max))
            np.testing.assert_allclose(tau_applied, thrust_matrix(cfg) @ f_applied, rtol=1e-12,
                                       atol=1e-11)
        else:
            np.testing.assert_array_equal(f_applied, f)
            np.testing.assert_array_equal(tau_applied, tau)
        alloc = allocate(th, tau)  # the array API gives the same numbers
        for got, want in zip((alloc.f_demand, alloc.f_applied, alloc.tau_applied,
                              alloc.norm_demand), (f, f_applied, tau_applied, norm), strict=True):
            np.testing.assert_array_equal(got, want)


def test_allocation_kernel_keeps_a_nan_demand_nan() -> None:
    alloc = allocate(Thrusters(ThrusterConfig(saturate=True)), np.array([np.nan, 0, 0, 0]))
    assert np.isnan(alloc.f_demand[:4]).all() and np.isnan(alloc.f_applied[:4]).all()
    assert np.isnan(alloc.norm_demand[:4]).all() and np.isnan(alloc.tau_applied).any()
