"""Kinematic MPC: model, condensing, QP solution, constraints, reconfiguration and failures."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import piqp
import pytest
from oracles import eta_dot, jacobians
from scipy.optimize import Bounds, LinearConstraint, minimize

from uuv_dash.config import LimitsConfig, MpcConfig, SpiralReference, WaypointsReference
from uuv_dash.mpc import KinematicMpc, MpcResult, QpData
from uuv_dash.reference import Reference, make_reference
from uuv_dash.vehicle import rotation

T = 0.1
SPIRAL = make_reference(SpiralReference())
POLYLINE = make_reference(WaypointsReference(points=((3, 0, 0), (6, 3, 3), (9, 3, 3), (12, 6, 6)),
                                             speeds=(0.3 * 3**0.5, 0.3, 0.3 * 3**0.5)))
# Explicit weights and Table 1 limits, so the tests do not follow changes of the defaults.
Q, R = (10.0, 10.0, 10.0, 10.0), (1.0, 1.0, 1.0, 1.0)
TABLE1 = {"nu_min": (-3.0, -2.0, -2.0, -2.0), "nu_max": (3.0, 2.0, 2.0, 2.0),
          "dnu_min": (-0.5, -0.25, -0.25, -0.25), "dnu_max": (0.5, 0.25, 0.25, 0.25)}


def cfg(n_p: int = 10, n_c: int = 5, **kw: Any) -> MpcConfig:
    return MpcConfig(**{"np": n_p, "nc": n_c, "q": Q, "r": R, "sample_time": T, **kw})


def limits(**kw: Any) -> LimitsConfig:
    return LimitsConfig(**{**TABLE1, **kw})


WIDE = LimitsConfig(nu_min=(-50.0,) * 4, nu_max=(50.0,) * 4, dnu_min=(-50.0,) * 4,
                    dnu_max=(50.0,) * 4)


def rollout(qp: QpData, ref: Reference, t: float, n_p: int, n_c: int, x: np.ndarray) -> np.ndarray:
    """Stacked eta_err(1..Np) of the augmented LTV model (eqs. 14-16), one step at a time."""
    win = ref.horizon(t, T, n_p)
    A, B = jacobians(win.eta[:n_p, 3], win.nu[:n_p], T)
    dU = x.reshape(n_c, 4)
    xi, out = qp.xi0.copy(), []
    for k in range(n_p):
        At = np.block([[A[k], B[k]], [np.zeros((4, 4)), np.eye(4)]])
        Bt = np.vstack([B[k], np.eye(4)])
        w = np.concatenate([-B[k] @ win.nu[k], np.zeros(4)])
        xi = At @ xi + Bt @ (dU[k] if k < n_c else np.zeros(4)) + w
        out.append(xi[:4])
    return np.concatenate(out)


def scipy_qp(qp: QpData) -> np.ndarray:
    """The same QP by scipy's trust-constr (an independent interior/SQP method)."""
    res = minimize(lambda x: 0.5 * x @ qp.P @ x + qp.c @ x, np.zeros(len(qp.c)),
                   jac=lambda x: qp.P @ x + qp.c, hess=lambda x: qp.P, method="trust-constr",
                   bounds=Bounds(qp.x_l, qp.x_u),
                   constraints=[LinearConstraint(qp.G, qp.h_l, qp.h_u)],
                   options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
    return res.x


def kinematic_loop(mpc: KinematicMpc, ref: Reference, eta: np.ndarray, nu: np.ndarray,
                   steps: int, check: Callable[[int, np.ndarray, MpcResult], None]
                   ) -> np.ndarray:
    """Closed loop with perfect velocity tracking, eta += T J(psi) nu_cmd; returns the last eta."""
    for k in range(steps):
        res = mpc.step(k * T, eta, nu, ref)
        check(k, nu, res)
        nu = res.nu_cmd
        eta = eta + T * rotation(eta[3]) @ nu
    return eta


def in_limits(res: MpcResult, nu_prev: np.ndarray, lim: LimitsConfig,
              tol: float = 1e-12) -> None:
    assert np.all(res.nu_cmd <= np.array(lim.nu_max) + tol)
    assert np.all(res.nu_cmd >= np.array(lim.nu_min) - tol)
    assert np.all(res.dnu <= np.array(lim.dnu_max) + tol)
    assert np.all(res.dnu >= np.array(lim.dnu_min) - tol)
    np.testing.assert_allclose(res.nu_cmd - nu_prev, res.dnu, atol=1e-12)


# -- model and condensing ---------------------------------------------------------------------


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(1)
    psi, nu = rng.uniform(-4, 4, 6), rng.normal(size=(6, 4))
    A, B = jacobians(psi, nu, T)
    h = 1e-6
    for k in range(6):
        eta0 = np.array([0.3, -0.2, 1.0, psi[k]])
        fd_eta = np.column_stack([(eta_dot(eta0 + h * e, nu[k]) - eta_dot(eta0 - h * e, nu[k]))
                                  / (2 * h) for e in np.eye(4)])
        fd_nu = np.column_stack([(eta_dot(eta0, nu[k] + h * e) - eta_dot(eta0, nu[k] - h * e))
                                 / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose((A[k] - np.eye(4)) / T, fd_eta, atol=1e-8)
        np.testing.assert_allclose(B[k] / T, fd_nu, atol=1e-8)
    # The handy check of the corrected terms: A[0,3] = -T y_d_dot, A[1,3] = T x_d_dot.
    win = SPIRAL.horizon(2.0, T, 10)
    A, _ = jacobians(win.eta[:, 3], win.nu, T)
    np.testing.assert_allclose(A[:, 0, 3], -T * win.eta_dot[:, 1], atol=1e-14)
    np.testing.assert_allclose(A[:, 1, 3], T * win.eta_dot[:, 0], atol=1e-14)


@pytest.mark.parametrize(("ref", "t"), [(SPIRAL, 3.3), (POLYLINE, 9.55)], ids=["spiral", "jump"])
@pytest.mark.parametrize(("n_p", "n_c"), [(10, 5), (8, 8), (12, 1), (1, 1)])
def test_condensed_prediction_matches_rollout(ref: Reference, t: float, n_p: int,
                                              n_c: int) -> None:
    rng = np.random.default_rng(n_p * 100 + n_c)
    mpc = KinematicMpc(cfg(n_p, n_c), limits())
    eta, nu_prev = rng.normal(size=4), rng.normal(size=4)
    qp = mpc.build_qp(t, eta, nu_prev, ref)
    if ref is POLYLINE and n_p >= 8:
        assert np.ptp(qp.eta_d[:, 3]) > 0.7  # the window really contains the heading jump
    for _ in range(3):
        x = rng.normal(size=4 * n_c)
        y = qp.Psi @ qp.xi0 + qp.Theta @ x + qp.offset
        np.testing.assert_allclose(y, rollout(qp, ref, t, n_p, n_c, x), rtol=0, atol=1e-10)
    assert qp.P.shape == (4 * n_c, 4 * n_c) and qp.Psi.shape == (4 * n_p, 8)
    np.testing.assert_allclose(qp.P, qp.P.T, atol=1e-12)
    assert np.linalg.eigvalsh(qp.P).min() > 0.0
    np.testing.assert_array_equal(qp.G, np.kron(np.tril(np.ones((n_c, n_c))), np.eye(4)))


@pytest.mark.parametrize(("ref", "t"), [(SPIRAL, 3.3), (POLYLINE, 9.55)], ids=["spiral", "jump"])
@pytest.mark.parametrize(("n_p", "n_c"), [(10, 5), (7, 3), (12, 12), (1, 1)])
def test_hessian_and_gradient_are_the_dense_products(ref: Reference, t: float, n_p: int,
                                                     n_c: int) -> None:
    """The condensing kernel's P and c against the dense formulas of eqs. 18-19."""
    rng = np.random.default_rng(7 * n_p + n_c)
    q, r = tuple(rng.uniform(0.5, 5.0, 4)), tuple(rng.uniform(0.5, 30.0, 4))
    mpc = KinematicMpc(cfg(n_p, n_c, q=q, r=r), limits())
    qp = mpc.build_qp(t, rng.normal(size=4), rng.normal(size=4), ref)
    Q, R = np.diag(np.tile(q, n_p)), np.diag(np.tile(r, n_c))
    np.testing.assert_allclose(qp.P, 2.0 * (qp.Theta.T @ Q @ qp.Theta + R), rtol=1e-13,
                               atol=1e-12)
    y_free = qp.Psi @ qp.xi0 + qp.offset
    np.testing.assert_allclose(qp.c, 2.0 * qp.Theta.T @ Q @ y_free, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("ref", [SPIRAL, POLYLINE], ids=["spiral", "polyline"])
def test_result_is_the_plans_rollout_with_exact_active_sets(ref: Reference) -> None:
    """predicted_eta, nu_cmd and the active flags of ``step`` recomputed in numpy from its QP."""
    lim = limits(nu_min=(-0.3,) * 4, nu_max=(0.3,) * 4)
    mpc = KinematicMpc(cfg(), lim)
    rng = np.random.default_rng(3)
    n_active = 0
    for k in range(40):
        t = 0.5 * k
        eta = ref.at(t)[0] + rng.normal(scale=0.5, size=4)
        nu_prev = rng.uniform(-0.3, 0.3, 4)
        qp = mpc.build_qp(t, eta, nu_prev, ref)
        res = mpc.step(t, eta, nu_prev, ref)
        x = res.plan_dnu.ravel()
        y = qp.Psi @ qp.xi0 + qp.Theta @ x + qp.offset
        np.testing.assert_allclose(res.predicted_eta[1:], qp.eta_d[1:] + y.reshape(-1, 4),
                                   rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.predicted_eta[0], qp.eta_d[0] + qp.xi0[:4], atol=1e-15)
        np.testing.assert_array_equal(res.nu_cmd, nu_prev + res.dnu)
        cum = np.cumsum(res.plan_dnu, axis=0)
        lo, hi = qp.h_l.reshape(5, 4), qp.h_u.reshape(5, 4)
        np.testing.assert_array_equal(res.active_nu, np.minimum(hi - cum, cum - lo) <= 1e-7)
        np.testing.assert_array_equal(
            res.active_dnu, np.minimum(qp.x_u.reshape(5, 4) - res.plan_dnu,
                                       res.plan_dnu - qp.x_l.reshape(5, 4)) <= 1e-7)
        n_active += int(res.active_nu.sum() + res.active_dnu.sum())
    assert n_active > 20  # the comparison saw active bounds, not only inactive ones


@pytest.mark.parametrize("ref", [SPIRAL, POLYLINE], ids=["spiral", "polyline"])
def test_grid_window_matches_the_direct_sample(ref: Reference) -> None:
    """On the grid (t = k T) the step reads the reference's cached blocks; off it, it samples
    directly. Both must give the same step, whatever was asked before."""
    eta, nu_prev = np.array([0.3, -0.2, 0.1, 0.2]), np.array([0.1, 0.0, 0.05, 0.02])
    on, off = KinematicMpc(cfg(), limits()), KinematicMpc(cfg(), limits())
    for k in (130, 3, 64, 63, 0, 129):  # out of order, across block edges
        t = k * T
        a = on.step(t, eta, nu_prev, ref)
        b = off.step(t + 1e-7, eta, nu_prev, ref)  # off the grid by 1e-6 T
        np.testing.assert_allclose(a.plan_dnu, b.plan_dnu, rtol=0, atol=1e-6)
        np.testing.assert_allclose(a.predicted_eta, b.predicted_eta, rtol=0, atol=1e-6)
        eta_d, _ = ref.sample(t + T * np.arange(11))
        np.testing.assert_allclose(on.build_qp(t, eta, nu_prev, ref).eta_d, eta_d, rtol=0,
                                   atol=1e-12)


def test_initial_error_wraps_heading_and_bounds_reduce_to_eq12() -> None:
    mpc = KinematicMpc(cfg(), limits())
    eta_d = SPIRAL.at(4.0)[0]
    eta = eta_d + np.array([0.1, -0.2, 0.3, 2 * np.pi + 0.25])
    nu_prev = np.array([0.4, -0.1, 0.2, 0.3])
    qp = mpc.build_qp(4.0, eta, nu_prev, SPIRAL)
    np.testing.assert_allclose(qp.xi0, [0.1, -0.2, 0.3, 0.25, *nu_prev], atol=1e-12)
    lim = limits()
    np.testing.assert_allclose(qp.h_u, np.tile(np.array(lim.nu_max) - nu_prev, 5), atol=1e-15)
    np.testing.assert_allclose(qp.h_l, np.tile(np.array(lim.nu_min) - nu_prev, 5), atol=1e-15)
    np.testing.assert_array_equal(qp.x_u, np.tile(lim.dnu_max, 5))


# -- the QP solution --------------------------------------------------------------------------


def near_case() -> tuple[np.ndarray, np.ndarray]:
    eta_d, _, nu_d = SPIRAL.at(0.0)
    return eta_d + np.array([0.05, -0.03, 0.02, 0.04]), nu_d


@pytest.mark.parametrize("case", ["inactive", "increments", "absolute"])
def test_piqp_matches_independent_solver(case: str) -> None:
    lim = limits(nu_min=(-0.3,) * 4, nu_max=(0.3,) * 4) if case == "absolute" \
        else limits()
    eta, nu_prev = near_case() if case == "inactive" else (np.array([1.0, 0, 0, 0]), np.zeros(4))
    mpc = KinematicMpc(cfg(), lim)
    qp = mpc.build_qp(0.0, eta, nu_prev, SPIRAL)
    res = mpc.step(0.0, eta, nu_prev, SPIRAL)
    assert res.status == "solved" and res.solver_status == "PIQP_SOLVED"
    if case == "inactive":
        assert not res.active_dnu.any() and not res.active_nu.any()
    elif case == "increments":
        assert res.active_dnu.sum() >= 4
    else:
        assert res.active_nu.sum() >= 4
    np.testing.assert_allclose(res.plan_dnu.ravel(), scipy_qp(qp), atol=1e-6)


def test_unconstrained_solution_is_closed_form() -> None:
    mpc = KinematicMpc(cfg(15, 6, q=(5, 5, 20, 3), r=(1, 2, 1, 0.5)), WIDE)
    eta, nu_prev = np.array([1.0, 0, 0, 0]), np.zeros(4)
    qp = mpc.build_qp(0.0, eta, nu_prev, SPIRAL)
    res = mpc.step(0.0, eta, nu_prev, SPIRAL)
    x = -np.linalg.solve(qp.P, qp.c)
    assert np.abs(x).max() > 0.5  # a real move, not a trivial zero
    np.testing.assert_allclose(res.plan_dnu.ravel(), x, atol=1e-6)
    np.testing.assert_allclose(res.nu_cmd, x[:4], atol=1e-6)
    y = qp.Psi @ qp.xi0 + qp.Theta @ x + qp.offset  # the predicted path uses the same model
    np.testing.assert_allclose(res.predicted_eta[1:], qp.eta_d[1:] + y.reshape(-1, 4), atol=1e-5)


# -- closed loop and constraints --------------------------------------------------------------


def test_kinematic_loop_respects_limits_and_converges() -> None:
    lim = limits()
    mpc = KinematicMpc(cfg(), lim)
    errors: list[float] = []

    def check(k: int, nu_prev: np.ndarray, res: MpcResult) -> None:
        assert res.status == "solved"
        in_limits(res, nu_prev, lim)
        planned = nu_prev + np.cumsum(res.plan_dnu, axis=0)  # the whole plan, to solver accuracy
        assert np.all(planned <= np.array(lim.nu_max) + 1e-7)
        assert np.all(planned >= np.array(lim.nu_min) - 1e-7)
        errors.append(float(np.linalg.norm(res.predicted_eta[0, :3] - SPIRAL.at(k * T)[0][:3])))

    eta = kinematic_loop(mpc, SPIRAL, np.array([1.0, 0, 0, 0]), np.zeros(4), 100, check)
    assert errors[0] == pytest.approx(2**0.5)
    assert np.linalg.norm(eta[:3] - SPIRAL.at(10.0)[0][:3]) < 0.05
    assert mpc.failures == 0


# -- reconfiguration --------------------------------------------------------------------------


def test_horizon_change_rebuilds_with_new_shapes() -> None:
    mpc = KinematicMpc(cfg(), limits())
    eta, nu = np.array([1.0, 0, 0, 0]), np.zeros(4)
    res = mpc.step(0.0, eta, nu, SPIRAL)
    assert res.plan_dnu.shape == (5, 4) and res.predicted_eta.shape == (11, 4)
    assert mpc.rebuilds == 0
    for n_p, n_c, count in [(20, 8, 1), (20, 3, 2), (4, 3, 3)]:
        assert mpc.reconfigure(cfg(n_p, n_c), limits()) is True
        assert mpc.rebuilds == count
        res = mpc.step(0.1, eta, res.nu_cmd, SPIRAL)
        assert res.status == "solved"
        assert res.plan_dnu.shape == res.active_nu.shape == res.active_dnu.shape == (n_c, 4)
        assert res.predicted_eta.shape == (n_p + 1, 4)
        fresh = KinematicMpc(cfg(n_p, n_c), limits())
        np.testing.assert_allclose(res.plan_dnu, fresh.step(0.1, eta, res.nu_cmd - res.dnu,
                                                            SPIRAL).plan_dnu, atol=1e-7)


def test_weight_and_limit_changes_update_in_place() -> None:
    eta, nu_prev = near_case()
    mpc = KinematicMpc(cfg(), limits())
    first = mpc.step(0.0, eta, nu_prev, SPIRAL)
    assert not first.active_dnu[0].any()
    solver = mpc.solver
    heavy = cfg(r=(100.0,) * 4)
    assert mpc.reconfigure(heavy, limits()) is False
    damped = mpc.step(0.0, eta, nu_prev, SPIRAL)
    assert mpc.solver is solver and mpc.rebuilds == 0
    assert np.linalg.norm(damped.dnu) < 0.5 * np.linalg.norm(first.dnu)
    np.testing.assert_allclose(damped.plan_dnu, KinematicMpc(heavy, limits()).step(
        0.0, eta, nu_prev, SPIRAL).plan_dnu, atol=1e-7)
    tight = limits(dnu_min=(-0.01,) * 4, dnu_max=(0.01,) * 4)
    assert mpc.reconfigure(cfg(), tight) is False
    res = mpc.step(0.0, eta, nu_prev, SPIRAL)
    assert mpc.solver is solver and mpc.rebuilds == 0
    assert np.abs(res.plan_dnu).max() <= 0.01 + 1e-7  # every row: the solver's own x_l, x_u
    assert res.active_dnu[0].any()
    np.testing.assert_allclose(res.plan_dnu, KinematicMpc(cfg(), tight).step(
        0.0, eta, nu_prev, SPIRAL).plan_dnu, atol=1e-7)


@pytest.mark.parametrize(("dof", "start", "bound"), [(0, 2.9, 1.0), (2, -1.9, -0.6)])
def test_command_outside_tightened_limits_ramps_back(dof: int, start: float,
                                                     bound: float) -> None:
    base = limits()
    nu_max, nu_min = list(base.nu_max), list(base.nu_min)
    (nu_max if start > 0 else nu_min)[dof] = bound
    lim = limits(nu_min=tuple(nu_min), nu_max=tuple(nu_max))
    rate = lim.dnu_min[dof] if start > 0 else lim.dnu_max[dof]
    mpc = KinematicMpc(cfg(), lim)
    eta_d, _, nu = SPIRAL.at(0.0)
    nu = nu.copy()
    nu[dof] = start
    commands: list[float] = []

    def check(k: int, nu_prev: np.ndarray, res: MpcResult) -> None:
        assert res.status == "solved"
        outside = (nu_prev[dof] + rate - bound) * np.sign(start) > 0
        if outside:  # forced back at exactly the allowed rate
            assert res.dnu[dof] == pytest.approx(rate, abs=1e-12)
        else:
            in_limits(res, nu_prev, lim)
        commands.append(float(res.nu_cmd[dof]))

    kinematic_loop(mpc, SPIRAL, eta_d, nu, 20, check)
    n_ramp = int(np.ceil((start - bound) / -rate - 1e-9)) - 1
    np.testing.assert_allclose(commands[:n_ramp], start + rate * np.arange(1, n_ramp + 1),
                               atol=1e-9)
    assert n_ramp >= 3 and all((c - bound) * np.sign(start) <= 1e-9 for c in commands[n_ramp:])


# -- solver failures --------------------------------------------------------------------------


class Flaky:
    """A real PIQP solver whose ``solve`` can be made to fail on demand (shared ``ctl``)."""

    def __init__(self, ctl: dict[str, Any]) -> None:
        self.ctl = ctl
        self.inner = piqp.DenseSolver()
        self.settings = self.inner.settings

    def setup(self, **kw: Any) -> None:
        self.inner.setup(**kw)

    def update(self, **kw: Any) -> None:
        self.inner.update(**kw)

    def solve(self) -> Any:
        if self.ctl.get("raise"):
            raise RuntimeError("solver crashed")
        status = self.inner.solve()
        return self.ctl.get("status") or status

    @property
    def result(self) -> Any:
        return self.inner.result


def test_max_iter_forces_fallback_hold() -> None:
    lim = limits()
    mpc = KinematicMpc(cfg(), lim, solver_options={"max_iter": 1})
    nu_prev = np.array([0.2, 0.0, 0.1, 0.3])
    res = mpc.step(0.0, np.array([1.0, 0, 0, 0]), nu_prev, SPIRAL)
    assert res.status == "fallback-hold" and res.solver_status == "PIQP_MAX_ITER_REACHED"
    assert mpc.failures == 1
    np.testing.assert_array_equal(res.nu_cmd, nu_prev)
    in_limits(res, nu_prev, lim)


@pytest.mark.parametrize("status", [piqp.PIQP_PRIMAL_INFEASIBLE, piqp.PIQP_NUMERICS,
                                    piqp.PIQP_MAX_ITER_REACHED, "raise"])
def test_forced_failure_shifts_previous_plan(status: Any) -> None:
    ctl: dict[str, Any] = {}
    lim = limits()
    mpc = KinematicMpc(cfg(), lim, solver_factory=lambda: Flaky(ctl))
    eta, nu = near_case()
    first = mpc.step(0.0, eta, nu, SPIRAL)
    assert first.status == "solved"
    assert np.abs(first.plan_dnu).max() < 0.2  # well inside the bounds: a shift is exact
    ctl.update({"raise": True} if status == "raise" else {"status": status})
    nu = first.nu_cmd
    for k in (1, 2):
        res = mpc.step(k * T, eta, nu, SPIRAL)
        assert res.status == "fallback-shift" and mpc.failures == k
        assert res.solver_status.startswith("exception") if status == "raise" \
            else res.solver_status == status.name
        np.testing.assert_allclose(res.dnu, first.plan_dnu[k], atol=1e-15)
        np.testing.assert_allclose(res.plan_dnu[:5 - k], first.plan_dnu[k:], atol=1e-15)
        assert not res.plan_dnu[5 - k:].any()
        in_limits(res, nu, lim)
        nu = res.nu_cmd
    ctl.clear()
    assert mpc.step(0.3, eta, nu, SPIRAL).status == "solved" and mpc.failures == 2
    mpc.reset()
    ctl["status"] = piqp.PIQP_NUMERICS
    assert mpc.step(0.4, eta, nu, SPIRAL).status == "fallback-hold" and mpc.failures == 3


def test_failing_solver_outside_limits_still_ramps_back() -> None:
    lim = limits(nu_max=(1.0, 2.0, 2.0, 2.0))
    ctl = {"status": piqp.PIQP_PRIMAL_INFEASIBLE}
    mpc = KinematicMpc(cfg(), lim, solver_factory=lambda: Flaky(ctl))
    eta, nu = np.array([1.0, 0, 0, 0]), np.array([2.9, 0.0, 0.0, 0.0])
    statuses, surge = [], []

    def check(k: int, nu_prev: np.ndarray, res: MpcResult) -> None:
        statuses.append(res.status)
        surge.append(res.nu_cmd[0])
        assert np.all(res.dnu >= np.array(lim.dnu_min) - 1e-12)
        assert np.all(res.dnu <= np.array(lim.dnu_max) + 1e-12)

    kinematic_loop(mpc, SPIRAL, eta, nu, 8, check)
    assert statuses == ["fallback-hold"] + ["fallback-shift"] * 7 and mpc.failures == 8
    np.testing.assert_allclose(surge[:3], [2.4, 1.9, 1.4], atol=1e-12)
    assert all(0.9 - 1e-12 <= u <= 1.0 + 1e-12 for u in surge[3:])


def test_applied_increment_is_clipped_into_exact_bounds() -> None:
    class Sloppy(Flaky):  # "solved", but 1e-7 beyond every upper bound
        @property
        def result(self) -> Any:
            inner = self.inner.result
            return type("R", (), {"x": np.full(20, 0.5 + 1e-7), "info": inner.info})()

    lim = limits()
    mpc = KinematicMpc(cfg(), lim, solver_factory=lambda: Sloppy({}))
    nu_prev = np.array([2.9, 0.0, 1.9, 0.0])
    res = mpc.step(0.0, np.array([1.0, 0, 0, 0]), nu_prev, SPIRAL)
    assert res.status == "solved"
    in_limits(res, nu_prev, lim, tol=0.0)
    np.testing.assert_allclose(res.nu_cmd, [3.0, 0.25, 2.0, 0.25], atol=1e-15)
    np.testing.assert_array_equal(res.active_nu[0], [True, False, True, False])
    np.testing.assert_array_equal(res.active_dnu[0], [False, True, False, True])


def test_non_finite_data_and_solution_do_not_raise() -> None:
    lim = limits()
    mpc = KinematicMpc(cfg(), lim)
    nu_prev = np.array([0.5, 0.0, 0.1, 0.5])
    res = mpc.step(0.0, np.array([np.nan, 0, 0, 0]), nu_prev, SPIRAL)
    assert res.status == "fallback-hold" and res.solver_status == "non-finite-data"
    np.testing.assert_array_equal(res.nu_cmd, nu_prev)

    class NanSolver(Flaky):
        @property
        def result(self) -> Any:
            inner = self.inner.result
            return type("R", (), {"x": np.full(20, np.nan), "info": inner.info})()

    mpc = KinematicMpc(cfg(), lim, solver_factory=lambda: NanSolver({}))
    res = mpc.step(0.0, np.array([1.0, 0, 0, 0]), nu_prev, SPIRAL)
    assert res.status == "fallback-hold" and res.solver_status == "non-finite-solution"
    assert mpc.failures == 1 and np.isfinite(res.nu_cmd).all()


@pytest.mark.parametrize(("n_p", "n_c"), [(1, 1), (10, 5), (20, 20)])
def test_the_buffer_layouts_place_every_constant(n_p: int, n_c: int) -> None:
    """The packing of the controller's flat buffers: each piece sits where the layout says."""
    from uuv_dash.mpc import _consts_layout, _layout

    mpc_cfg = MpcConfig(np=n_p, nc=n_c, q=(1.0, 2.0, 3.0, 4.0), r=(5.0, 6.0, 7.0, 8.0),
                        sample_time=0.2)
    lim = LimitsConfig()
    mpc = KinematicMpc(mpc_cfg, lim)
    n = 4 * n_c
    o_r, o_max, o_min, o_rdn, o_rup, o_dmin, o_dmax, o_T, end = _consts_layout(n_p, n)
    c = mpc._consts
    assert len(c) == end
    np.testing.assert_array_equal(c[:o_r], np.tile(2.0 * np.array(mpc_cfg.q), n_p))
    np.testing.assert_array_equal(c[o_r:o_max], np.tile(2.0 * np.array(mpc_cfg.r), n_c))
    np.testing.assert_array_equal(c[o_max:o_min], lim.nu_max)
    np.testing.assert_array_equal(c[o_min:o_rdn], lim.nu_min)
    np.testing.assert_array_equal(c[o_rdn:o_rup].reshape(n_c, 4)[-1], n_c * np.array(lim.dnu_min))
    np.testing.assert_array_equal(c[o_rup:o_dmin].reshape(n_c, 4)[0], lim.dnu_max)
    np.testing.assert_array_equal(c[o_dmin:o_dmax], lim.dnu_min)
    np.testing.assert_array_equal(c[o_dmax:o_T], lim.dnu_max)
    assert c[o_T] == 0.2 and o_T + 1 == end
    *_, work_end = _layout(n_p, n)
    assert len(mpc._work) == work_end == 4 * n_p * (n + 9) + 9 + 4 * n_p + n * n + 3 * n
