"""The study commands with a vehicle of eight thrusters (the BlueROV2 Heavy on the 6-DOF plant):
sweep, tune, robust and reproduce run it with per-thruster metrics of length 8 and reports that
draw each thruster; calibrate, which fits the paper's FALCON, refuses it by name. Short runs."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest
from support import run_cli

from uuv_dash import config
from uuv_dash.presets import load_preset
from uuv_dash.studies import batch, sweep

ROV = "bluerov2-heavy-spiral"
SHORT = ["--set", "sim.duration=3"]


def _direct(sets: dict[str, Any]) -> dict[str, Any]:
    """The flat metrics of one run of the ROV preset with ``sets``, in this process."""
    cfg = config.with_values(load_preset(ROV), {"sim.duration": 3.0, **sets})
    got = batch.evaluate(config.dumps(cfg))
    flat: dict[str, Any] = {}
    sweep.flatten("", got["metrics"], flat)
    return flat


def test_sweep_rows_have_eight_thrusters_and_equal_single_runs(tmp_path: Path) -> None:
    out, table, page = tmp_path / "s.json", tmp_path / "s.csv", tmp_path / "s.html"
    code, _, err = run_cli(["sweep", ROV, *SHORT, "--vary", "smc.k[0]=[18,26]", "--workers", "1",
                            "--json", str(out), "--csv", str(table), "--html", str(page)])
    assert code == 0, err
    rows = json.loads(out.read_text())["rows"]
    assert [r["smc.k[0]"] for r in rows] == [18, 26] and all(r["status"] == "ok" for r in rows)
    for row in rows:
        assert f"peak_thrust_norm[{7}]" in row and "peak_thrust_norm[8]" not in row
        assert "saturated_fraction[7]" in row and "max_abs_pitch_rad" in row
        single = _direct({"smc.k[0]": row["smc.k[0]"]})
        for key, value in single.items():
            assert row[key] == value, key  # bit for bit: the same config, the same run
    assert rows[0]["peak_thrust_norm[0]"] != rows[1]["peak_thrust_norm[0]"]  # the runs differ
    header = next(csv.reader(table.open(encoding="utf-8")))
    assert sum(h.startswith("peak_thrust_norm[") for h in header) == 8
    assert "<title>Sweep of bluerov2-heavy-spiral</title>" in page.read_text()


def test_tune_on_both_rov_presets_scores_all_eight_thrusters(tmp_path: Path) -> None:
    out = tmp_path / "t"
    code, stdout, err = run_cli([
        "tune", f"{ROV},bluerov2-heavy-polyline", *SHORT, "--params", "smc.k", "--trials", "3",
        "--workers", "1", "--seed", "2", "--out", str(out)])
    assert code == 0, err
    doc = json.loads((out / "pareto.json").read_text())
    assert doc["pareto"] and "defaults" in stdout
    for entry in doc["pareto"]:
        for name in (ROV, "bluerov2-heavy-polyline"):
            m = entry["metrics"][name]
            assert len(m["peak_thrust_norm"]) == 8 and len(m["saturated_fraction"]) == 8
            assert max(abs(v) for v in m["peak_thrust_norm"]) <= 1.0  # the constraint held
            saved = config.load(str(out / entry["configs"][name]))
            assert len(saved.units) == 8 and saved.plant.model == "6dof"
            assert list(saved.smc.k) == [entry["params"][f"smc.k[{i}]"] for i in range(4)]
            again = batch.evaluate(config.dumps(saved))["metrics"]
            assert again == m  # the saved config re-runs to the study's metrics
        # the second objective is the largest |thrust| of the eight, on the worse preset
        assert entry["values"][1] == max(max(abs(v) for v in entry["metrics"][n]
                                             ["peak_thrust_norm"])
                                         for n in (ROV, "bluerov2-heavy-polyline"))
    assert (out / "report.html").read_text().startswith("<!doctype html>")


def test_robust_check_reports_the_rov(tmp_path: Path) -> None:
    out = tmp_path / "r"
    code, _, err = run_cli(["robust", ROV, *SHORT, "--sample",
                            "disturbance.mass_mismatch=-0.2:0.2", "--samples", "3",
                            "--workers", "1", "--out", str(out)])
    assert code in (0, 1), err  # 1: the check ran and some run failed a criterion
    rows = list(csv.DictReader((out / "runs.csv").open(encoding="utf-8")))
    assert len(rows) == 3 and all(r["status"] == "ok" for r in rows)
    assert "peak_thrust_norm[7]" in rows[0] and "peak_thrust_norm[8]" not in rows[0]
    assert "Wilson interval" in (out / "report.html").read_text()


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, Path]:
    out = tmp_path_factory.mktemp("rep")
    code, stdout, err = run_cli(["reproduce", "--quick", "--out", str(out), "--presets",
                                 f"{ROV},bluerov2-heavy-polyline"])
    assert code in (0, 1), err  # 1: ran, and some claim of the paper fails on this vehicle
    return code, stdout, out


def test_reproduce_runs_another_vehicle_with_a_column_per_thruster(
        reproduction: tuple[int, str, Path]) -> None:
    code, text, out = reproduction
    assert "Table 2" in text and "Table 3" in text and "       T8" in text
    assert "the paper's values are the FALCON's five" in text
    assert "-3.921" not in text  # the paper's FALCON values are not set beside the ROV's
    assert "of 8 thrusters above 1" in text
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["presets"] == {"spiral": ROV, "polyline": "bluerov2-heavy-polyline"}
    assert len(doc["metrics"]) == 6
    for m in doc["metrics"].values():
        assert len(m["peak_thrust_norm"]) == 8 and len(m["peak_thrust_norm_first_5s"]) == 8
    assert code == (0 if all(c["passed"] for c in doc["claims"]) else 1)
    for scenario in ("spiral", "polyline"):
        header = (out / f"{scenario}-mpc-smc.csv").read_text().splitlines()[0].split(",")
        assert "T8" in header and "eta_theta" in header
    page = (out / "report.html").read_text()
    assert "bluerov2-heavy (8 thrusters, 6dof plant)" in page
    assert page.count('"text":"T8"') == 2  # a thrust subplot for T8 in each scenario


def test_reproduce_presets_needs_two(tmp_path: Path) -> None:
    code, _, err = run_cli(["reproduce", "--quick", "--out", str(tmp_path / "x"),
                            "--presets", ROV])
    assert code == 2 and err.startswith("error: --presets")
    assert not (tmp_path / "x").exists()


def test_calibrate_refuses_a_start_of_another_vehicle_naming_its_thrusters() -> None:
    code, _, err = run_cli(["calibrate", "--trials", "1", "--start",
                            str(Path(__file__).parents[1] / "presets" / f"{ROV}.json")])
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "thrusters.units" in lines[0] and "8 thrusters" in lines[0]
