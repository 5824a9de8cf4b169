"""The headless CLI end to end, as a user runs it: ``python -m uuv_dash run ...`` in a subprocess.

Exit codes (cli.py): 0 success, 2 bad input (one stderr line naming the field, no traceback),
3 diverged.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uuv_dash import cli, config
from uuv_dash.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]
# One row per control sample: time, pose, reference pose, velocity, command, force, the five
# normalised thrusts, the solver time and the step status.
DOCUMENTED_COLUMNS = [
    "t", "eta_x", "eta_y", "eta_z", "eta_psi", "eta_d_x", "eta_d_y", "eta_d_z", "eta_d_psi",
    "nu_u", "nu_v", "nu_w", "nu_r", "nu_cmd_u", "nu_cmd_v", "nu_cmd_w", "nu_cmd_r",
    "tau_X", "tau_Y", "tau_Z", "tau_N", "T1", "T2", "T3", "T4", "T5",
    "at_nu_limit_u", "at_nu_limit_v", "at_nu_limit_w", "at_nu_limit_r",
    "at_dnu_limit_u", "at_dnu_limit_v", "at_dnu_limit_w", "at_dnu_limit_r",
    "solve_time_ms", "status",
]
FLAGS = slice(DOCUMENTED_COLUMNS.index("at_nu_limit_u"), DOCUMENTED_COLUMNS.index("solve_time_ms"))


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uuv_dash", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600, check=False)


@pytest.fixture(scope="module")
def spiral_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("cli")
    proc = run_cli("run", "presets/spiral.json", "--controller", "backstepping",
                   "--json", str(out / "run.json"), "--csv", str(out / "sub" / "run.csv"),
                   "--set", "sim.duration=3")
    return {"proc": proc, "json": out / "run.json", "csv": out / "sub" / "run.csv"}


def test_run_succeeds_and_prints_the_table(spiral_run: dict[str, Any]) -> None:
    proc = spiral_run["proc"]
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    lines = proc.stdout.splitlines()
    assert lines[0] == "spiral: backstepping, 3.0 s simulated"
    table = {line.split()[0]: line.split()[1:] for line in lines[1:]}
    assert table["controller"] == ["backstepping"]
    assert table["duration_s"] == ["3.0000"]
    assert len(table["peak_thrust_norm"]) == 5
    assert table["max_abs_nu_cmd"][:2] == ["+11.500", "+12.000"]
    assert int(table["cmd_limit_violations"][0]) > 0


def test_json_has_config_and_metrics_and_reruns_the_same(spiral_run: dict[str, Any]) -> None:
    doc = json.loads(spiral_run["json"].read_text(encoding="utf-8"))
    assert set(doc) == {"config", "metrics"}
    cfg = config.loads(json.dumps(doc["config"]))
    expected = config.with_values(config.load(str(ROOT / "presets" / "spiral.json")),
                             {"sim.duration": 3.0, "controller": "backstepping"})
    assert cfg == expected
    m = doc["metrics"]
    assert m["controller"] == "backstepping" and m["duration_s"] == pytest.approx(3.0)
    assert m["max_abs_nu_cmd"][:2] == [11.5, 12.0]
    # the exported config re-runs to the same result in this process
    records = Simulation(cfg).run()
    assert m["final_position_error_m"] == float(
        np.linalg.norm(records[-1].eta[:3] - records[-1].eta_d[:3]))
    rows = list(csv.DictReader(spiral_run["csv"].open(encoding="utf-8")))
    last = rows[-1]
    np.testing.assert_array_equal([float(last[f"eta_{n}"]) for n in ("x", "y", "z", "psi")],
                                  records[-1].eta)  # CSV floats are written with repr: exact
    # the CSV's solver times (ms) are the ones the metrics summarise
    solve_ms = [float(r["solve_time_ms"]) for r in rows]
    assert max(solve_ms) == pytest.approx(m["solve_time_ms"]["max"], rel=1e-12)


def test_csv_has_one_row_per_control_sample(spiral_run: dict[str, Any]) -> None:
    with spiral_run["csv"].open(encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == DOCUMENTED_COLUMNS == list(cli.CSV_COLUMNS)
    body = rows[1:]
    assert len(body) == 30  # 3 s at T = 0.1 s
    np.testing.assert_allclose([float(r[0]) for r in body], 0.1 * np.arange(1, 31), atol=1e-12)
    for r in body:
        assert len(r) == len(DOCUMENTED_COLUMNS)
        assert r[-1] == "ok"
        assert all(math.isfinite(float(v)) for v in r[:-1])
        assert r[FLAGS] == ["0"] * 8  # backstepping has no limits to hold it
    first = dict(zip(DOCUMENTED_COLUMNS, body[0], strict=True))
    assert [float(first[f"nu_cmd_{n}"]) for n in "uvwr"] == [-11.5, -12.0, 0.1, 0.5]


def test_json_output_is_standard_json(spiral_run: dict[str, Any]) -> None:
    def reject(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    json.loads(spiral_run["json"].read_text(encoding="utf-8"), parse_constant=reject)


def test_pid_run_reports_no_command_metrics(tmp_path: Path) -> None:
    out = tmp_path / "pid.json"
    proc = run_cli("run", "presets/spiral.json", "--controller", "pid", "--json", str(out),
                   "--set", "sim.duration=1")
    assert proc.returncode == 0, proc.stderr
    assert "cmd_limit_violations           n/a" in proc.stdout
    assert json.loads(out.read_text())["metrics"]["max_abs_nu_cmd"] is None


def test_default_controller_mpc_smc_runs(tmp_path: Path) -> None:
    out = tmp_path / "mpc.csv"
    proc = run_cli("run", "presets/spiral.json", "--csv", str(out), "--set", "sim.duration=2")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("spiral: mpc-smc, 2.0 s simulated")
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert len(rows) == 20
    # no divergence, no solver fallback (the MPC's own behaviour is for test_mpc.py)
    assert not any(r["status"] == "diverged" or r["status"].startswith("fallback")
                   for r in rows)
    flags = {r[f"at_{k}_limit_{n}"] for r in rows for k in ("nu", "dnu") for n in "uvwr"}
    assert flags <= {"0", "1"}


def test_csv_flags_the_samples_held_at_the_rate_limit(tmp_path: Path) -> None:
    out = tmp_path / "tight.csv"
    proc = run_cli("run", "presets/spiral.json", "--csv", str(out), "--set", "sim.duration=2",
                   "--set", "limits.dnu_max=[0.05,0.05,0.05,0.05]",
                   "--set", "limits.dnu_min=[-0.05,-0.05,-0.05,-0.05]")
    assert proc.returncode == 0, proc.stderr
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    for n, (lo, hi) in zip("uvwr", [(-0.05, 0.05)] * 4, strict=True):
        cmd = np.array([float(r[f"nu_cmd_{n}"]) for r in rows])
        dnu = np.diff(np.concatenate([[0.0], cmd]))  # the spiral starts at rest
        at_limit = np.minimum(hi - dnu, dnu - lo) <= 1e-7
        assert [r[f"at_dnu_limit_{n}"] == "1" for r in rows] == at_limit.tolist(), n
    assert sum(r["at_dnu_limit_u"] == "1" for r in rows) >= 3  # the start is rate-limited


# ---------------------------------------------------------------------------------------------
# Bad input: exit 2, one line on stderr naming the field, no traceback
# ---------------------------------------------------------------------------------------------


def assert_one_line_error(proc: subprocess.CompletedProcess[str], *names: str) -> str:
    assert proc.returncode == cli.EXIT_BAD_INPUT, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    for name in names:
        assert name in lines[0]
    assert proc.stdout == ""  # nothing was simulated
    return lines[0]


def test_missing_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.json"
    line = assert_one_line_error(run_cli("run", str(missing)), str(missing))
    assert "No such file" in line


def test_malformed_json_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"mpc": {"np": 10,}}\n', encoding="utf-8")
    assert_one_line_error(run_cli("run", str(bad)), "bad.json", "malformed JSON", "line 1")


def test_invalid_field_in_file(tmp_path: Path) -> None:
    bad = tmp_path / "inconsistent.json"
    bad.write_text('{"mpc": {"np": 5, "nc": 6}}', encoding="utf-8")
    assert_one_line_error(run_cli("run", str(bad)), "mpc.nc", "6")


@pytest.mark.parametrize(("assignment", "names"), [
    ("vehicle.mass=-3", ("vehicle.mass", "-3")),
    ("mpc.np=true", ("mpc.np", "True")),
    ("limits.nu_max[0]=NaN", ("limits.nu_max[0]", "nan")),
    ("sim.inner_dt=0.03", ("sim.inner_dt", "0.03")),
    ("controller=lqr", ("controller", "lqr")),
])
def test_invalid_value_via_set(assignment: str, names: tuple[str, ...]) -> None:
    assert_one_line_error(run_cli("run", "presets/spiral.json", "--set", assignment), *names)


@pytest.mark.parametrize(("assignment", "name"), [
    ("mpc.foo=1", "mpc.foo"),
    ("nosuch.field=1", "nosuch"),
    ("limits.nu_max[9]=1", "limits.nu_max[9]"),
    ("mpc.np", "SECTION.FIELD=VALUE"),
])
def test_unknown_set_path(assignment: str, name: str) -> None:
    assert_one_line_error(run_cli("run", "presets/spiral.json", "--set", assignment), name)


def test_huge_integer_via_set_is_a_one_line_error() -> None:
    proc = run_cli("run", "presets/spiral.json", "--set", "vehicle.mass=1" + "0" * 400)
    assert_one_line_error(proc, "vehicle.mass")


def test_diverging_run_exits_3(tmp_path: Path) -> None:
    out = tmp_path / "div.csv"
    proc = run_cli("run", "presets/spiral.json", "--controller", "pid",
                   "--set", "pid.kp=[1e7, 1e7, 1e7, 1e7]", "--set", "thrusters.saturate=false",
                   "--set", "sim.inner_dt=0.1", "--csv", str(out))
    assert proc.returncode == cli.EXIT_DIVERGED
    assert "Traceback" not in proc.stderr
    assert proc.stderr.splitlines()[-1].startswith("error: the simulation diverged at t = ")
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert rows[-1]["status"] == "diverged"  # the records up to the blow-up are still written
