"""``python -m uuv_dash sweep``: rows equal individual runs, bad input exits 2 before any work,
Ctrl-C leaves valid partial files, failing runs are rows, the sampling plan is seeded."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from support import extra, foreground_sigint, poll, run_cli

from uuv_dash import config
from uuv_dash.studies import command, space, sweep

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uuv_dash", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout, check=False)


def _run_metrics(tmp_path: Path, sets: list[str]) -> dict[str, Any]:
    """``python -m uuv_dash run`` of the spiral with ``--set`` assignments: flat metrics."""
    out = tmp_path / "run.json"
    args = ["run", "presets/spiral.json", "--json", str(out)]
    for s in sets:
        args += ["--set", s]
    proc = cli(*args)
    assert proc.returncode == 0, proc.stderr
    flat: dict[str, Any] = {}
    sweep.flatten("", json.loads(out.read_text())["metrics"], flat)
    return flat


def test_sweep_rows_equal_individual_runs(tmp_path: Path) -> None:
    csv_out, json_out = tmp_path / "s.csv", tmp_path / "s.json"
    proc = cli("sweep", "spiral", "--vary", "mpc.np=[5,20]",
               "--vary", 'smc.command_hold=["ramp","step"]', "--workers", "2",
               "--csv", str(csv_out), "--json", str(json_out), "--html", str(tmp_path / "s.html"))
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(json_out.read_text())
    assert doc["complete"] and doc["runs"] == 4 and doc["fields"] == ["mpc.np",
                                                                       "smc.command_hold"]
    rows = doc["rows"]
    assert [(r["mpc.np"], r["smc.command_hold"]) for r in rows] == [
        (5, "ramp"), (5, "step"), (20, "ramp"), (20, "step")]
    csv_rows = list(csv.DictReader(csv_out.open(encoding="utf-8")))
    for row, crow in zip(rows, csv_rows, strict=True):
        assert row["status"] == "ok"
        single = _run_metrics(tmp_path, [f"mpc.np={row['mpc.np']}",
                                         f"smc.command_hold={row['smc.command_hold']}"])
        for key, value in single.items():
            if key.startswith("solve_time_ms"):
                assert key in row  # wall-clock: reported, not comparable
                continue
            assert row[key] == value, key  # bitwise: JSON floats round-trip exactly
            if isinstance(value, float):
                assert float(crow[key]) == value, key  # and so do the CSV's repr() cells
    assert len({r["rms_position_error_after_5s_m"] for r in rows}) == 4  # the runs differ
    page = (tmp_path / "s.html").read_text()
    assert page.startswith("<!doctype html>") and "<title>Sweep of spiral</title>" in page


@pytest.mark.parametrize(("args", "names"), [
    (["--vary", "mpc.zz=[1,2]"], "mpc.zz"),
    (["--vary", "nosuch.np=[1]"], "nosuch"),
    (["--vary", "mpc.np=[5,500]"], "mpc.np"),  # the schema refuses 500, checked before any run
    (["--vary", "mpc.nc=[5,50]"], "mpc.nc"),  # a cross-field check (nc <= np) at one point
    (["--vary", "mpc.np=[]"], "mpc.np"),
    (["--vary", "mpc.np=5"], "mpc.np"),
    (["--vary", "mpc.q=[[1,1,1]]"], "mpc.q"),
    (["--sample", "disturbance.mass_mismatch=0.2:-0.2", "--samples", "4"],
     "disturbance.mass_mismatch"),
    (["--sample", "disturbance.mass_mismatch=0.1:0.1", "--samples", "4"],
     "disturbance.mass_mismatch"),
    (["--sample", "disturbance.mass_mismatch=-0.95:0.2", "--samples", "40"],
     "disturbance.mass_mismatch"),
    (["--sample", "mpc.q=0:10:log", "--samples", "4"], "mpc.q"),
    (["--sample", "mpc.q=a:b", "--samples", "4"], "mpc.q"),
    (["--sample", "smc.command_hold=0:1", "--samples", "4"], "smc.command_hold"),
    (["--sample", "disturbance.mass_mismatch=-0.2:0.2"], "--samples"),
    (["--set", "mpc.np=0", "--vary", "mpc.nc=[1]"], "mpc.np"),
    ([], "--vary"),
    (["--vary", "mpc.np=[5]", "--workers", "0"], "--workers"),
])
def test_bad_input_exits_2_naming_the_field_and_writes_nothing(
        tmp_path: Path, args: list[str], names: str) -> None:
    outs = [tmp_path / "o.csv", tmp_path / "o.json", tmp_path / "o.html"]
    code, out, err = run_cli(["sweep", "spiral", *args, "--csv", str(outs[0]),
                              "--json", str(outs[1]), "--html", str(outs[2])])
    assert code == command.EXIT_BAD_INPUT, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and names in lines[0], err
    assert not any(p.exists() for p in outs)


def test_unknown_preset_exits_2() -> None:
    code, _, err = run_cli(["sweep", "no-such-preset", "--vary", "mpc.np=[5]"])
    assert code == 2 and "no-such-preset" in err and "spiral" in err


def test_ctrl_c_mid_sweep_writes_the_finished_rows(tmp_path: Path) -> None:
    csv_out, json_out, log = tmp_path / "p.csv", tmp_path / "p.json", tmp_path / "err.txt"
    n = 3000  # far more runs than can finish before the signal, on any machine
    with log.open("w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "uuv_dash", "sweep", "spiral", "--set", "sim.duration=60",
             "--vary", f"smc.k[0]={json.dumps([50.0 + 0.01 * i for i in range(n)])}",
             "--workers", "1", "--csv", str(csv_out), "--json", str(json_out)],
            cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=err, text=True,
            preexec_fn=foreground_sigint)
        try:
            poll("the first finished run", lambda: f"1/{n}" in log.read_text(), timeout=180)
            proc.send_signal(signal.SIGINT)
            out, _ = proc.communicate(timeout=600)  # a hang guard
        finally:
            proc.kill()
    assert proc.returncode == command.EXIT_INTERRUPTED, log.read_text()
    assert "Traceback" not in log.read_text()
    assert "(interrupted)" in out
    rows = list(csv.DictReader(csv_out.open(encoding="utf-8")))
    assert 1 <= len(rows) < n
    assert all(r["status"] == "ok" and math.isfinite(float(r["rms_position_error_m"]))
               for r in rows)
    doc = json.loads(json_out.read_text())
    assert doc["complete"] is False and len(doc["rows"]) == len(rows)
    assert [r["run"] for r in doc["rows"]] == sorted(r["run"] for r in doc["rows"])


def test_a_diverging_run_is_a_row_not_a_crash(tmp_path: Path) -> None:
    out = tmp_path / "d.json"
    proc = cli("sweep", "spiral", "--controller", "pid", "--set", "thrusters.saturate=false",
               "--set", "sim.inner_dt=0.1", "--set", "sim.duration=5", "--workers", "1",
               "--vary", "pid.kp=[[100,100,100,100],[1e7,1e7,1e7,1e7]]", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text())["rows"]
    assert [r["status"] for r in rows] == ["ok", "diverged"]
    assert "1 not ok" in proc.stdout


def test_sample_plan_is_a_seeded_latin_hypercube(spiral_cfg: config.RunConfig) -> None:
    ranges = (space.parse_range("disturbance.mass_mismatch=-0.2:0.2")
              + space.parse_range("mpc.q=0.1:10:log"))
    assert [r.field for r in ranges] == ["disturbance.mass_mismatch"] + [
        f"mpc.q[{i}]" for i in range(4)]
    p = sweep.plan(spiral_cfg, [("mpc.np", [5, 10])], ranges, samples=8, seed=3)
    again = sweep.plan(spiral_cfg, [("mpc.np", [5, 10])], ranges, samples=8, seed=3)
    other = sweep.plan(spiral_cfg, [("mpc.np", [5, 10])], ranges, samples=8, seed=4)
    assert p.points == again.points and p.points != other.points
    assert len(p.jobs) == 16  # every sample at every grid point
    draws = [pt["disturbance.mass_mismatch"] for pt in p.points[:8]]
    # Latin hypercube: exactly one draw in each eighth of the interval
    assert sorted(int((d + 0.2) / 0.4 * 8) for d in draws) == list(range(8))
    logq = [math.log10(pt["mpc.q[2]"]) for pt in p.points[:8]]
    assert sorted(int((v + 1) / 2 * 8) for v in logq) == list(range(8))  # uniform in log
    cfg = config.loads(p.jobs[3].config_json)
    assert cfg.mpc.np == 5 and cfg.mpc.q[2] == p.points[3]["mpc.q[2]"]


def test_sample_of_an_integer_field_gives_integers(spiral_cfg: config.RunConfig) -> None:
    p = sweep.plan(spiral_cfg, (), space.parse_range("mpc.np=5:30"), samples=6, seed=0)
    values = [pt["mpc.np"] for pt in p.points]
    assert all(isinstance(v, int) and 5 <= v <= 30 for v in values)
    assert [config.loads(j.config_json).mpc.np for j in p.jobs] == values


def test_html_layout_follows_the_number_of_fields() -> None:
    from uuv_dash.studies.report_tune import sweep_figures

    def rows(fields: list[str]) -> list[dict[str, Any]]:
        return [{"run": i, **{f: float(i % (k + 2)) for k, f in enumerate(fields)},
                 "status": "ok", "error": None, "rms_position_error_m": 0.1 * i,
                 "peak_thrust_norm[0]": -0.5, "peak_thrust_norm[1]": 0.2 * i}
                for i in range(6)]

    def kinds(fields: list[str]) -> set[str]:
        return {t.type for _, fig in sweep_figures(rows(fields), fields) for t in fig.data}

    assert kinds(["a"]) == {"scatter"}
    assert kinds(["a", "b"]) == {"heatmap"}
    assert kinds(["a", "b", "c"]) == {"parcoords"}
    (heading, fig), = sweep_figures(rows(["a"]), ["a"])
    assert heading == "Metrics against a"
    assert list(fig.data[0].y) == [0.1 * i for i in range(6)]  # rms_position_error_m
    assert list(fig.data[1].y) == [max(0.5, 0.2 * i) for i in range(6)]  # largest |thrust|


def _comparable(row: dict[str, Any]) -> dict[str, Any]:
    """A row without what the wall clock measured."""
    return {k: v for k, v in row.items() if not k.startswith("solve_time_ms") and k != "wall_s"}


def test_local_1_local_2_and_dask_give_identical_rows(tmp_path: Path) -> None:
    extra("distributed")
    docs = []
    for name, engine in (("l1", ["--workers", "1"]), ("l2", ["--workers", "2"]),
                         ("dask", ["--engine", "dask", "--workers", "2"])):
        out = tmp_path / f"{name}.json"
        proc = cli("sweep", "spiral", "--sample", "smc.lam=0.5:2:log", "--samples", "5",
                   "--seed", "2", *engine, "--json", str(out))
        assert proc.returncode == 0, proc.stderr
        docs.append([_comparable(r) for r in json.loads(out.read_text())["rows"]])
    assert len(docs[0]) == 5 and all(r["status"] == "ok" for r in docs[0])
    assert docs[0] == docs[1] == docs[2]
