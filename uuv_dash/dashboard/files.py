"""Presets folder access and config export/import for the dashboard.

Presets: only ``*.json`` files directly inside the presets folder are offered, and a name is
loaded only if it is one of those (no path from a browser ever reaches ``open``).
Export: the whole config as JSON with ``meta`` filled (preset, time, library versions), which
``config.loads`` and ``python -m uuv_dash run FILE`` accept; ``meta`` does not affect a run.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from importlib import metadata
from pathlib import Path

from uuv_dash import config
from uuv_dash.config import ConfigError, MetaConfig, RunConfig

MAX_UPLOAD_BYTES = 1_000_000
VERSIONED = ("uuv_dash", "numpy", "scipy", "piqp", "viser", "plotly")


def list_presets(folder: Path) -> list[str]:
    """Names (file stems) of the regular ``*.json`` files directly in ``folder``, sorted."""
    if not folder.is_dir():
        return []
    root = folder.resolve()
    return sorted(p.stem for p in folder.glob("*.json")
                  if p.is_file() and p.resolve().parent == root)


def load_preset(folder: Path, name: str) -> RunConfig:
    """The preset called ``name``; raises ConfigError if it is not offered or is invalid."""
    if name not in list_presets(folder):
        raise ConfigError("", f"no preset called {name!r} in {folder}")
    cfg = config.load(str(folder / f"{name}.json"))
    if not cfg.meta.preset:
        cfg = dataclasses.replace(cfg, meta=dataclasses.replace(cfg.meta, preset=name))
    return cfg


def versions() -> tuple[tuple[str, str], ...]:
    """(package, version) pairs of what produced a run, sorted by package."""
    out = []
    for name in VERSIONED:
        try:
            out.append((name, metadata.version(name.replace("_", "-"))))
        except metadata.PackageNotFoundError:
            module = __import__(name)
            out.append((name, str(getattr(module, "__version__", "unknown"))))
    return tuple(sorted(out))


def export_bytes(cfg: RunConfig, preset: str, now: dt.datetime | None = None) -> bytes:
    """``cfg`` as a JSON document with its provenance in ``meta``."""
    stamp = (now or dt.datetime.now(dt.UTC)).isoformat(timespec="seconds")
    meta = MetaConfig(preset=preset or cfg.meta.preset, exported_at=stamp, versions=versions())
    return config.dumps(dataclasses.replace(cfg, meta=meta)).encode("utf-8")


def export_name(preset: str, now: dt.datetime | None = None) -> str:
    """A download file name such as ``spiral-20240101-120000.json``."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in (preset or "config"))
    return f"{safe[:40]}-{stamp}.json"


def import_bytes(content: bytes) -> RunConfig:
    """Parse an uploaded config; raises ConfigError (size, JSON, unknown key, range...)."""
    if len(content) > MAX_UPLOAD_BYTES:
        raise ConfigError("", f"file is too large ({len(content)} bytes > {MAX_UPLOAD_BYTES})")
    return config.loads(content)
