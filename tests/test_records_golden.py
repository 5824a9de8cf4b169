"""Records and metrics bit for bit those of the code before the records moved into arrays.

``tests/data/records_golden.json`` holds, per run, one digest per record field and the metrics
as written by ``8542589`` (``tests/records_golden.py`` says how): every shipped and calibrated
preset with every controller, noise, the qp and scaled allocations, held commands, two runs
cut short by divergence, and step-by-step runs with live config changes between steps (hot
gains, a new T, a new horizon, a new reference, noise switched on, a finer inner step, a reset
and a restart) as the dashboard's runner applies them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from records_golden import digest, machine, run

from uuv_dash import config
from uuv_dash.metrics import metrics, stack
from uuv_dash.presets import load_preset
from uuv_dash.records import record_arrays
from uuv_dash.sim import Simulation

GOLDEN = json.loads((Path(__file__).parent / "data" / "records_golden.json").read_text())
MACHINE = GOLDEN.pop("_machine")


@pytest.fixture(scope="module")
def same_machine() -> None:
    if machine() != MACHINE:
        pytest.skip("the golden digests were recorded on a machine whose BLAS, numpy or PIQP "
                    "round differently (tests/records_golden.py: machine)")


def test_the_golden_covers_every_kind_of_run() -> None:
    names = set(GOLDEN)
    assert len(names) == 69
    assert {GOLDEN[n]["status"] for n in names if "status" in GOLDEN[n]} >= {
        "ok", "solved", "diverged"}
    assert sum(GOLDEN[n].get("status") == "diverged" for n in names) >= 3
    assert sum(n.startswith("live/") for n in names) == 9


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_records_and_metrics_equal_the_golden(same_machine: None, name: str) -> None:
    want = GOLDEN[name]
    got = run(config.loads(want["config"]), want["controller"], want["kind"])
    assert got.get("error") == want.get("error")
    if "error" in want:
        return
    assert (got["n"], got["status"]) == (want["n"], want["status"])
    bad = [f for f in want["fields"] if got["fields"].get(f) != want["fields"][f]]
    assert not bad, f"record fields differ: {bad}"
    assert set(got["fields"]) == set(want["fields"])
    assert got["metrics"] == want["metrics"]


@pytest.mark.parametrize("controller", ["mpc-smc", "backstepping", "pid"])
def test_the_runs_columns_are_the_records_stacked(controller: str) -> None:
    """``Records.column`` (what the metrics read) against the records themselves, and the
    metrics of the records as a plain list (the dashboard's preview) against those of the run."""
    cfg = load_preset("spiral")
    records = Simulation(cfg, controller).run(3.0)
    plain = list(records)
    for name in ("t", "eta", "nu", "eta_d", "nu_d", "nu_cmd", "dnu_cmd", "tau", "thrust",
                 "sat_steps", "s", "tau_est", "tau_delivered", "tau_error_sq",
                 "thrust_delivered", "efficiency", "solve_time_s"):
        a, b = stack(records, name), stack(plain, name)
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert metrics(records, cfg, controller) == metrics(plain, cfg, controller)
    arrays, by_record = record_arrays(records), record_arrays(plain)
    assert arrays.keys() == by_record.keys()
    for key, value in arrays.items():
        np.testing.assert_array_equal(value, by_record[key], err_msg=key)
    assert digest(plain, cfg, controller) == digest(records, cfg, controller)


def test_a_step_and_a_run_give_the_same_records() -> None:
    cfg = load_preset("polyline")
    stepped = Simulation(cfg)
    one = [stepped.step() for _ in range(40)]
    whole = Simulation(cfg).run(4.0)
    assert digest(one, cfg, None)["fields"] == digest(list(whole), cfg, None)["fields"]
    # a record built from the log owns views of its row: a later period leaves it alone
    eta = one[0].eta.copy()
    stepped.step()
    np.testing.assert_array_equal(one[0].eta, eta)
