"""``python -m uuv_dash reproduce`` end to end: tables, claims, report with every figure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from uuv_dash.paper.report import FIGURES
from uuv_dash.paper.reproduce import PAPER_TABLES, SCENARIOS

ROOT = Path(__file__).resolve().parent.parent


def test_reproduce_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    proc = subprocess.run([sys.executable, "-m", "uuv_dash", "reproduce", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    assert "Table 2" in text and "Table 3" in text
    assert "-3.921" in text and "0.968" in text  # the paper's values printed beside ours
    assert "FAIL" not in text and text.count("PASS") >= 10

    html = (out / "report.html").read_text()
    for scenario in SCENARIOS:
        for key, _ in FIGURES:
            assert f'id="fig-{scenario}-{key}"' in html
    assert "Plotly.newPlot" in html and '<script src="http' not in html  # self-contained

    doc = json.loads((out / "metrics.json").read_text())
    assert all(c["passed"] for c in doc["claims"])
    assert set(doc["metrics"]) == {f"{s}/{c}" for s in SCENARIOS
                                   for c in ("mpc-smc", "backstepping", "pid")}
    assert doc["paper_tables"]["spiral"]["mpc-smc"] == list(PAPER_TABLES["spiral"]["mpc-smc"])
    for s in SCENARIOS:
        lines = (out / f"{s}-mpc-smc.csv").read_text().splitlines()
        assert len(lines) == 1 + 300  # header + one row per 0.1 s control sample over 30 s
