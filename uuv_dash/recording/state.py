"""One control period's numbers as the JSON message of ``/uuv/state``, and back to arrays.

Foxglove's Plot panel reads a field by its path, e.g. ``/uuv/state.eta.x``,
``/uuv/state.thrusters[2].demanded`` or ``/uuv/state.speed_jump.u``; the fields are listed in
docs/recording.md. Floats are written with Python's shortest exact repr, so reading a message
back gives the very number that was written. JSON has no NaN or infinity: NaN (the PID's
velocity command, a timing not recorded) is written as null, +-infinity as the strings "inf"
and "-inf" (a plot skips both).
"""

from __future__ import annotations

import json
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


_SLOT = "\x00slot\x00"


def compile_template(doc: Any) -> str:
    """A ``str.format`` template of the JSON of ``doc``, in which every value equal to
    ``_SLOT`` becomes the next positional field: the message's shape is written once, and a
    period only formats its numbers into it."""
    text = json.dumps(doc, separators=(",", ":")).replace("{", "{{").replace("}", "}}")
    return text.replace(json.dumps(_SLOT), "{}")


def number_texts(values: list[float]) -> list[str]:
    """JSON texts of floats: the shortest exact repr, ``num``'s null and strings otherwise."""
    if all(map(math.isfinite, values)):
        return list(map(float.__repr__, values))
    return [json.dumps(num(v)) for v in values]


class StateEncoder:
    """Writes the ``/uuv/state`` message of a period of a vehicle of ``n_thrusters``
    thrusters of limit ``f_max`` (N). ``timings=False`` leaves the wall-clock solver and step
    times out (null), so that two runs of one config give the same bytes."""

    def __init__(self, n_thrusters: int, f_max: float, timings: bool = True) -> None:
        self.n, self.f_max, self.timings = n_thrusters, f_max, timings
        vec = {name: dict.fromkeys(comps, _SLOT) for name, comps in VECTORS.items()}
        thr = dict.fromkeys((*THRUSTER_FIELDS, "demanded_N", "delivered_N"), _SLOT)
        doc = {"t": _SLOT, **vec, "speed_jump_max": _SLOT, "thrust_max": _SLOT,
               "thrusters": [thr] * n_thrusters,
               "solver": {"status": _SLOT, "iterations": _SLOT, "time_ms": _SLOT,
                          "step_time_ms": _SLOT},
               "limits": {k: dict.fromkeys(VELOCITY, _SLOT) for k in ("nu", "dnu")},
               "smc": {"s": dict.fromkeys(VELOCITY, _SLOT),
                       "tau_est": dict.fromkeys(FORCE, _SLOT)}}
        self.template = compile_template(doc)

    def encode(self, r: Period) -> bytes:
        """The message of one period's record, as JSON bytes."""
        vecs = [np.asarray(getattr(r, _FIELD.get(name, name)), dtype=float)
                for name in VECTORS]
        thrust, delivered = np.asarray(r.thrust, float), np.asarray(r.thrust_delivered, float)
        per = np.column_stack([thrust, delivered, np.zeros(self.n),
                               np.asarray(r.efficiency, float), thrust * self.f_max,
                               delivered * self.f_max])
        head = np.concatenate([[r.t], *vecs, [np.max(np.abs(vecs[5])),
                                              np.max(np.abs(thrust))]])
        texts = number_texts(head.tolist())
        rows = number_texts(per.ravel().tolist())
        sat = np.asarray(r.sat_steps).tolist()
        for i in range(self.n):  # saturated_steps, the third of each thruster's fields
            rows[6 * i + 2] = str(int(sat[i]))
        times = [r.solve_time_s * 1e3, r.step_time_s * 1e3] if self.timings \
            else [math.nan, math.nan]
        lim = ["true" if a else "false" for a in np.asarray(r.limits_active).ravel().tolist()]
        tail = number_texts(np.concatenate([r.s, r.tau_est]).tolist())
        return self.template.format(
            *texts, *rows, json.dumps(r.status), str(int(r.iterations)),
            *number_texts(times), *lim, *tail).encode()


def decode(messages: list[dict[str, Any]]) -> dict[str, Any]:
    """The arrays of a run's ``/uuv/state`` messages, named as the record's fields:
    ``t`` (n,), the 4-vectors (n, 4), the per-thruster ones (n, N), ``limits_active`` (n, 2, 4)
    bool, ``solve_time_ms``, ``step_time_ms`` (n,), ``status`` (list), ``iterations`` (n,)
    int, ``s``, ``tau_est`` (n, 4)."""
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
