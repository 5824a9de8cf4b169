"""Presets: the one loader of a config by preset name or by path.

The shipped JSON files live in the repository's top-level ``presets/`` folder, the one source
of truth; ``uuv_dash/data/presets`` is a link to it that the wheel turns into package data, so
an installed package finds them without the checkout, from any working directory.

The command line takes a name or a path (:func:`preset_path`); the dashboard offers the names
in one folder and loads only those (``load_preset(name, folder)``): a name from a browser never
becomes a path.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from uuv_dash.config import ConfigError, RunConfig, load

PRESET_DIR = Path(__file__).resolve().parent / "data" / "presets"
CALIBRATED_DIR = PRESET_DIR / "calibrated"
"""The shipped presets whose unknowns ``calibrate`` fitted to the paper's tables."""


def preset_names(folder: Path = PRESET_DIR) -> list[str]:
    """The presets in ``folder`` (default: the shipped ones): the stems of the regular
    ``*.json`` files directly in it (not in a subfolder, not through a link out of it), sorted."""
    if not folder.is_dir():
        return []
    root = folder.resolve()
    return sorted(p.stem for p in folder.glob("*.json")
                  if p.is_file() and p.resolve().parent == root)


def preset_path(name_or_path: str) -> Path:
    """A config file: ``name_or_path`` itself if it is an existing file or has a folder, else
    the shipped preset of that name (``"spiral"`` or ``"spiral.json"``). A bare name that is
    neither raises ConfigError naming the shipped presets."""
    path = Path(name_or_path)
    if path.is_file() or path.name != name_or_path:  # a file, or a path with a folder
        return path
    shipped = PRESET_DIR / (path.name if path.suffix == ".json" else f"{path.name}.json")
    if shipped.is_file():
        return shipped
    if path.suffix:  # a missing file: ``load`` names it
        return path
    raise ConfigError("", f"no such file or preset: {name_or_path!r} (presets: "
                          f"{', '.join(preset_names())})")


def load_preset(name_or_path: str, folder: Path | None = None) -> RunConfig:
    """The config of a preset name or a config file (see :func:`preset_path`).

    With ``folder``: only a name :func:`preset_names` offers there (ConfigError otherwise, never
    a path), with ``meta.preset`` set to the name if the file leaves it empty."""
    if folder is None:
        return load(str(preset_path(name_or_path)))
    if name_or_path not in preset_names(folder):
        raise ConfigError("", f"no preset called {name_or_path!r} in {folder}")
    cfg = load(str(folder / f"{name_or_path}.json"))
    if not cfg.meta.preset:
        cfg = dataclasses.replace(cfg, meta=dataclasses.replace(cfg.meta, preset=name_or_path))
    return cfg
