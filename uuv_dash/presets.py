"""The shipped presets, by name or by path.

The JSON files live in the repository's top-level ``presets/`` folder, the one source of
truth; ``uuv_dash/data/presets`` is a link to it that the wheel turns into package data, so an
installed package finds them without the checkout.
"""

from __future__ import annotations

from pathlib import Path

from uuv_dash.config import ConfigError, RunConfig, load

PRESET_DIR = Path(__file__).resolve().parent / "data" / "presets"
CALIBRATED_DIR = PRESET_DIR / "calibrated"
"""The shipped presets whose unknowns ``calibrate`` fitted to the paper's tables."""


def preset_names() -> list[str]:
    """The shipped presets' names (file stems), sorted."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.json"))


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


def load_preset(name_or_path: str) -> RunConfig:
    """The config of a preset name or a config file (see :func:`preset_path`)."""
    return load(str(preset_path(name_or_path)))
