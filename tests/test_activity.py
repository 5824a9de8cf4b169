"""Constraint activity over the whole MPC plan, against hand-built plans and the MPC's own flags."""

from __future__ import annotations

import numpy as np

from uuv_dash import config
from uuv_dash.activity import ACTIVE_TOL, AT_LOWER, AT_UPPER, ROW_LABELS, plan_activity
from uuv_dash.mpc import KinematicMpc
from uuv_dash.reference import make_reference


def test_hand_built_plan() -> None:
    # Nc = 3; u climbs at its rate limit until the absolute bound, r falls at its rate limit
    dmin, dmax = np.array([-0.5, -0.25, -0.25, -0.25]), np.array([0.5, 0.25, 0.25, 0.25])
    plan = np.array([[0.5, 0.0, 0.1, -0.25],
                     [0.5, 0.0, 0.0, -0.25],
                     [0.2, 0.0, 0.0, 0.0]])
    # bounds of nu_c(k) - nu_prev: u may gain at most 1.2, w may lose at most 0.1 by step 1
    h_u = np.tile([1.2, 1.0, 1.0, 1.0], 3)
    h_l = np.tile([-1.0, -1.0, -1.0, -1.0], 3)
    h_l[4 * 1 + 2] = h_l[4 * 2 + 2] = 0.1  # w: nu_c(1), nu_c(2) - nu_prev >= 0.1
    out = plan_activity(plan, h_l, h_u, dmin, dmax, ACTIVE_TOL)
    assert out.dtype == np.int8 and out.shape == (8, 3)
    expected = np.zeros((8, 3), dtype=np.int8)
    expected[0, 2] = AT_UPPER  # u: 0.5 + 0.5 + 0.2 = 1.2 reaches the upper bound at step 2
    expected[2, 1] = expected[2, 2] = AT_LOWER  # w sits at its lower bound from step 1
    expected[4, 0] = expected[4, 1] = AT_UPPER  # du at +0.5
    expected[7, 0] = expected[7, 1] = AT_LOWER  # dr at -0.25
    np.testing.assert_array_equal(out, expected)
    assert ROW_LABELS == ("u limit", "v limit", "w limit", "r limit",
                          "du rate", "dv rate", "dw rate", "dr rate")


def test_within_tolerance_counts_as_active() -> None:
    dmin, dmax = -np.ones(4), np.ones(4)
    plan = np.array([[1.0 - 5e-8, -1.0 + 2e-7, 0.0, 0.0]])
    out = plan_activity(plan, -10 * np.ones(4), 10 * np.ones(4), dmin, dmax, ACTIVE_TOL)
    assert out[4:, 0].tolist() == [AT_UPPER, 0, 0, 0]


def test_matches_the_mpc_flags_over_the_whole_plan(spiral_cfg: config.RunConfig) -> None:
    # tight rate limits (du, dv, ... in +-0.05): the plan rides its bounds over several steps
    cfg = config.with_values(spiral_cfg, {"limits.dnu_min": [-0.05] * 4,
                                          "limits.dnu_max": [0.05] * 4,
                                          "limits.nu_max[0]": 0.3})
    mpc = KinematicMpc(cfg.mpc, cfg.limits)
    reference = make_reference(cfg.reference)
    eta, nu_prev = np.array(cfg.initial_state.eta), np.zeros(4)
    active_cells = 0
    for k in range(40):
        res = mpc.step(k * cfg.mpc.sample_time, eta, nu_prev, reference)
        assert res.status == "solved"
        out = plan_activity(np.asarray(res.plan_dnu), mpc._h_l, mpc._h_u,
                            np.asarray(cfg.limits.dnu_min), np.asarray(cfg.limits.dnu_max),
                            ACTIVE_TOL)
        np.testing.assert_array_equal(out[:4] != 0, np.asarray(res.active_nu).T)
        np.testing.assert_array_equal(out[4:] != 0, np.asarray(res.active_dnu).T)
        # the sign says which side: an upper-bound increment is the largest allowed one
        plan = np.asarray(res.plan_dnu).T
        assert np.all(plan[out[4:] == AT_UPPER] > 0.05 - 1e-6)
        assert np.all(plan[out[4:] == AT_LOWER] < -0.05 + 1e-6)
        active_cells += int(np.count_nonzero(out))
        # a crude plant: the command is followed exactly for one period
        nu_prev = np.asarray(res.nu_cmd)
        eta = np.asarray(res.predicted_eta)[1]
    assert active_cells > 0


def test_the_mpc_result_and_the_step_record_carry_the_plan_activity(
        spiral_cfg: config.RunConfig) -> None:
    from uuv_dash.sim import Simulation

    cfg = config.with_values(spiral_cfg, {"limits.dnu_min": [-0.05] * 4,
                                          "limits.dnu_max": [0.05] * 4})
    sim = Simulation(cfg)
    recs = [sim.step() for _ in range(20)]
    for rec in recs:
        assert rec.activity.shape == (8, cfg.mpc.nc) and rec.activity.dtype == np.int8
        # the first column is the record's own first-step flags
        np.testing.assert_array_equal(rec.activity[:, 0].reshape(2, 4) != 0, rec.limits_active)
    assert any(np.count_nonzero(r.activity[4:]) for r in recs)
    assert Simulation(cfg, "backstepping").step().activity is None
