"""Recording whole runs of configs: what ``run --record`` and the studies' ``--record`` do."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from uuv_dash.config import RunConfig
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.recording.writer import record_run
from uuv_dash.sim import Simulation


def record_config(cfg: RunConfig, path: str | os.PathLike[str], timings: bool = True
                  ) -> dict[str, Any]:
    """Simulate ``cfg`` from t = 0 to its duration and record the run to ``path``; returns
    its metrics (JSON-safe)."""
    sim = Simulation(cfg)
    records = sim.run()
    m = json_safe(metrics(records, cfg))
    record_run(path, cfg, records, m, timings=timings)
    return m


def record_configs(items: Iterable[tuple[Path, RunConfig]], timings: bool = True) -> list[Path]:
    """Each ``(path, cfg)`` recorded (``record_config``), in order; returns the paths."""
    done = []
    for path, cfg in items:
        record_config(cfg, path, timings)
        done.append(path)
    return done
