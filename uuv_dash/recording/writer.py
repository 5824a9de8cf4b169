"""``Recorder``: a run as an MCAP file (docs/recording.md).

Channels (all JSON; the schemas are JSON Schema):

========================  ======================  ==============================================
``/tf``                   foxglove.FrameTransform  world -> vehicle, each control period
``/scene``                foxglove.SceneUpdate     reference path and vehicle at the start (and
                                                   after a change), MPC prediction each period
``/uuv/state``            uuv_dash.State           the period's numbers (``state.StateEncoder``)
``/uuv/config``           uuv_dash.Config          the config at the start and at each change
``/uuv/metrics``          uuv_dash.Metrics         the metrics at the end
========================  ======================  ==============================================

Log time is the simulation time from the fixed ``EPOCH_NS``: the file holds no wall-clock
time, so the same records give the same bytes (``timings=False`` also leaves the measured
solver times out, so two runs of one config do too).

What it costs. The periods are kept until ``CHUNK_PERIODS`` of them (or a change of the
config, or the end) make a chunk; their messages are then made together (``periods``: the
numbers of all of them formatted by one call, the records put together by a compiled kernel)
and written as one MCAP chunk (``mcapfile.ChunkWriter``). A period formatted and written on
its own, as it came, cost about as much CPU as simulating it (docs/recording.md, "Cost and
size").
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from uuv_dash.config import RunConfig, to_dict
from uuv_dash.files import AtomicFile
from uuv_dash.recording import foxglove as fg
from uuv_dash.recording import scene
from uuv_dash.recording.mcapfile import ChunkWriter
from uuv_dash.recording.periods import Block, PeriodEncoder, block_of
from uuv_dash.recording.state import CONFIG_SCHEMA, METRICS_SCHEMA, STATE_SCHEMA
from uuv_dash.reference import make_reference

if TYPE_CHECKING:
    from uuv_dash.sim import StepRecord as Period

EPOCH_NS = 1_735_689_600 * 1_000_000_000
"""Log time of t = 0: 2025-01-01T00:00:00Z, so tools show a plain date and t = log - epoch."""
LIBRARY = "uuv-dash"
PROFILE = ""  # no ROS profile: the messages are JSON
TOPICS = {"/tf": fg.FRAME_TRANSFORM, "/scene": fg.SCENE_UPDATE, "/uuv/state": STATE_SCHEMA,
          "/uuv/config": CONFIG_SCHEMA, "/uuv/metrics": METRICS_SCHEMA}
_SCHEMAS = [(topic, "json", schema["title"], json.dumps(schema, sort_keys=True).encode())
            for topic, schema in TOPICS.items()]
"""Each channel's topic, message encoding, schema name and schema (JSON Schema)."""
REFERENCE_POINTS = 600
CHUNK_PERIODS = 512
"""Control periods per MCAP chunk: about 1.5 MB of messages before compression (the ``mcap``
package's default chunk size is 1 MiB), and in a live recording about 10 ms of the simulation
thread every 51.2 s of the paper's 0.1 s period."""


def log_time(t: float) -> int:
    """Log time (ns) of simulation time ``t`` (s)."""
    return EPOCH_NS + round(t * 1e9)


def _dumps(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


class Recorder:
    """Writes one run to ``target`` (a path, written beside it and moved into place when
    finished: ``files.AtomicFile``; or a binary stream). ``cfg`` is the config at t = 0;
    then, in time order, :meth:`period` for every record and :meth:`config_change` for every
    live change, and :meth:`finish` once. Usable as a context manager (``finish`` without
    metrics). The records are kept (not copied: a record is not changed after its period)
    until their chunk is written."""

    def __init__(self, target: str | os.PathLike[str] | IO[bytes], cfg: RunConfig,
                 timings: bool = True) -> None:
        self._path = None if hasattr(target, "write") else Path(target)  # type: ignore[arg-type]
        if self._path is not None:
            self._file = AtomicFile(self._path)
            self._stream: IO[bytes] = self._file.stream
        else:
            self._stream = target  # type: ignore[assignment]
        self.timings = timings
        self._writer = ChunkWriter(self._stream)
        self._channels = self._writer.start(PROFILE, LIBRARY, _SCHEMAS)
        self._records: list[Period] = []
        self._t = 0.0
        self.periods = 0
        self._finished = False
        self._use(cfg)
        self._config(0.0, cfg, "start")

    def _use(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self._layout = scene.thruster_layout(cfg.thrusters)
        self._periods = PeriodEncoder(self._channels, len(self._layout[0]),
                                      float(cfg.thrusters.f_max), self.timings)

    def _log(self, topic: str, t: float, msg: dict[str, Any] | bytes) -> None:
        self._writer.message(self._channels[topic], log_time(t),
                             msg if isinstance(msg, bytes) else _dumps(msg))

    def _config(self, t: float, cfg: RunConfig, change: str) -> None:
        self._log("/uuv/config", t, {"t": t, "change": change, "config": to_dict(cfg)})
        ref = make_reference(cfg.reference)
        end = cfg.sim.duration if ref.duration is None else max(ref.duration, 1e-3)
        path = ref.path(end, REFERENCE_POINTS)
        ns = log_time(t)
        self._log("/scene", t, scene.scene_update(scene.reference_entity(ns, path),
                                                  scene.vehicle_entity(ns, *self._layout)))

    def _encode(self) -> None:
        """The kept records' messages into the open chunk, after the messages before them."""
        records, self._records = self._records, []
        if records:
            self._block(block_of(records))

    def _block(self, block: Block) -> None:
        ns = EPOCH_NS + np.rint(block.t * 1e9).astype(np.int64)
        self._writer.records(*self._periods.encode(block, ns, self._writer.sequence))

    def _write(self) -> None:
        self._encode()
        self._writer.end_chunk()

    def config_change(self, t: float, cfg: RunConfig, change: str) -> None:
        """A live change at simulation time ``t`` of class ``change`` (``hot``, ``rebuild``,
        ``restart``: ``uuv_dash.changes.Change``'s values) to ``cfg``."""
        self._encode()  # the periods before it, with the vehicle they ran with
        self._use(cfg)
        self._config(t, cfg, change)

    def period(self, record: Period) -> None:
        """One control period's pose, scene and numbers, at the record's time."""
        self._records.append(record)
        self._t = float(record.t)
        self.periods += 1
        if len(self._records) >= CHUNK_PERIODS:
            self._write()

    def run(self, records: Sequence[Period]) -> None:
        """Every period of a run at once: :meth:`period` of each, from the run's arrays when
        it is ``Simulation.run``'s ``Records`` (no record built per period)."""
        self._encode()
        block = block_of(records)
        for a in range(0, len(block), CHUNK_PERIODS):
            self._block(block.rows(a, a + CHUNK_PERIODS))
            if a + CHUNK_PERIODS < len(block):
                self._writer.end_chunk()
        if len(block):
            self._t = float(block.t[-1])
            self.periods += len(block)

    def finish(self, metrics: dict[str, Any] | None = None) -> None:
        """Write the metrics (JSON-safe: ``uuv_dash.metrics.json_safe``), close the file and
        move it into place."""
        if self._finished:
            return
        self._finished = True
        self._encode()
        if metrics is not None:
            if not self.timings and "solve_time_ms" in metrics:  # measured, not simulated
                metrics = {**metrics, "solve_time_ms": None}
            self._log("/uuv/metrics", self._t, {"t": self._t, "metrics": metrics})
        self._writer.finish()
        if self._path is not None:
            self._file.commit()

    def abort(self) -> None:
        """Close without keeping the file (a run that failed before its end)."""
        self._finished = True
        if self._path is not None:
            self._file.discard()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: object, *_: object) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.abort()


def record_run(target: str | os.PathLike[str] | IO[bytes], cfg: RunConfig,
               records: Sequence[Period], metrics: dict[str, Any] | None = None,
               timings: bool = True) -> None:
    """A finished run's records as one recording."""
    with Recorder(target, cfg, timings) as rec:
        rec.run(records)
        rec.finish(metrics)
