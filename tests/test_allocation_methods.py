"""The three allocation methods with thruster efficiencies: pinv (clip), scaled, qp (PIQP).

The QP is checked against an independent bounded least-squares solution (scipy's BVLS on the
same cost written as one stacked system), with bounds active and inactive, healthy and with
weak or dead thrusters; "scaled" must keep the direction of the force.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from uuv_dash.allocation import (
    QP_EPS,
    QpAllocator,
    Thrusters,
    allocate_thrust,
    allocate_with_faults,
    known_pinv,
    thrust_matrix,
)
from uuv_dash.config import ThrusterConfig

CFG = ThrusterConfig()
B = thrust_matrix(CFG)
F_MAX = CFG.f_max
SPAN = np.array([600.0, 600.0, 250.0, 350.0])  # up to ~2x what the thrusters can give
HEALTH = {
    "healthy": np.ones(5),
    "T1 dead": np.array([0.0, 1.0, 1.0, 1.0, 1.0]),
    "T5 dead": np.array([1.0, 1.0, 1.0, 1.0, 0.0]),
    "two weak": np.array([0.5, 1.0, 0.3, 1.0, 1.0]),
    "T1, T2 dead": np.array([0.0, 0.0, 1.0, 1.0, 1.0]),
}


def reference_qp(tau: np.ndarray, e: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """min ||W(B diag(e) u - tau)||^2 + eps ||u||^2, |u_i| <= f_max, in the allocator's units
    (u / f_max, W / max W), by scipy's bounded-variable least squares."""
    w = weights / weights.max()
    A = np.vstack((w[:, None] * (B * e[None, :]), np.sqrt(QP_EPS) * np.eye(5)))
    b = np.concatenate((w * tau / F_MAX, np.zeros(5)))
    res = lsq_linear(A, b, bounds=(-1.0, 1.0), method="bvls", tol=1e-15)
    assert res.success
    return res.x * F_MAX


@pytest.mark.parametrize("health", HEALTH, ids=list(HEALTH))
def test_qp_equals_an_independent_solver(health: str) -> None:
    """Active and inactive bounds alike, to 1e-6 of f_max (the normalised thrust the tables
    report), with random weights; every bound is respected."""
    rng = np.random.default_rng(hash(health) % 2**32)
    e = HEALTH[health]
    weights = rng.uniform(0.2, 5.0, 4)
    qp = QpAllocator(B, F_MAX, weights)
    qp.set_efficiency(e)
    active_seen = inactive_seen = 0
    for _ in range(300):
        tau = rng.uniform(-1.0, 1.0, 4) * SPAN * rng.choice([0.2, 1.0])
        u = qp.solve(tau)
        want = reference_qp(tau, e, weights)
        np.testing.assert_allclose(u / F_MAX, want / F_MAX, rtol=0, atol=1e-6)
        assert np.all(np.abs(u) <= F_MAX * (1 + 1e-11))
        at_bound = np.abs(np.abs(want) - F_MAX) < 1e-9 * F_MAX
        active_seen += bool(at_bound.any())
        inactive_seen += not at_bound.any()
    assert active_seen > 50 and inactive_seen > 20  # both kinds really were tested
    assert qp.counts["piqp"] > 0 and qp.counts["warm"] > 0 and qp.counts["unpolished"] == 0


@pytest.mark.parametrize("health", ["healthy", "two weak", "T1 dead"])
def test_qp_without_an_active_bound_is_the_pseudo_inverse(health: str) -> None:
    """Whenever B_k^+ tau is within the limits the QP returns it bit for bit (the pinv method's
    own numbers); the QP's exact solution with eps agrees to 1e-8 of f_max."""
    rng = np.random.default_rng(3)
    e = HEALTH[health]
    qp = QpAllocator(B, F_MAX, np.array([1.0, 2.0, 0.5, 3.0]))
    qp.set_efficiency(e)
    pinv = known_pinv(B, e)
    f, f_cmd, tau_out, norm = (np.empty(n) for n in (5, 5, 4, 5))
    n = 0
    for _ in range(200):
        tau = rng.uniform(-1.0, 1.0, 4) * SPAN * 0.25
        allocate_with_faults(tau, B, pinv, e, F_MAX, True, False, f, f_cmd, tau_out, norm)
        if np.abs(f).max() > F_MAX:
            continue
        n += 1
        np.testing.assert_array_equal(qp.solve(tau), pinv @ tau)
        np.testing.assert_allclose(tau_out, tau, atol=1e-10)  # aware: the force is delivered
        # The QP itself without the shortcut: its exact solution with no bound held
        wt = qp.w * tau / F_MAX
        c = -(qp.WB.T @ wt)
        x = qp._polish(wt, c, np.zeros(5, dtype=np.int64))
        # eps / min(W / max W)^2 = 3.6e-9 here
        np.testing.assert_allclose(x * F_MAX, pinv @ tau, rtol=0, atol=1e-8 * F_MAX)
    assert n > 100


def test_qp_weights_decide_which_dof_gives_way() -> None:
    """Pure surge plus yaw beyond reach: a heavy yaw weight keeps N and gives up X, and the
    other way round."""
    tau = np.array([300.0, 0.0, 0.0, 150.0])  # each alone is within reach, not both
    out = {}
    for name, w in {"yaw first": [1.0, 1.0, 1.0, 100.0],
                    "surge first": [100.0, 1.0, 1.0, 1.0]}.items():
        u = QpAllocator(B, F_MAX, np.array(w)).solve(tau)
        out[name] = B @ u - tau
    assert abs(out["yaw first"][3]) < 0.1 and abs(out["yaw first"][0]) > 100.0
    assert abs(out["surge first"][0]) < 1.0 and abs(out["surge first"][3]) > 50.0


def test_qp_never_has_a_larger_weighted_error_than_pinv_or_scaled() -> None:
    rng = np.random.default_rng(11)
    for e in HEALTH.values():
        weights = rng.uniform(0.5, 2.0, 4)
        qp = QpAllocator(B, F_MAX, weights)
        qp.set_efficiency(e)
        pinv = known_pinv(B, e)
        for _ in range(100):
            tau = rng.uniform(-1.0, 1.0, 4) * SPAN
            errors = {}
            for scaled in (False, True):
                f, f_cmd, tau_out, norm = (np.empty(n) for n in (5, 5, 4, 5))
                allocate_with_faults(tau, B, pinv, e, F_MAX, True, scaled, f, f_cmd, tau_out,
                                     norm)
                errors[scaled] = np.linalg.norm(weights * (tau_out - tau))
            err_qp = np.linalg.norm(weights * (B @ (e * qp.solve(tau)) - tau))
            assert err_qp <= min(errors.values()) * (1 + 1e-9) + 1e-9


# ---------------------------------------------------------------------------------------------
# pinv and scaled in the compiled kernel
# ---------------------------------------------------------------------------------------------


def test_scaled_keeps_the_direction_of_tau() -> None:
    rng = np.random.default_rng(5)
    scaled_cases = 0
    for e in HEALTH.values():
        pinv = known_pinv(B, e)
        for _ in range(300):
            tau = rng.uniform(-1.0, 1.0, 4) * SPAN
            f, f_cmd, tau_out, norm = (np.empty(n) for n in (5, 5, 4, 5))
            allocate_with_faults(tau, B, pinv, e, F_MAX, True, True, f, f_cmd, tau_out, norm)
            np.testing.assert_allclose(f, pinv @ tau, rtol=1e-12, atol=1e-10)
            assert np.abs(f_cmd).max() <= F_MAX * (1 + 1e-12)
            if np.abs(f).max() <= F_MAX:
                np.testing.assert_array_equal(f_cmd, f)
                continue
            scaled_cases += 1
            assert np.abs(f_cmd).max() == pytest.approx(F_MAX, rel=1e-12)  # shrunk just enough
            want = B @ (e * f)  # what the unlimited demand would deliver
            cosine = tau_out @ want / (np.linalg.norm(tau_out) * np.linalg.norm(want))
            assert cosine >= 1.0 - 1e-9
            np.testing.assert_allclose(f_cmd, f * (F_MAX / np.abs(f).max()), rtol=1e-12)
    assert scaled_cases > 500


def test_pinv_clips_each_thruster_and_changes_the_direction() -> None:
    e = np.ones(5)
    tau = np.array([500.0, 0.0, 0.0, 150.0])
    f, f_cmd, tau_out, norm = (np.empty(n) for n in (5, 5, 4, 5))
    allocate_with_faults(tau, B, known_pinv(B, e), e, F_MAX, True, False, f, f_cmd, tau_out,
                         norm)
    np.testing.assert_array_equal(f_cmd, np.clip(f, -F_MAX, F_MAX))
    cosine = tau_out @ tau / (np.linalg.norm(tau_out) * np.linalg.norm(tau))
    assert cosine < 0.999  # the yaw share grew: what "scaled" and "qp" avoid


@pytest.mark.parametrize("saturate", [True, False])
def test_healthy_kernel_is_the_papers_allocation(saturate: bool) -> None:
    """With every efficiency 1 the fault-aware kernel gives allocate_thrust's numbers exactly."""
    th = Thrusters(ThrusterConfig(saturate=saturate))
    rng = np.random.default_rng(2)
    for _ in range(200):
        tau = rng.uniform(-1.0, 1.0, 4) * SPAN
        a = [np.empty(n) for n in (5, 5, 4, 5)]
        b = [np.empty(n) for n in (5, 5, 4, 5)]
        allocate_thrust(tau, th.B, th.B_pinv, F_MAX, saturate, *a)
        allocate_with_faults(tau, th.B, th.B_pinv, np.ones(5), F_MAX, saturate, False, *b)
        for x, y in zip(a[:2] + a[3:], b[:2] + b[3:], strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(a[2], b[2])


def test_efficiency_reaches_the_delivered_force_aware_or_not() -> None:
    """The plant applies e in both cases; only the aware allocation compensates."""
    e = np.array([0.5, 1.0, 1.0, 1.0, 1.0])
    tau = np.array([40.0, 10.0, 5.0, 8.0])  # small: no saturation
    f, f_cmd, tau_out, norm = (np.empty(n) for n in (5, 5, 4, 5))
    allocate_with_faults(tau, B, np.linalg.pinv(B), e, F_MAX, True, False, f, f_cmd, tau_out,
                         norm)  # unaware
    np.testing.assert_allclose(tau_out, B @ (e * (np.linalg.pinv(B) @ tau)), atol=1e-12)
    assert np.linalg.norm(tau_out - tau) > 1.0
    allocate_with_faults(tau, B, known_pinv(B, e), e, F_MAX, True, False, f, f_cmd, tau_out,
                         norm)  # aware
    np.testing.assert_allclose(tau_out, tau, atol=1e-10)
    assert f[0] > (np.linalg.pinv(B) @ tau)[0]  # the weak thruster is asked for more


def test_dead_thruster_gets_no_command_when_known() -> None:
    e = HEALTH["T1 dead"]
    pinv = known_pinv(B, e)
    assert np.all(pinv[0] == 0.0)
    qp = QpAllocator(B, F_MAX, np.ones(4))
    qp.set_efficiency(e)
    for tau in ([600.0, 0.0, 0.0, 0.0], [0.0, 500.0, 0.0, 200.0], [10.0, 0.0, 0.0, 0.0]):
        assert abs(qp.solve(np.array(tau))[0]) < 1e-9
