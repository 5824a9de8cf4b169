"""Recording whole runs of configs: what ``run --record`` and the studies' ``--record`` do."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from uuv_dash.config import RunConfig, loads, with_values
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


def record_documents(items: Iterable[tuple[Path, str, str | None]], timings: bool = True
                     ) -> list[Path]:
    """Each ``(path, config JSON, controller override or None)`` simulated and recorded to its
    path, in order (the studies' ``--record``: their runs are deterministic, so a run again is
    the run they measured); returns the paths."""
    done = []
    for path, text, controller in items:
        cfg = loads(text)
        if controller is not None:
            cfg = with_values(cfg, {"controller": controller})
        record_config(cfg, path, timings)
        done.append(path)
    return done
