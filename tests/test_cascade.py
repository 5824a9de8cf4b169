"""The paper's central comparison, asserted with numbers: MPC-SMC against backstepping.

Both paper presets, 30 s each, real saturation limits (f_max = 127.5 N, saturation on).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.metrics import limit_violations, metrics, stack
from uuv_dash.sim import Simulation

PRESETS = Path(__file__).resolve().parent.parent / "presets"


@cache
def run(preset: str, controller: str) -> tuple[config.RunConfig, list, dict]:
    cfg = config.with_values(config.load(str(PRESETS / f"{preset}.json")),
                             {"controller": controller})
    records = Simulation(cfg).run()
    return cfg, records, metrics(records, cfg)


@pytest.mark.parametrize("preset", ["spiral", "polyline"])
def test_mpc_smc_respects_every_limit_on_every_step(preset: str) -> None:
    cfg, records, m = run(preset, "mpc-smc")
    assert m["cmd_limit_violations"] == 0
    nu, dnu = stack(records, "nu_cmd"), stack(records, "dnu_cmd")
    assert not limit_violations(nu, dnu, cfg.limits).any()
    assert np.all(nu <= np.array(cfg.limits.nu_max) + 1e-9)
    assert np.all(dnu >= np.array(cfg.limits.dnu_min) - 1e-9)
    assert m["solver_failures"] == 0


@pytest.mark.parametrize("preset", ["spiral", "polyline"])
def test_mpc_smc_thrust_stays_below_saturation(preset: str) -> None:
    _, records, m = run(preset, "mpc-smc")
    assert max(abs(v) for v in m["peak_thrust_norm"]) < 1.0
    assert m["saturated_fraction"] == [0.0] * 5
    assert np.abs(stack(records, "thrust")).max() < 1.0


@pytest.mark.parametrize("preset", ["spiral", "polyline"])
def test_mpc_smc_converges(preset: str) -> None:
    _, _, m = run(preset, "mpc-smc")
    assert m["rms_position_error_after_5s_m"] < 0.05
    assert m["final_position_error_m"] < 0.1


@pytest.mark.parametrize("preset", ["spiral", "polyline"])
def test_backstepping_violates_limits_and_saturates(preset: str) -> None:
    _, _, m = run(preset, "backstepping")
    assert m["cmd_limit_violations"] > 0
    over = [abs(v) > 1.0 for v in m["peak_thrust_norm"]]
    assert sum(over) >= 2  # "multiple maximum thrust values ... are more than 1"
    assert m["rms_position_error_after_5s_m"] < 0.05  # it still converges, on paper


def test_speed_jumps_mpc_versus_backstepping_on_the_spiral() -> None:
    cfg, _, mpc = run("spiral", "mpc-smc")
    _, _, bs = run("spiral", "backstepping")
    # The paper: backstepping's surge command jumps far past the vehicle's limits at t = 0;
    # MPC-SMC's increments never exceed Table 1.
    assert bs["max_abs_nu_cmd"][0] > cfg.limits.nu_max[0]
    assert bs["max_abs_dnu_cmd"][0] > 10 * cfg.limits.dnu_max[0]
    assert all(a <= b + 1e-9 for a, b in zip(mpc["max_abs_dnu_cmd"], cfg.limits.dnu_max,
                                             strict=True))


def test_polyline_yaw_rate_jump_at_heading_steps() -> None:
    cfg, records, _ = run("polyline", "backstepping")
    r_c = stack(records, "nu_cmd")[:, 3]
    t = stack(records, "t")
    at_step = (np.abs(t - 10.1) < 0.15) | (np.abs(t - 20.1) < 0.15)
    assert np.abs(r_c[at_step]).max() > cfg.limits.nu_max[3]
    _, records_mpc, _ = run("polyline", "mpc-smc")
    assert np.abs(stack(records_mpc, "nu_cmd")[:, 3]).max() <= cfg.limits.nu_max[3] + 1e-9


def test_mismatch_and_current_preset_stays_within_limits() -> None:
    _, _, m = run("spiral-current", "mpc-smc")
    assert m["cmd_limit_violations"] == 0
    assert m["final_position_error_m"] < 0.1
