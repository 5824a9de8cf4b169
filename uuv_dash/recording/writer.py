"""``Recorder``: a run as an MCAP file, written with the ``mcap`` package (docs/recording.md).

Channels (all JSON; the schemas are JSON Schema):

========================  ======================  ==============================================
``/tf``                   foxglove.FrameTransform  world -> vehicle, each control period
``/scene``                foxglove.SceneUpdate     reference path once (and after a change),
                                                   vehicle and MPC prediction each period
``/uuv/state``            uuv_dash.State           the period's numbers (``state.encode``)
``/uuv/config``           uuv_dash.Config          the config at the start and at each change
``/uuv/metrics``          uuv_dash.Metrics         the metrics at the end
========================  ======================  ==============================================

Log time is the simulation time from the fixed ``EPOCH_NS``: the file holds no wall-clock
time, so the same records give the same bytes (``timings=False`` also leaves the measured
solver times out, so two runs of one config do too).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from mcap.writer import CompressionType, Writer

from uuv_dash.config import RunConfig, to_dict
from uuv_dash.files import AtomicFile
from uuv_dash.recording import foxglove as fg
from uuv_dash.recording import scene
from uuv_dash.recording.state import CONFIG_SCHEMA, METRICS_SCHEMA, STATE_SCHEMA, StateEncoder
from uuv_dash.reference import make_reference

if TYPE_CHECKING:
    from uuv_dash.sim import StepRecord as Period

EPOCH_NS = 1_735_689_600 * 1_000_000_000
"""Log time of t = 0: 2025-01-01T00:00:00Z, so tools show a plain date and t = log - epoch."""
LIBRARY = "uuv-dash"
PROFILE = ""  # no ROS profile: the messages are JSON
TOPICS = {"/tf": fg.FRAME_TRANSFORM, "/scene": fg.SCENE_UPDATE, "/uuv/state": STATE_SCHEMA,
          "/uuv/config": CONFIG_SCHEMA, "/uuv/metrics": METRICS_SCHEMA}
REFERENCE_POINTS = 600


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
    metrics)."""

    def __init__(self, target: str | os.PathLike[str] | IO[bytes], cfg: RunConfig,
                 timings: bool = True) -> None:
        self._path = None if hasattr(target, "write") else Path(target)  # type: ignore[arg-type]
        if self._path is not None:
            self._file = AtomicFile(self._path)
            self._stream: IO[bytes] = self._file.stream
        else:
            self._stream = target  # type: ignore[assignment]
        self.timings = timings
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._channels: dict[str, int] = {}
        for topic, schema in TOPICS.items():
            sid = self._writer.register_schema(schema["title"], "jsonschema",
                                               json.dumps(schema, sort_keys=True).encode())
            self._channels[topic] = self._writer.register_channel(topic, "json", sid)
        self._seq = 0
        self._t = 0.0
        self.periods = 0
        self._finished = False
        self._use(cfg)
        self._config(0.0, cfg, "start")

    def _use(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self._vehicle = scene.VehicleDrawing(*scene.thruster_layout(cfg.thrusters))
        self._state = StateEncoder(self._vehicle.n, float(cfg.thrusters.f_max), self.timings)

    def _log(self, topic: str, t: float, msg: dict[str, Any] | bytes) -> None:
        ns = log_time(t)
        data = msg if isinstance(msg, bytes) else _dumps(msg)
        self._writer.add_message(self._channels[topic], log_time=ns, data=data,
                                 publish_time=ns, sequence=self._seq)
        self._seq += 1

    def _config(self, t: float, cfg: RunConfig, change: str) -> None:
        self._log("/uuv/config", t, {"t": t, "change": change, "config": to_dict(cfg)})
        ref = make_reference(cfg.reference)
        end = cfg.sim.duration if ref.duration is None else max(ref.duration, 1e-3)
        path = ref.path(end, REFERENCE_POINTS)
        self._log("/scene", t, scene.scene_update(scene.reference_entity(log_time(t), path)))

    def config_change(self, t: float, cfg: RunConfig, change: str) -> None:
        """A live change at simulation time ``t`` of class ``change`` (``hot``, ``rebuild``,
        ``restart``: ``uuv_dash.changes.Change``'s values) to ``cfg``."""
        self._use(cfg)
        self._config(t, cfg, change)

    def period(self, record: Period) -> None:
        """One control period's pose, scene and numbers, at the record's time."""
        t = float(record.t)
        ns = log_time(t)
        self._log("/tf", t, fg.frame_transform_json(ns, record.eta))
        self._log("/scene", t, scene.scene_update(
            self._vehicle.entity_json(ns, record.thrust),
            scene.prediction_entity(ns, record.predicted)))
        self._log("/uuv/state", t, self._state.encode(record))
        self._t = t
        self.periods += 1

    def finish(self, metrics: dict[str, Any] | None = None) -> None:
        """Write the metrics (JSON-safe: ``uuv_dash.metrics.json_safe``), close the file and
        move it into place."""
        if self._finished:
            return
        self._finished = True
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
               records: list[Period], metrics: dict[str, Any] | None = None,
               timings: bool = True) -> None:
    """A finished run's records as one recording."""
    with Recorder(target, cfg, timings) as rec:
        for r in records:
            rec.period(r)
        rec.finish(metrics)
