"""The package works outside the checkout: a wheel built from the sources, installed into a
fresh virtual environment, runs the command line and serves the dashboard from another folder.

The venv sees the machine's site-packages (numpy, piqp, viser, ... are not downloaded again),
the wheel is installed with ``--no-deps``, and ``PYTHONPATH`` is cleared, so the only
``uuv_dash`` the commands can import is the installed one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "uuv_dash", "presets")


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str], Path]:
    """(the venv's python, its environment, a work folder outside the checkout)."""
    base = tmp_path_factory.mktemp("packaging")
    src = base / "src"
    src.mkdir()
    for name in SOURCES:  # a clean copy: the build writes build/ and *.egg-info beside it
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(ROOT / name, src / name)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "UUV_DASH_PLUGINS")}
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                            str(base / "dist"), str(src)], cwd=base, env=env,
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = (base / "dist").glob("uuv_dash-*.whl")
    venv = base / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)],
                   check=True, timeout=300)
    python = venv / "bin" / "python"
    install = subprocess.run([str(python), "-m", "pip", "install", "--no-deps", "-q",
                              str(wheel)], env=env, capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stdout + install.stderr
    work = base / "elsewhere"
    work.mkdir()
    return python, env, work


def run(installed: tuple[Path, dict[str, str], Path], *args: str
        ) -> subprocess.CompletedProcess[str]:
    python, env, work = installed
    return subprocess.run([str(python), *args], cwd=work, env=env, capture_output=True,
                          text=True, timeout=600)


def test_the_installed_package_is_the_one_imported(installed) -> None:
    proc = run(installed, "-c", "import uuv_dash, uuv_dash.presets as p; "
                                "print(uuv_dash.__file__); print(p.preset_names())")
    assert proc.returncode == 0, proc.stderr
    where, names = proc.stdout.splitlines()
    assert "site-packages" in where and str(ROOT) not in where
    assert names == str(sorted(p.stem for p in (ROOT / "presets").glob("*.json")))


def test_run_a_shipped_preset_by_name(installed) -> None:
    proc = run(installed, "-m", "uuv_dash", "run", "spiral", "--json", "out.json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((installed[2] / "out.json").read_text())
    assert doc["config"]["name"] and doc["metrics"]["duration_s"] == pytest.approx(30.0)
    assert doc["metrics"]["rms_position_error_after_5s_m"] < 0.05


def test_reproduce(installed) -> None:
    proc = run(installed, "-m", "uuv_dash", "reproduce", "--out", "repro")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr
    out = installed[2] / "repro"
    assert (out / "report.html").stat().st_size > 100_000
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["claims"] and all(c["passed"] for c in doc["claims"])
    assert len(list(out.glob("*.csv"))) == 6


def test_dash_serves_the_page(installed) -> None:
    python, env, work = installed
    proc = subprocess.Popen([str(python), "-m", "uuv_dash", "dash", "--port", "0", "--paused"],
                            cwd=work, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        url = None
        deadline = time.monotonic() + 300
        assert proc.stderr is not None
        while url is None and time.monotonic() < deadline:  # the line is printed once served
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                raise AssertionError(f"dash exited with {proc.returncode}")
            match = re.match(r"serving (http://\S+)", line)
            url = match.group(1) if match else None
        assert url, "the dashboard never said where it serves"
        with urllib.request.urlopen(url, timeout=60) as resp:
            body = resp.read().decode("utf-8", "replace")
        assert resp.status == 200 and "<html" in body.lower()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_the_installed_package_ships_its_vehicles(installed) -> None:
    proc = run(installed, "-c", "from uuv_dash.vehicles import load_vehicle, shipped_vehicles; "
                                "print(shipped_vehicles()); "
                                "print(load_vehicle('bluerov2-heavy').n_thrusters)")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[:2] == ["['bluerov2-heavy', 'falcon', 'rexrov']", "8"]
