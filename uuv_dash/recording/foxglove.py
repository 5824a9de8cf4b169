"""Foxglove's message types as JSON Schema, and the frames the tools draw in.

Foxglove reads a message whose schema is named ``foxglove.<Type>`` (encoding ``jsonschema``,
messages ``json``) as that type: ``foxglove.FrameTransform`` moves a frame in the 3D panel,
``foxglove.SceneUpdate`` draws primitives. We write the subset of each schema we fill, with the
field names of Foxglove's own schemas (every field we leave out is optional to the reader).

Frames. The model's earth frame is NED (x north, y east, z down); Foxglove, PlotJuggler's 3D
view and Rerun draw a z-up world. The recording's ``world`` frame is ENU: a point (x, y, z) NED
is drawn at (y, x, -z), a proper rotation (a 180 deg turn about the NE diagonal), so a turn to
starboard still looks like one and deeper is lower. ``vehicle`` is the body frame (forward,
starboard, down); ``world -> vehicle`` is the pose, one transform per control period.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

Array = np.ndarray
WORLD, VEHICLE = "world", "vehicle"
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_Q_ENU_NED = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)
"""(x, y, z, w) of NED_TO_ENU: 180 deg about (1, 1, 0) / sqrt 2."""

_NUM = {"type": "number"}
_VEC3 = {"type": "object", "properties": {k: _NUM for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: _NUM for k in "xyzw"}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"},
                                          "nsec": {"type": "integer"}}}
_COLOR = {"type": "object", "properties": {k: _NUM for k in "rgba"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

FRAME_TRANSFORM: dict[str, Any] = {
    "title": "foxglove.FrameTransform", "type": "object",
    "properties": {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                   "child_frame_id": {"type": "string"}, "translation": _VEC3,
                   "rotation": _QUAT},
}
_CUBE = {"type": "object", "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR}}
_ARROW = {"type": "object", "properties": {
    "pose": _POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
    "head_diameter": _NUM, "color": _COLOR}}
_LINE = {"type": "object", "properties": {
    "type": {"type": "integer", "description": "0 line strip, 1 line loop, 2 line list"},
    "pose": _POSE, "thickness": _NUM, "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": _VEC3}, "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer"}}}}
_ENTITY = {"type": "object", "properties": {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _TIME, "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": {"type": "object"}},
    "arrows": {"type": "array", "items": _ARROW}, "cubes": {"type": "array", "items": _CUBE},
    "spheres": {"type": "array"}, "cylinders": {"type": "array"},
    "lines": {"type": "array", "items": _LINE}, "triangles": {"type": "array"},
    "texts": {"type": "array"}, "models": {"type": "array"}}}
SCENE_UPDATE: dict[str, Any] = {
    "title": "foxglove.SceneUpdate", "type": "object",
    "properties": {"deletions": {"type": "array", "items": {"type": "object"}},
                   "entities": {"type": "array", "items": _ENTITY}},
}


def stamp(ns: int) -> dict[str, int]:
    """Foxglove's time {sec, nsec} of ``ns`` nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def enu(p: Array) -> Array:
    """NED positions (..., 3) -> the ``world`` frame's (ENU) positions (..., 3)."""
    return np.asarray(p, dtype=float) @ NED_TO_ENU.T


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def vehicle_rotation(psi: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of the body frame in ``world``: yaw ``psi`` about NED's z (down),
    then NED -> ENU."""
    return _qmul(_Q_ENU_NED, (0.0, 0.0, math.sin(psi / 2.0), math.cos(psi / 2.0)))


def xyz(p: Array) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in zip("xyz", p, strict=True)}


def frame_transform(ns: int, eta: Array) -> dict[str, Any]:
    """``world -> vehicle`` at pose ``eta`` = (x, y, z, psi) NED."""
    x, y, z, w = vehicle_rotation(float(eta[3]))
    return {"timestamp": stamp(ns), "parent_frame_id": WORLD, "child_frame_id": VEHICLE,
            "translation": xyz(enu(np.asarray(eta[:3]))),
            "rotation": {"x": x, "y": y, "z": z, "w": w}}


def stamps(ns: Array) -> Array:
    """Foxglove's times of ``ns`` (n,) int64 nanoseconds: (n, 2) seconds, nanoseconds."""
    return np.stack([ns // 1_000_000_000, ns % 1_000_000_000], axis=1)


def frame_transform_doc(sec: Any, nsec: Any, values: list[Any]) -> dict[str, Any]:
    """:func:`frame_transform` with its timestamp and its ``values`` (the columns of
    :func:`frame_transform_columns`) given: the template of a recording's ``/tf``."""
    return {"timestamp": {"sec": sec, "nsec": nsec}, "parent_frame_id": WORLD,
            "child_frame_id": VEHICLE,
            "translation": dict(zip("xyz", values[:3], strict=True)),
            "rotation": {"x": values[3], "y": values[4], "z": 0.0, "w": 0.0}}


def frame_transform_columns(eta: Array) -> Array:
    """The values of :func:`frame_transform_doc` for each pose ``eta`` (n, 4) NED: the
    translation in ``world`` and the rotation's x and y (n, 5). ``vehicle_rotation`` of a yaw
    about NED's z has z = w = 0 in ``world``: its product is written out here. A value that
    is not finite (a diverged plant) is NaN, written as null (as :func:`xyz` does)."""
    eta = np.asarray(eta, dtype=float).reshape(-1, 4)
    half = eta[:, 3] / 2.0
    s, c = np.sin(half), np.cos(half)
    k = _Q_ENU_NED[0]
    out = np.column_stack([eta[:, 1], eta[:, 0], -eta[:, 2], k * c + k * s, k * c - k * s])
    out[~np.isfinite(out)] = np.nan
    return out


IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def color(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


def line(points: Array, rgb: tuple[float, float, float], thickness: float = 0.03
         ) -> dict[str, Any]:
    """A line strip through ``points`` (n, 3), in the entity's frame."""
    return {"type": 0, "pose": IDENTITY, "thickness": thickness, "scale_invariant": False,
            "points": [xyz(p) for p in points], "color": color(rgb), "colors": [],
            "indices": []}


def entity(ns: int, frame: str, ident: str, **primitives: list[dict[str, Any]]
           ) -> dict[str, Any]:
    """A scene entity that lasts until replaced (lifetime 0), with ``primitives`` by kind."""
    out: dict[str, Any] = {"timestamp": stamp(ns), "frame_id": frame, "id": ident,
                           "lifetime": stamp(0), "frame_locked": frame != WORLD,
                           "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[kind] = primitives.get(kind, [])
    return out
