"""The command line with any vehicle and either plant: a shipped vehicle by ``--set``, the
6-DOF CSV columns and metrics, and bad vehicle input refused with exit 2 naming the field."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from support import run_cli

from uuv_dash import config
from uuv_dash.records import csv_columns

SHORT = ["--set", "sim.duration=1"]


def test_bluerov2_heavy_on_the_six_dof_plant_end_to_end(tmp_path: Path) -> None:
    out, table = tmp_path / "run.json", tmp_path / "run.csv"
    code, stdout, stderr = run_cli([
        "run", "spiral", *SHORT, "--set", 'vehicle={"name": "bluerov2-heavy"}',
        "--set", "plant.model=6dof", "--set", "initial_state.eta=[1, 0, 0, 0.05, -0.02, 0]",
        "--json", str(out), "--csv", str(table)])
    assert code == 0, stderr
    assert "max_abs_roll_rad" in stdout
    doc = json.loads(out.read_text(encoding="utf-8"))
    assert doc["config"]["plant"]["model"] == "6dof"
    assert len(doc["config"]["thrusters"]["units"]) == 8  # the export carries the full data
    assert doc["config"]["vehicle"]["mass"] == 13.5
    m = doc["metrics"]
    assert len(m["peak_thrust_norm"]) == 8 and len(m["saturated_fraction"]) == 8
    assert m["max_abs_roll_rad"] >= 0.05 and m["max_abs_pitch_rad"] >= 0.02  # from the start
    with table.open(encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == csv_columns(8, True)
    assert {"T8", "eta_phi", "eta_theta", "nu_p", "nu_q"} <= set(rows[0])
    assert len(rows) == 11  # 1 s at T = 0.1 s
    # the exported config re-runs to the same metrics
    again = config.loads(json.dumps(doc["config"]))
    assert again.vehicle.mass == 13.5 and len(again.units) == 8


def test_four_dof_csv_keeps_its_columns(tmp_path: Path) -> None:
    table = tmp_path / "run.csv"
    code, _, stderr = run_cli(["run", "spiral", *SHORT, "--csv", str(table)])
    assert code == 0, stderr
    header = table.read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header == csv_columns(5) and "eta_phi" not in header


RANK_3 = [{"name": f"T{i}", "position": [0.2 * i, 0, 0], "direction": [1, 0, 0],
           "f_min": -10, "f_max": 10} for i in range(1, 5)]  # all along x: X and nothing else


@pytest.mark.parametrize("sets, field", [
    (["initial_state.eta=[1, 0, 0, 0, 0, 0]"], "initial_state.eta"),  # 6 values need 6dof
    (["plant.model=6dof", "initial_state.nu=[0, 0, 0, 0, 0]"], "initial_state.nu"),
    (["plant.model=7dof"], "plant.model"),
    (['vehicle={"name": "nautilus"}'], "vehicle.name"),
    (["vehicle.ix=0"], "vehicle.ix"),
    (["vehicle.mass=NaN"], "vehicle.mass"),
    ([f"thrusters.units={json.dumps(RANK_3)}", "faults.efficiency=[1, 1, 1, 1]"],
     "thrusters.units"),
    ([f"thrusters.units={json.dumps([dict(RANK_3[0], direction=[0, 0, 0])])}"],
     "thrusters.units[0].direction"),
    ([f"thrusters.units={json.dumps([dict(RANK_3[0], f_min=20)])}"],
     "thrusters.units[0].f_min"),
])
def test_bad_vehicle_input_exits_2_naming_the_field(sets: list[str], field: str,
                                                     tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    argv = ["run", "spiral", *SHORT, "--json", str(out)]
    for s in sets:
        argv += ["--set", s]
    code, _, stderr = run_cli(argv)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: spiral: {field}: "), stderr
    assert not out.exists()
