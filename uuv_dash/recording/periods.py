"""A control period's three messages (``/tf``, ``/scene``, ``/uuv/state``), many periods at a
time: each message is a template (``assemble.Templates``) and each period a row of values,
which the compiled ``assemble`` puts together into MCAP records.

Columns of a chunk's rows: floats ``[tf (5) | state (StateEncoder.floats)]``, integers
``[sec, nsec | iterations, saturated steps (N) | prediction in mm (3 (Np + 1))]``, text codes
``[status, limits]`` into the table ``LIMITS_TEXTS`` followed by the chunk's statuses.
"""

from __future__ import annotations

import functools
import json
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uuv_dash.recording import foxglove as fg
from uuv_dash.recording import scene
from uuv_dash.recording.assemble import (
    Templates,
    assemble,
    int_slot,
    milli_slot,
    num_slot,
    text_slot,
)
from uuv_dash.recording.state import FIELD, FORCE, VECTORS, VELOCITY

Array = np.ndarray
Period = Any
"""A ``uuv_dash.sim.StepRecord``."""
TF, STATE, NO_PREDICTION, PREDICTION = range(4)
"""The templates' numbers."""


def _limits_texts() -> list[bytes]:
    """The ``limits`` object's JSON for each of the 256 patterns of its 8 flags (bit ``k``
    the flag ``k`` of ``limits_active.ravel()``): a period's is looked up by its code."""
    out = []
    for code in range(256):
        flags = iter(bool(code >> k & 1) for k in range(8))
        doc = {row: {c: next(flags) for c in VELOCITY} for row in ("nu", "dnu")}
        out.append(json.dumps(doc, separators=(",", ":")).encode())
    return out


LIMITS_TEXTS = _limits_texts()
_BITS = 1 << np.arange(8)


class StateEncoder:
    """The ``/uuv/state`` message of a vehicle of ``n_thrusters`` thrusters of limit ``f_max``
    (N), as a template (:meth:`doc`) and the values of its slots (:meth:`columns`), which
    ``assemble`` puts together. ``timings=False`` leaves the wall-clock solver and step times
    out (null), so that two runs of one config give the same bytes."""

    FLOATS = 1 + 4 * len(VECTORS) + 2 + 2 * 4 + 2
    """Float columns but the thrusters' (5 each)."""

    def __init__(self, n_thrusters: int, f_max: float, timings: bool = True) -> None:
        self.n, self.f_max, self.timings = n_thrusters, f_max, timings
        self.floats = self.FLOATS + 5 * n_thrusters
        self.ints = 1 + n_thrusters

    def doc(self, f0: int, i0: int, t0: int) -> dict[str, Any]:
        """The message with slots: float columns from ``f0``, integer ones from ``i0``, text
        codes from ``t0`` (the status, then the limits: ``LIMITS_TEXTS``), as laid out by
        :meth:`columns`."""
        f = iter(range(f0, f0 + self.floats))
        doc: dict[str, Any] = {"t": num_slot(next(f))}
        doc.update({name: {c: num_slot(next(f)) for c in comps} for name, comps in VECTORS.items()})
        doc["speed_jump_max"], doc["thrust_max"] = num_slot(next(f)), num_slot(next(f))
        doc["thrusters"] = [{k: num_slot(next(f)) for k in ("demanded", "delivered", "efficiency",
                                                     "demanded_N", "delivered_N")}
                            for _ in range(self.n)]
        doc["smc"] = {"s": {c: num_slot(next(f)) for c in VELOCITY},
                      "tau_est": {c: num_slot(next(f)) for c in FORCE}}
        doc["solver"] = {"time_ms": num_slot(next(f)), "step_time_ms": num_slot(next(f)),
                         "status": text_slot(t0), "iterations": int_slot(i0)}
        doc["saturated_steps"] = [int_slot(i0 + 1 + j) for j in range(self.n)]
        doc["limits"] = text_slot(t0 + 1)
        return doc

    def columns(self, block: Block) -> tuple[Array, Array]:
        """The slots' values of ``block``'s periods: floats (n, ``floats``; the pose is
        columns 1 to 4) and integers (n, ``ints``)."""
        n = len(block)
        thrust, delivered = block.thrusters[:, 0], block.thrusters[:, 1]
        per = np.stack([thrust, delivered, block.thrusters[:, 2], thrust * self.f_max,
                        delivered * self.f_max], axis=2).reshape(n, 5 * self.n)
        times = block.times * 1e3 if self.timings else np.full((n, 2), np.nan)
        vectors = block.vectors
        floats = np.concatenate([
            block.t[:, None], vectors[:, :32],
            # the largest |speed jump| and |thrust| (NaN if one is: the PID has no command)
            np.abs(vectors[:, 20:24]).max(axis=1)[:, None], np.abs(thrust).max(axis=1)[:, None],
            per, vectors[:, 32:], times], axis=1)
        return floats, np.column_stack([block.iterations, block.saturated])


@dataclass(frozen=True)
class Block:
    """The record fields of n control periods, as the messages take them: ``t`` (n,);
    ``vectors`` (n, 40), the 4-vectors of ``VECTORS`` (``speed_jump`` is ``dnu_cmd``), then
    ``s`` and ``tau_est``; ``thrusters`` (n, 3, N) the demanded and delivered normalised
    thrust and the efficiency; ``times`` (n, 2) the solver and step time (s); ``iterations``
    (n,) and ``saturated`` (n, N) int64; ``limits`` (n,) the codes of ``limits_active``
    (``LIMITS_TEXTS``); ``status`` and ``predicted`` (each period's, or None)."""

    t: Array
    vectors: Array
    thrusters: Array
    times: Array
    iterations: Array
    saturated: Array
    limits: Array
    status: list[str]
    predicted: list[Array | None]

    def __len__(self) -> int:
        return len(self.t)

    def rows(self, a: int, b: int) -> Block:
        """Periods ``a`` to ``b`` (excluded)."""
        return Block(*(f[a:b] for f in (self.t, self.vectors, self.thrusters, self.times,
                                         self.iterations, self.saturated, self.limits,
                                         self.status, self.predicted)))


_VECTOR_FIELDS = (*(FIELD.get(name, name) for name in VECTORS), "s", "tau_est")
_THRUSTER_FIELDS = ("thrust", "thrust_delivered", "efficiency")


def _flat(arrays: list[Array], dtype: type) -> Array:
    """The values of ``arrays`` end to end, as ``dtype``: their bytes joined when they are
    contiguous arrays of that type (a run's records are, all alike: the first and last few
    are checked), twice as fast as ``np.concatenate``; else concatenated."""
    if all(isinstance(a, np.ndarray) and a.dtype == dtype and a.flags.c_contiguous
           for a in (*arrays[:20], *arrays[-20:])):
        try:
            return np.frombuffer(b"".join(arrays), dtype=dtype)
        except (TypeError, BufferError, ValueError):
            pass
    return np.concatenate([np.asarray(a, dtype=dtype).ravel() for a in arrays])


def block_of(records: Sequence[Period]) -> Block:
    """The fields of ``records``: a list of ``StepRecord`` or a run's ``Records``, whose
    arrays are read whole (``column``, ``plans``) without a record per period."""
    if hasattr(records, "column") and hasattr(records, "plans"):
        return _block_of_run(records)
    n = len(records)
    arrays = _flat([a for r in records for a in _ARRAYS(r)], np.float64).reshape(n, -1)
    scalars = np.array([_SCALARS(r) for r in records], dtype=float).reshape(n, 4)
    return Block(
        scalars[:, 0], arrays[:, :40], arrays[:, 40:].reshape(n, 3, -1), scalars[:, 1:3],
        scalars[:, 3].astype(np.int64),
        _flat([r.sat_steps for r in records], np.int64).reshape(n, -1),
        _flat([r.limits_active for r in records], np.bool_).reshape(n, 8) @ _BITS,
        [r.status for r in records], [r.predicted for r in records])


def _block_of_run(records: Any) -> Block:
    plans = records.plans()
    n = len(plans)
    arrays = records.arrays()  # t, limits_active and status, as the CSV has them
    return Block(
        arrays["t"], np.hstack([records.column(f) for f in _VECTOR_FIELDS]).reshape(n, 40),
        np.stack([records.column(f) for f in _THRUSTER_FIELDS], axis=1).reshape(n, 3, -1),
        np.column_stack([records.column("solve_time_s"), records.column("step_time_s")]),
        np.array([0 if p is None else p.iterations for p in plans], dtype=np.int64),
        np.asarray(records.column("sat_steps")).astype(np.int64).reshape(n, -1),
        np.asarray(arrays["limits_active"], dtype=bool).reshape(n, 8) @ _BITS,
        list(arrays["status"]), [None if p is None else p.predicted_eta for p in plans])


_ARRAYS = operator.attrgetter(*_VECTOR_FIELDS, *_THRUSTER_FIELDS)
"""A record's arrays, in the order of :class:`Block`'s ``vectors`` and ``thrusters``."""
_SCALARS = operator.attrgetter("t", "solve_time_s", "step_time_s", "iterations")


@functools.lru_cache(maxsize=32)
def _templates(channels: tuple[tuple[str, int], ...], n_thrusters: int, points: int
               ) -> Templates:
    """The templates of the period's messages (``TF`` ...) on ``channels`` (topic, id), for
    ``n_thrusters`` thrusters and a prediction of ``points`` points: made once (they depend
    on nothing else), for every recording of the process."""
    ch = dict(channels)
    state = StateEncoder(n_thrusters, 1.0)
    base = 2 + state.ints
    tf = fg.frame_transform_doc(int_slot(0), int_slot(1), [num_slot(j) for j in range(5)])
    pred = scene.prediction_doc(int_slot(0), int_slot(1), [
        tuple(milli_slot(base + 3 * j + c) for c in range(3)) for j in range(points)])
    return Templates([(ch["/tf"], tf), (ch["/uuv/state"], state.doc(5, 2, 0)),
                      (ch["/scene"], scene.prediction_doc(int_slot(0), int_slot(1), [])),
                      (ch["/scene"], pred)])


class PeriodEncoder:
    """The messages of control periods of one config: a vehicle of ``n_thrusters`` thrusters
    of limit ``f_max`` (N), on the channels ``channels`` (topic -> id); ``timings`` as
    :class:`StateEncoder`'s."""

    def __init__(self, channels: dict[str, int], n_thrusters: int, f_max: float,
                 timings: bool = True) -> None:
        self.channels = channels
        self.state = StateEncoder(n_thrusters, f_max, timings)

    def templates(self, points: int) -> Templates:
        """The templates, with a prediction of ``points`` points."""
        return _templates(tuple(self.channels.items()), self.state.n, points)

    def encode(self, block: Block, ns: Array, seq0: int
               ) -> tuple[memoryview, Array, Array, Array]:
        """The records of the messages of ``block``'s periods, logged at ``ns`` (n,) int64
        and numbered from ``seq0``: ``assemble``'s bytes, offsets, channels and times."""
        floats, ints = self.state.columns(block)
        points, has = scene.prediction_columns(block.predicted)
        texts = list(LIMITS_TEXTS)
        codes: dict[str, int] = {}
        for s in dict.fromkeys(block.status):
            codes[s] = len(texts)
            texts.append(json.dumps(s).encode())
        emit = np.empty((len(block), 3), dtype=np.int64)
        emit[:, 0], emit[:, 1], emit[:, 2] = TF, np.where(has, PREDICTION, NO_PREDICTION), STATE
        return assemble(
            self.templates(points.shape[1] // 3), emit, ns, seq0,
            np.hstack([fg.frame_transform_columns(floats[:, 1:5]), floats]),
            np.hstack([fg.stamps(ns), ints, points]), texts,
            np.column_stack([[codes[s] for s in block.status], block.limits]))
