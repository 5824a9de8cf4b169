"""Shared fixtures: where the repository and its presets are, and the paper's spiral config."""

from __future__ import annotations

from pathlib import Path

import pytest

from uuv_dash import config

ROOT = Path(__file__).resolve().parents[1]
PRESETS = ROOT / "presets"
PRESET_PATHS = sorted(PRESETS.glob("*.json"))


def pytest_sessionstart(session: pytest.Session) -> None:
    """Fill numba's cache before any test, so that the dashboards and CLIs the tests start in
    subprocesses load the kernels instead of each compiling them (about 10 s on a fresh clone).

    With pytest-xdist this runs first in the controller, before it starts the workers (its own
    hook is ``trylast``), so the workers only load the filled cache; had two processes compiled
    at once, numba writes each cache file to a temporary name and renames it into place."""
    from uuv_dash.sim import compile_kernels

    compile_kernels()


@pytest.fixture(scope="session")
def root() -> Path:
    """The repository root (the directory holding ``uuv_dash/`` and ``presets/``)."""
    return ROOT


@pytest.fixture(scope="session")
def spiral_path() -> Path:
    return PRESETS / "spiral.json"


@pytest.fixture(scope="session")
def polyline_path() -> Path:
    return PRESETS / "polyline.json"


@pytest.fixture(scope="session")
def spiral_cfg(spiral_path: Path) -> config.RunConfig:
    """The paper's spiral scenario (Sec. IV.1), frozen, so sharing it is safe."""
    return config.load(str(spiral_path))


@pytest.fixture(scope="session")
def polyline_cfg(polyline_path: Path) -> config.RunConfig:
    """The paper's polyline scenario (Sec. IV.2)."""
    return config.load(str(polyline_path))
