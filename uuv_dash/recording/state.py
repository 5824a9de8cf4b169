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
_FIELD = {"speed_jump": "dnu_cmd"}  # message name -> record field, where they differ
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


_NUM_SLOT, _TEXT_SLOT = "\x00num\x00", "\x00text\x00"
NUMBER_FORMAT = "%.16e"
"""Seventeen significant digits in exponent form: C's formatting, which reads back to the very
same double, about three times faster than the shortest repr (which a period would otherwise
spend most of its time in). A JSON float literal, so -0.0 stays -0.0."""


def compile_template(doc: Any) -> tuple[str, str]:
    """Two ``%`` templates of the JSON of ``doc``: in the first every value equal to
    ``_NUM_SLOT`` is a ``NUMBER_FORMAT`` field and every ``_TEXT_SLOT`` a ``%s`` one (integers
    and texts); in the
    second all are ``%s`` (for numbers given as texts, when one is not finite). The message's
    shape is written once, and a period only formats its values into it."""
    text = json.dumps(doc, separators=(",", ":")).replace("%", "%%")
    num, txt = json.dumps(_NUM_SLOT), json.dumps(_TEXT_SLOT)
    return (text.replace(num, NUMBER_FORMAT).replace(txt, "%s"),
            text.replace(num, "%s").replace(txt, "%s"))


def fill(templates: tuple[str, str], numbers: list[float], texts: tuple[str, ...] = ()
         ) -> bytes:
    """``templates`` (``compile_template``) filled with ``numbers``, then ``texts``."""
    if all(map(math.isfinite, numbers)):
        return (templates[0] % (*numbers, *texts)).encode()
    return (templates[1] % (*(json.dumps(num(v)) for v in numbers), *texts)).encode()


class StateEncoder:
    """Writes the ``/uuv/state`` message of a period of a vehicle of ``n_thrusters``
    thrusters of limit ``f_max`` (N). ``timings=False`` leaves the wall-clock solver and step
    times out (null), so that two runs of one config give the same bytes."""

    def __init__(self, n_thrusters: int, f_max: float, timings: bool = True) -> None:
        self.n, self.f_max, self.timings = n_thrusters, f_max, timings
        vec = {name: dict.fromkeys(comps, _NUM_SLOT) for name, comps in VECTORS.items()}
        thr = dict.fromkeys(("demanded", "delivered", "efficiency", "demanded_N",
                             "delivered_N"), _NUM_SLOT)
        # the numbers first, in the order encode() lays them out, then the texts
        doc = {"t": _NUM_SLOT, **vec, "speed_jump_max": _NUM_SLOT, "thrust_max": _NUM_SLOT,
               "thrusters": [thr] * n_thrusters,
               "smc": {"s": dict.fromkeys(VELOCITY, _NUM_SLOT),
                       "tau_est": dict.fromkeys(FORCE, _NUM_SLOT)},
               "solver": {"time_ms": _NUM_SLOT, "step_time_ms": _NUM_SLOT,
                          "iterations": _TEXT_SLOT, "status": _TEXT_SLOT},
               "saturated_steps": [_TEXT_SLOT] * n_thrusters,
               "limits": {k: dict.fromkeys(VELOCITY, _TEXT_SLOT) for k in ("nu", "dnu")}}
        self.templates = compile_template(doc)
        self._per = np.empty((n_thrusters, 5))

    def encode(self, r: Period) -> bytes:
        """The message of one period's record, as JSON bytes."""
        per = self._per
        per[:, 0], per[:, 1], per[:, 2] = r.thrust, r.thrust_delivered, r.efficiency
        np.multiply(per[:, 0], self.f_max, out=per[:, 3])
        np.multiply(per[:, 1], self.f_max, out=per[:, 4])
        times = (r.solve_time_s * 1e3, r.step_time_s * 1e3) if self.timings \
            else (math.nan, math.nan)
        values = np.concatenate([
            (r.t,), r.eta, r.eta_d, r.nu, r.nu_d, r.nu_cmd, r.dnu_cmd, r.tau, r.tau_delivered,
            (0.0, 0.0), per.ravel(), r.s, r.tau_est, times]).tolist()
        jump, thr = values[21:25], values[35:35 + 5 * self.n:5]
        # the largest |speed jump| and |thrust| (NaN if one is: the PID has no command)
        values[33] = max(map(abs, jump)) if all(map(math.isfinite, jump)) else math.nan
        values[34] = max(map(abs, thr)) if all(map(math.isfinite, thr)) else math.nan
        flags = ["true" if a else "false" for a in r.limits_active.ravel().tolist()]
        return fill(self.templates, values, (str(int(r.iterations)), json.dumps(r.status),
                                             *map(str, r.sat_steps.tolist()), *flags))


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
