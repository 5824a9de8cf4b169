"""Config export and import for the dashboard (its presets: ``uuv_dash.presets``, which offers
only the ``*.json`` files directly inside the folder and loads a name only if it is one of
those).

Export: the whole config as JSON with ``meta`` filled (preset, time, library versions), which
``config.loads`` and ``python -m uuv_dash run FILE`` accept; ``meta`` does not affect a run.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from importlib import metadata

from uuv_dash import config
from uuv_dash.config import ConfigError, MetaConfig, RunConfig

MAX_UPLOAD_BYTES = 1_000_000
VERSIONED = ("uuv_dash", "numpy", "scipy", "piqp", "viser", "plotly")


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
