"""``sweep --record DIR`` and ``tune --record``: a recording per run or saved config, which
reads back to the config that was run and the metrics the study measured."""

from __future__ import annotations

import json
from pathlib import Path

from support import run_cli

from uuv_dash.recording.reader import read_recording


def test_sweep_records_every_run(tmp_path: Path) -> None:
    code, _, err = run_cli(["sweep", "spiral", "--vary", "mpc.np=[5,12]", "--set",
                            "sim.duration=1", "--workers", "1", "--json",
                            str(tmp_path / "rows.json"), "--record", str(tmp_path / "rec")])
    assert code == 0, err
    rows = json.loads((tmp_path / "rows.json").read_text())["rows"]
    files = sorted((tmp_path / "rec").glob("*.mcap"))
    assert [f.name for f in files] == ["run-0000.mcap", "run-0001.mcap"]
    for f, row in zip(files, rows, strict=True):
        rec = read_recording(f)
        assert rec.config["mpc"]["np"] == row["mpc.np"]
        assert len(rec) == 10  # 1 s at T = 0.1 s
        assert rec.metrics["rms_position_error_m"] == row["rms_position_error_m"]


def test_tune_records_each_saved_config(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    code, _, err = run_cli(["tune", "spiral", "--trials", "2", "--workers", "1", "--set",
                            "sim.duration=1", "--out", str(out), "--record"])
    assert code == 0, err
    pareto = json.loads((out / "pareto.json").read_text())["pareto"]
    assert pareto
    for trial in pareto:
        name = trial["configs"]["spiral"]
        rec = read_recording((out / name).with_suffix(".mcap"))
        assert rec.config == json.loads((out / name).read_text())
        assert len(rec) == 10
        # the metrics the study measured (it keeps no solver times; the recording does)
        want = trial["metrics"]["spiral"]
        got = {k: v for k, v in rec.metrics.items() if k != "solve_time_ms"}
        assert got == {k: v for k, v in want.items() if k != "solve_time_ms"}
        assert rec.metrics["solve_time_ms"]["max"] > 0
    assert sorted(p.name for p in out.glob("*.mcap")) == sorted(
        (out / t["configs"]["spiral"]).with_suffix(".mcap").name for t in pareto)
