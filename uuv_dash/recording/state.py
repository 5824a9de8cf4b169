"""One control period's numbers as the JSON message of ``/uuv/state``, and back to arrays.

Foxglove's Plot panel reads a field by its path, e.g. ``/uuv/state.eta.x``,
``/uuv/state.thrusters[2].demanded`` or ``/uuv/state.speed_jump.u``; the fields are listed in
docs/recording.md. Floats are written with Python's shortest exact repr, so reading a message
back gives the very number that was written. JSON has no NaN or infinity: NaN (the PID's
velocity command, a timing not recorded) is written as null, +-infinity as the strings "inf"
and "-inf" (a plot skips both).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from uuv_dash.sim import StepRecord as Period

Array = np.ndarray
POSE = ("x", "y", "z", "psi")
VELOCITY = ("u", "v", "w", "r")
FORCE = ("X", "Y", "Z", "N")
VECTORS: dict[str, tuple[str, ...]] = {
    "eta": POSE, "eta_d": POSE, "nu": VELOCITY, "nu_d": VELOCITY, "nu_cmd": VELOCITY,
    "speed_jump": VELOCITY, "tau": FORCE, "tau_delivered": FORCE,
}
"""The state message's named 4-vectors and their components."""
_FIELD = {"speed_jump": "dnu_cmd"}  # message name -> record field, where they differ
THRUSTER_FIELDS = {"demanded": "thrust", "delivered": "thrust_delivered",
                   "saturated_steps": "sat_steps", "efficiency": "efficiency"}
"""Per thruster: normalised demanded and delivered thrust (|.| > 1 is saturation), the inner
steps it was saturated, its efficiency; ``demanded_N`` and ``delivered_N`` are the same in N."""


def num(v: Any) -> float | str | None:
    """A float for JSON: itself if finite, None for NaN, "inf" / "-inf"."""
    x = float(v)
    if math.isfinite(x):
        return x
    return None if math.isnan(x) else ("inf" if x > 0 else "-inf")


def unnum(v: float | str | None) -> float:
    """The inverse of :func:`num`."""
    return math.nan if v is None else float(v)


def _vec(values: Array, names: tuple[str, ...]) -> dict[str, Any]:
    return {n: num(v) for n, v in zip(names, values, strict=True)}


def encode(r: Period, f_max: float, timings: bool = True) -> dict[str, Any]:
    """The ``/uuv/state`` message of one period; ``timings=False`` leaves the wall-clock
    solver and step times out (null), so that two runs of one config give the same bytes."""
    msg: dict[str, Any] = {"t": num(r.t)}
    for name, comps in VECTORS.items():
        msg[name] = _vec(getattr(r, _FIELD.get(name, name)), comps)
    dnu = np.abs(np.asarray(r.dnu_cmd, dtype=float))
    msg["speed_jump_max"] = num(np.max(dnu)) if not np.isnan(dnu).all() else None
    thr = []
    for i in range(len(r.thrust)):
        one = {k: num(getattr(r, f)[i]) for k, f in THRUSTER_FIELDS.items()}
        one["demanded_N"] = num(r.thrust[i] * f_max)
        one["delivered_N"] = num(r.thrust_delivered[i] * f_max)
        thr.append(one)
    msg["thrusters"] = thr
    msg["thrust_max"] = num(np.max(np.abs(r.thrust)))
    msg["solver"] = {"status": r.status, "iterations": int(r.iterations),
                     "time_ms": num(r.solve_time_s * 1e3) if timings else None,
                     "step_time_ms": num(r.step_time_s * 1e3) if timings else None}
    lim = np.asarray(r.limits_active, dtype=bool)
    msg["limits"] = {"nu": dict(zip(VELOCITY, map(bool, lim[0]), strict=True)),
                     "dnu": dict(zip(VELOCITY, map(bool, lim[1]), strict=True))}
    msg["smc"] = {"s": _vec(r.s, VELOCITY), "tau_est": _vec(r.tau_est, FORCE)}
    msg["predicted"] = None if r.predicted is None else [
        [num(v) for v in row] for row in np.asarray(r.predicted)]
    return msg


def decode(messages: list[dict[str, Any]]) -> dict[str, Any]:
    """The arrays of a run's ``/uuv/state`` messages, named as the record's fields:
    ``t`` (n,), the 4-vectors (n, 4), the per-thruster ones (n, N), ``limits_active`` (n, 2, 4)
    bool, ``solve_time_s``, ``step_time_s`` (n,), ``status`` (list), ``iterations`` (n,) int,
    ``s``, ``tau_est`` (n, 4), ``predicted`` (list of (Np + 1, 4) arrays or None)."""
    out: dict[str, Any] = {"t": np.array([unnum(m["t"]) for m in messages])}
    for name, comps in VECTORS.items():
        out[_FIELD.get(name, name)] = np.array(
            [[unnum(m[name][c]) for c in comps] for m in messages]).reshape(-1, 4)
    n_thr = len(messages[0]["thrusters"]) if messages else 0
    for key, field in THRUSTER_FIELDS.items():
        out[field] = np.array([[unnum(th[key]) for th in m["thrusters"]] for m in messages]
                              ).reshape(-1, n_thr)
    out["sat_steps"] = out["sat_steps"].astype(np.int64)
    out["limits_active"] = np.array(
        [[[m["limits"][row][c] for c in VELOCITY] for row in ("nu", "dnu")] for m in messages],
        dtype=bool).reshape(-1, 2, 4)
    out["solve_time_s"] = np.array([unnum(m["solver"]["time_ms"]) / 1e3 for m in messages])
    out["step_time_s"] = np.array([unnum(m["solver"]["step_time_ms"]) / 1e3 for m in messages])
    out["status"] = [m["solver"]["status"] for m in messages]
    out["iterations"] = np.array([m["solver"]["iterations"] for m in messages], dtype=np.int64)
    out["s"] = np.array([[unnum(m["smc"]["s"][c]) for c in VELOCITY] for m in messages]
                        ).reshape(-1, 4)
    out["tau_est"] = np.array([[unnum(m["smc"]["tau_est"][c]) for c in FORCE]
                               for m in messages]).reshape(-1, 4)
    out["predicted"] = [None if m["predicted"] is None else
                        np.array([[unnum(v) for v in row] for row in m["predicted"]])
                        for m in messages]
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
        "solver": {"type": "object", "properties": {
            "status": {"type": "string"}, "iterations": {"type": "integer"},
            "time_ms": _NUMBER, "step_time_ms": _NUMBER}},
        "limits": {"type": "object", "properties": {
            k: _obj(VELOCITY, {"type": "boolean"}) for k in ("nu", "dnu")}},
        "smc": {"type": "object", "properties": {"s": _obj(VELOCITY),
                                                 "tau_est": _obj(FORCE)}},
        "predicted": {"type": ["array", "null"],
                      "items": {"type": "array", "items": _NUMBER}},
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
