"""House rules that can be checked: the core never imports the UI stack, and ruff is clean."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from support import extra

ROOT = Path(__file__).resolve().parent.parent
CORE = ("config", "vehicle", "allocation", "reference", "mpc", "smc", "baselines", "period",
        "sim", "metrics", "cli", "files", "paper.reproduce", "studies.batch", "studies.sweep",
        "studies.tune", "paper.calibrate")


def test_core_imports_neither_viser_nor_plotly() -> None:
    code = ("import sys\n"
            + "".join(f"import uuv_dash.{m}\n" for m in CORE)
            + "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('viser', 'plotly'))\n"
            + "print(','.join(bad))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


def test_ruff_clean() -> None:
    extra("ruff")  # this interpreter's ruff (the test extra), not whichever is on PATH
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
