"""Allocation for any thruster layout: the FALCON's numbers unchanged, the BlueROV2 Heavy's
eight thrusters holding roll and pitch at zero, asymmetric limits, the QP against scipy."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from uuv_dash.allocation import (
    QP_EPS,
    QpAllocator,
    Thrusters,
    allocate_units,
    allocate_with_faults,
    known_pinv,
    thrust_matrix,
)
from uuv_dash.config import ThrusterConfig
from uuv_dash.vehicles import from_dict, load_vehicle


def bluerov(f_min: float = -30.4, f_max: float = 30.4) -> Thrusters:
    doc = copy.deepcopy(load_vehicle("bluerov2-heavy").to_dict())
    for u in doc["thrusters"]["units"]:
        u["f_min"], u["f_max"] = f_min, f_max
    return Thrusters(ThrusterConfig(), from_dict(doc).units)


def run_units(th: Thrusters, tau: np.ndarray, e: np.ndarray, pinv: np.ndarray, saturate: bool,
              scaled: bool) -> tuple[np.ndarray, ...]:
    out = tuple(np.empty(n) for n in (th.n, th.n, 4, th.n))
    allocate_units(tau, th.slots, th.B, pinv, e, th.f_lo, th.f_hi, saturate, scaled, *out)
    return out


def test_falcon_thrusters_are_todays() -> None:
    cfg = ThrusterConfig()
    th = Thrusters(cfg)
    assert th.B.tobytes() == thrust_matrix(cfg).tobytes()
    assert th.B_pinv.tobytes() == np.linalg.pinv(thrust_matrix(cfg)).tobytes()
    assert th.rows == (0, 1, 2, 5) and th.slots.tolist() == [0, 1, 2, 3]
    assert th.f_max == cfg.f_max


@pytest.mark.parametrize("saturate, scaled", [(True, False), (True, True), (False, False)])
def test_falcon_allocation_for_n_is_bit_for_bit_the_five_thruster_kernel(saturate: bool,
                                                                          scaled: bool) -> None:
    th = Thrusters(ThrusterConfig())
    rng = np.random.default_rng(5)
    for _ in range(400):
        tau = rng.uniform(-1, 1, 4) * np.array([600.0, 600.0, 250.0, 350.0])
        e = np.where(rng.random(5) < 0.3, rng.choice([0.0, 0.5], 5), 1.0)
        pinv = known_pinv(th.B, e)
        old = tuple(np.empty(n) for n in (5, 5, 4, 5))
        allocate_with_faults(tau, th.B, pinv, e, th.f_max, saturate, scaled, *old)
        new = run_units(th, tau, e, pinv, saturate, scaled)
        for a, b in zip(old, new, strict=True):
            assert a.tobytes() == b.tobytes()


def test_bluerov2_heavy_delivers_the_force_with_zero_roll_and_pitch() -> None:
    th = bluerov()
    assert th.n == 8 and th.rows == (0, 1, 2, 3, 4, 5)
    rng = np.random.default_rng(2)
    ones = np.ones(8)
    for _ in range(200):
        tau = rng.uniform(-1, 1, 4) * np.array([25.0, 25.0, 40.0, 3.0])
        _, f_cmd, delivered, norm = run_units(th, tau, ones, th.B_pinv, True, False)
        assert np.all(np.abs(norm) <= 1.0)  # within reach: nothing clips
        full = th.B6 @ f_cmd
        np.testing.assert_allclose(full[[0, 1, 2, 5]], tau, atol=1e-10)
        np.testing.assert_allclose(full[3:5], 0.0, atol=1e-12)
        np.testing.assert_allclose(delivered, tau, atol=1e-10)


def test_asymmetric_limits_normalise_and_clip_by_direction() -> None:
    th = bluerov(f_min=-20.0, f_max=40.0)
    tau = np.array([0.0, 0.0, 300.0, 0.0])  # far down: the verticals (pointing up) reverse
    f, f_cmd, _, norm = run_units(th, tau, np.ones(8), th.B_pinv, True, False)
    verticals = slice(4, 8)
    assert np.all(f[verticals] < -20.0)
    np.testing.assert_array_equal(norm[verticals], f[verticals] / 20.0)
    np.testing.assert_array_equal(f_cmd[verticals], -20.0)
    f, f_cmd, _, norm = run_units(th, -tau, np.ones(8), th.B_pinv, True, False)
    np.testing.assert_array_equal(norm[verticals], f[verticals] / 40.0)
    assert np.all(f_cmd[verticals] == np.minimum(f[verticals], 40.0))
    # scaled: the largest |norm| is 1 after shrinking, the direction kept
    f, f_cmd, _, norm = run_units(th, tau, np.ones(8), th.B_pinv, True, True)
    assert np.all(f_cmd >= th.f_lo - 1e-12) and np.all(f_cmd <= th.f_hi + 1e-12)
    np.testing.assert_allclose(f_cmd * np.abs(norm).max(), f, rtol=1e-12)


def test_qp_with_eight_thrusters_and_asymmetric_limits_equals_bvls() -> None:
    th = bluerov(f_min=-24.0, f_max=30.4)
    weights = np.array([1.0, 2.0, 1.0, 1.0, 1.0, 3.0])  # X, Y, Z, K, M, N
    qp = QpAllocator(th.B, th.f_hi, weights, f_min=th.f_lo)
    rng = np.random.default_rng(9)
    w = weights / weights.max()
    active = 0
    for _ in range(200):
        tau = np.zeros(6)
        tau[[0, 1, 2, 5]] = rng.uniform(-1, 1, 4) * np.array([90.0, 90.0, 110.0, 12.0])
        u = qp.solve(tau)
        A = np.vstack((w[:, None] * th.B, np.sqrt(QP_EPS) * np.eye(8)))  # u / f_max units
        b = np.concatenate((w * tau / th.f_max, np.zeros(8)))
        ref = lsq_linear(A, b, bounds=(th.f_lo / th.f_max, th.f_hi / th.f_max), method="bvls",
                         tol=1e-15)
        np.testing.assert_allclose(u / th.f_max, ref.x, atol=1e-6)
        assert np.all(u <= th.f_hi * (1 + 1e-11)) and np.all(u >= th.f_lo * (1 + 1e-11))
        active += bool(np.any(np.isclose(u, th.f_lo) | np.isclose(u, th.f_hi)))
    assert active > 30 and qp.counts["unpolished"] == 0
