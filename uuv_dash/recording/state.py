"""One control period's numbers as the JSON message of ``/uuv/state``, and back to arrays.

Foxglove's Plot panel reads a field by its path, e.g. ``/uuv/state.eta.x``,
``/uuv/state.thrusters[2].demanded`` or ``/uuv/state.speed_jump.u``; the fields are listed in
docs/recording.md; ``uuv_dash.recording.periods`` writes the messages. Floats are written as
the shortest text that reads back to the very same double, so reading a message back gives
the very number that was written. JSON has no NaN or infinity: NaN (the PID's
velocity command, a timing not recorded) is written as null, +-infinity as the strings "inf"
and "-inf" (a plot skips both).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Array = np.ndarray
Period = Any
"""A ``uuv_dash.sim.StepRecord``: not imported, not even for type checking, because the
config reads recordings (a recorded reference) and the simulator reads the config."""
POSE = ("x", "y", "z", "psi")
VELOCITY = ("u", "v", "w", "r")
FORCE = ("X", "Y", "Z", "N")
VECTORS: dict[str, tuple[str, ...]] = {
    "eta": POSE, "eta_d": POSE, "nu": VELOCITY, "nu_d": VELOCITY, "nu_cmd": VELOCITY,
    "speed_jump": VELOCITY, "tau": FORCE, "tau_delivered": FORCE,
}
"""The state message's named 4-vectors and their components."""
FIELD = {"speed_jump": "dnu_cmd"}  # message name -> record field, where they differ
THRUSTER_FIELDS = {"demanded": "thrust", "delivered": "thrust_delivered",
                   "efficiency": "efficiency"}
"""Per thruster: normalised demanded and delivered thrust (|.| > 1 is saturation), its
efficiency; ``demanded_N`` and ``delivered_N`` are the same in N. The inner steps each was
saturated in are the list ``saturated_steps``."""


def num(v: Any) -> float | str | None:
    """A float for JSON: itself if finite, None for NaN, "inf" / "-inf"."""
    x = float(v)
    if math.isfinite(x):
        return x
    return None if math.isnan(x) else ("inf" if x > 0 else "-inf")


def unnum(v: float | str | None) -> float:
    """The inverse of :func:`num`."""
    return math.nan if v is None else float(v)


def decode(messages: list[dict[str, Any]]) -> dict[str, Any]:
    """The arrays of a run's ``/uuv/state`` messages, named as the record's fields:
    ``t`` (n,), the 4-vectors (n, 4), the per-thruster ones (n, N), ``limits_active`` (n, 2, 4)
    bool, ``solve_time_ms``, ``step_time_ms`` (n,), ``status`` (list), ``iterations`` (n,)
    int, ``s``, ``tau_est`` (n, 4)."""
    out: dict[str, Any] = {"t": np.array([unnum(m["t"]) for m in messages])}
    for name, comps in VECTORS.items():
        out[FIELD.get(name, name)] = np.array(
            [[unnum(m[name][c]) for c in comps] for m in messages]).reshape(-1, 4)
    n_thr = len(messages[0]["thrusters"]) if messages else 0
    for key, field in THRUSTER_FIELDS.items():
        out[field] = np.array([[unnum(th[key]) for th in m["thrusters"]] for m in messages]
                              ).reshape(-1, n_thr)
    out["sat_steps"] = np.array([m["saturated_steps"] for m in messages], dtype=np.int64
                                ).reshape(-1, n_thr)
    out["limits_active"] = np.array(
        [[[m["limits"][row][c] for c in VELOCITY] for row in ("nu", "dnu")] for m in messages],
        dtype=bool).reshape(-1, 2, 4)
    out["solve_time_ms"] = np.array([unnum(m["solver"]["time_ms"]) for m in messages])
    out["step_time_ms"] = np.array([unnum(m["solver"]["step_time_ms"]) for m in messages])
    out["status"] = [m["solver"]["status"] for m in messages]
    out["iterations"] = np.array([m["solver"]["iterations"] for m in messages], dtype=np.int64)
    out["s"] = np.array([[unnum(m["smc"]["s"][c]) for c in VELOCITY] for m in messages]
                        ).reshape(-1, 4)
    out["tau_est"] = np.array([[unnum(m["smc"]["tau_est"][c]) for c in FORCE]
                               for m in messages]).reshape(-1, 4)
    return out


_NUMBER = {"type": ["number", "null", "string"]}


def _obj(names: tuple[str, ...], item: dict[str, Any] = _NUMBER) -> dict[str, Any]:
    return {"type": "object", "properties": {n: item for n in names}}


STATE_SCHEMA: dict[str, Any] = {
    "title": "uuv_dash.State", "type": "object",
    "description": "One control period of a uuv-dash run (docs/recording.md)",
    "properties": {
        "t": _NUMBER, **{name: _obj(comps) for name, comps in VECTORS.items()},
        "speed_jump_max": _NUMBER, "thrust_max": _NUMBER,
        "thrusters": {"type": "array", "items": _obj(
            (*THRUSTER_FIELDS, "demanded_N", "delivered_N"))},
        "saturated_steps": {"type": "array", "items": {"type": "integer"}},
        "solver": {"type": "object", "properties": {
            "status": {"type": "string"}, "iterations": {"type": "integer"},
            "time_ms": _NUMBER, "step_time_ms": _NUMBER}},
        "limits": {"type": "object", "properties": {
            k: _obj(VELOCITY, {"type": "boolean"}) for k in ("nu", "dnu")}},
        "smc": {"type": "object", "properties": {"s": _obj(VELOCITY),
                                                 "tau_est": _obj(FORCE)}},
    },
}
CONFIG_SCHEMA: dict[str, Any] = {
    "title": "uuv_dash.Config", "type": "object",
    "description": "The run's config at the start and at every live change",
    "properties": {"t": {"type": "number"},
                   "change": {"type": "string", "enum": ["start", "hot", "rebuild", "restart"]},
                   "config": {"type": "object"}},
}
METRICS_SCHEMA: dict[str, Any] = {
    "title": "uuv_dash.Metrics", "type": "object",
    "description": "The run's metrics at its end (docs/metrics.md)",
    "properties": {"t": {"type": "number"}, "metrics": {"type": "object"}},
}
