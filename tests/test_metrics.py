"""Metrics: the helpers on synthetic arrays, then metrics() of real baseline runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.config import LimitsConfig, RunConfig
from uuv_dash.metrics import limit_violations, metrics, position_errors, signed_peak, stack
from uuv_dash.sim import Simulation, StepRecord

DOCUMENTED_KEYS = {  # docs/metrics.md
    "controller", "duration_s", "peak_thrust_norm", "peak_thrust_norm_first_5s",
    "saturated_fraction", "max_abs_nu_cmd", "max_abs_dnu_cmd", "cmd_limit_violations",
    "final_position_error_m", "rms_position_error_m", "rms_position_error_after_5s_m",
    "final_heading_error_rad", "solve_time_ms", "solver_failures", "diverged",
    "delivered_tau_error_rms", "peak_delivered_thrust_norm", "max_abs_roll_rad",
    "max_abs_pitch_rad",
}


def test_signed_peak_keeps_the_sign_of_the_largest_magnitude() -> None:
    values = np.array([[1.0, -3.0, 0.0, 0.5],
                       [-2.0, 2.0, 0.5, -0.5],
                       [1.5, 2.9, -0.5, 0.25]])
    np.testing.assert_array_equal(signed_peak(values), [-2.0, -3.0, 0.5, 0.5])  # ties: first
    np.testing.assert_array_equal(signed_peak(np.zeros((0, 5))), np.zeros(5))
    np.testing.assert_array_equal(signed_peak(np.array([[-7.0, 7.0]])), [-7.0, 7.0])


def test_limit_violations_per_sample() -> None:
    lim = LimitsConfig(nu_min=(-1.0, -1.0, -1.0, -1.0), nu_max=(2.0, 2.0, 2.0, 2.0),
                       dnu_min=(-0.1, -0.1, -0.1, -0.1), dnu_max=(0.2, 0.2, 0.2, 0.2))
    nu = np.array([[0.0, 0.0, 0.0, 0.0],   # inside
                   [2.0, -1.0, 0.0, 0.0],  # on the bounds: fine
                   [2.0 + 1e-10, 0, 0, 0],  # within the 1e-9 tolerance
                   [0.0, 0.0, 2.01, 0.0],  # above nu_max
                   [0.0, -1.5, 0.0, 0.0],  # below nu_min
                   [0.0, 0.0, 0.0, 0.0],   # rate too high (below)
                   [0.0, 0.0, 0.0, 0.0]])  # rate too low (below)
    dnu = np.zeros((7, 4))
    dnu[1] = [0.2, -0.1, 0.0, 0.0]
    dnu[5, 3] = 0.25
    dnu[6, 0] = -0.11
    bad = limit_violations(nu, dnu, lim)
    np.testing.assert_array_equal(bad, [False, False, False, True, True, True, True])
    # a wider tolerance forgives the small excursions, not the 0.5 m/s one
    assert limit_violations(nu, dnu, lim, tol=0.1).tolist() == [False] * 4 + [True, False, False]
    assert limit_violations(nu[2:3], dnu[2:3], lim, tol=0.0).tolist() == [True]


def synthetic_records(cfg: RunConfig) -> list[StepRecord]:
    """10 s of made-up records: position error 0.3 m up to 5 s, then 0.1 m; a thrust peak of
    -2.5 on T2 at t = 7 s, 0.8 on T1 before; two MPC fallbacks; heading off by 2 pi + 0.05."""
    out = []
    for k in range(1, 101):
        t = 0.1 * k
        err = 0.3 if t <= 5.0 + 1e-9 else 0.1
        thrust = np.zeros(5)
        thrust[0] = 0.8 if k == 3 else 0.1
        if k == 70:
            thrust[1] = -2.5
        z = np.zeros(4)
        out.append(StepRecord(
            t=t, eta=np.array([err, 0.0, 0.0, 2 * np.pi + 0.05]), nu=z, eta_d=z.copy(), nu_d=z,
            nu_cmd=np.array([0.5, 0.0, 0.0, 0.0]) if k != 50 else np.array([9.0, 0, 0, 0]),
            dnu_cmd=z, tau=z, thrust=thrust, sat_steps=(np.abs(thrust) > 1).astype(int) * 4,
            predicted=None, solve_time_s=1e-3 * k, step_time_s=0.0,
            status="fallback-hold" if k in (20, 21) else "ok", iterations=3, s=z, tau_est=z))
    return out


def test_metrics_on_synthetic_records(spiral_cfg: RunConfig) -> None:
    m = metrics(synthetic_records(spiral_cfg), spiral_cfg, "mpc-smc")
    assert m["duration_s"] == pytest.approx(10.0)
    np.testing.assert_allclose(m["peak_thrust_norm"], [0.8, -2.5, 0, 0, 0])
    np.testing.assert_allclose(m["peak_thrust_norm_first_5s"], [0.8, 0, 0, 0, 0])
    np.testing.assert_allclose(m["saturated_fraction"], [0, 4 / 1000, 0, 0, 0])
    assert m["final_position_error_m"] == pytest.approx(0.1)
    assert m["rms_position_error_m"] == pytest.approx(np.sqrt((50 * 0.09 + 50 * 0.01) / 100))
    assert m["rms_position_error_after_5s_m"] == pytest.approx(0.1)
    assert m["final_heading_error_rad"] == pytest.approx(0.05, abs=1e-12)  # wrapped
    assert m["solve_time_ms"]["max"] == pytest.approx(100.0)
    assert m["solve_time_ms"]["p50"] == pytest.approx(50.5)
    assert m["solver_failures"] == 2
    assert m["diverged"] is False
    assert m["max_abs_nu_cmd"] == [9.0, 0.0, 0.0, 0.0]
    assert m["cmd_limit_violations"] == 1  # 9 m/s > 3 m/s once


@pytest.fixture(scope="module")
def runs(spiral_cfg: RunConfig) -> dict[str, tuple[list, dict]]:
    out = {}
    for controller in ("backstepping", "pid"):
        records = Simulation(spiral_cfg, controller).run()
        out[controller] = (records, metrics(records, spiral_cfg, controller))
    return out


def test_metrics_keys_and_json(runs: dict[str, tuple[list, dict]]) -> None:
    for _, m in runs.values():
        assert set(m) == DOCUMENTED_KEYS
        assert set(m["solve_time_ms"]) == {"p50", "p95", "max"}
        json.dumps(m, allow_nan=False)  # 30 s runs: everything is finite and JSON-ready
        assert len(m["peak_thrust_norm"]) == len(m["saturated_fraction"]) == 5


def test_metrics_of_backstepping_on_the_spiral(runs: dict[str, tuple[list, dict]],
                                               spiral_cfg: RunConfig) -> None:
    records, m = runs["backstepping"]
    assert m["controller"] == "backstepping" and m["duration_s"] == pytest.approx(30.0)
    assert m["cmd_limit_violations"] > 0
    assert m["max_abs_nu_cmd"][:2] == [11.5, 12.0]
    assert m["max_abs_dnu_cmd"][0] >= 11.5  # the first jump, from rest
    assert m["diverged"] is False and m["solver_failures"] == 0
    # recomputed from the records by hand
    t = stack(records, "t")
    thrust = stack(records, "thrust")
    np.testing.assert_array_equal(m["peak_thrust_norm_first_5s"],
                                  signed_peak(thrust[t <= 5.0 + 1e-9]))
    assert abs(m["peak_thrust_norm"][0]) >= abs(m["peak_thrust_norm_first_5s"][0])
    assert max(abs(v) for v in m["peak_thrust_norm"]) > 1.0  # backstepping saturates
    sat = stack(records, "sat_steps").sum(axis=0) / (len(records) * spiral_cfg.inner_steps)
    np.testing.assert_allclose(m["saturated_fraction"], sat, rtol=1e-15)
    assert all(0.0 <= v <= 1.0 for v in m["saturated_fraction"])
    err = position_errors(records)
    assert m["final_position_error_m"] == err[-1] < 0.05
    assert m["rms_position_error_m"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
    assert m["rms_position_error_after_5s_m"] < m["rms_position_error_m"]
    violations = limit_violations(stack(records, "nu_cmd"), stack(records, "dnu_cmd"),
                                  spiral_cfg.limits)
    assert m["cmd_limit_violations"] == int(violations.sum())
    assert violations[0]  # the t = 0 jump to (-11.5, -12) m/s


def test_metrics_of_pid_have_no_command_figures(runs: dict[str, tuple[list, dict]]) -> None:
    _, m = runs["pid"]
    assert m["max_abs_nu_cmd"] is None
    assert m["max_abs_dnu_cmd"] is None
    assert m["cmd_limit_violations"] is None
    assert m["final_position_error_m"] > 0.1


def test_position_errors_ignore_heading(spiral_cfg: RunConfig) -> None:
    cfg = config.with_values(spiral_cfg, {"sim.duration": 0.3})
    records = Simulation(cfg, "backstepping").run()
    expected = [np.linalg.norm(r.eta[:3] - r.eta_d[:3]) for r in records]
    np.testing.assert_allclose(position_errors(records), expected, rtol=1e-15)
    assert stack(records, "eta").shape == (3, 4)


def test_metrics_need_records(spiral_cfg: RunConfig) -> None:
    with pytest.raises(ValueError, match="no records"):
        metrics([], spiral_cfg)
