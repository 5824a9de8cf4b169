"""The recording's 3D scene (``/scene``, foxglove.SceneUpdate) and its Foxglove layout.

Entities: ``reference`` (the whole reference path, grey, in ``world``) and ``vehicle`` (the
hull as a translucent box and one arrow per thruster along its force, in the body frame
``vehicle`` so it moves with the pose), both at the start and after each change of the config;
``prediction`` (the MPC's predicted path, orange) every control period. Each replaces the last
one with its id. A period's update is formatted in bulk with the other periods of its chunk
(``prediction_updates``).
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources
from typing import Any

import numpy as np

from uuv_dash.config import ThrusterConfig
from uuv_dash.config.vehicle import thruster_units
from uuv_dash.recording import foxglove as fg
from uuv_dash.recording.assemble import json_rows

Array = np.ndarray
HULL = (1.0, 0.6, 0.5)
"""FALCON length, width, height (m)."""
ARROW_LENGTH = 0.3
"""Thruster arrow length (m)."""
REF_GREY, HULL_YELLOW, PRED_ORANGE = (0.6, 0.6, 0.6), (0.94, 0.78, 0.16), (1.0, 0.47, 0.0)
THRUSTER_BLUE = (0.2, 0.5, 0.9)
LAYOUT_FILE = "foxglove-layout.json"
"""The shipped layout (``uuv_dash/data``), ``layout(5)``."""


def thruster_layout(cfg: ThrusterConfig) -> tuple[Array, Array]:
    """Body-frame positions (n, 3) and unit force directions (n, 3) of the thrusters, from the
    vehicle's thruster units (``uuv_dash.vehicles``)."""
    units = thruster_units(cfg.units, cfg.alpha_deg, cfg.lx, cfg.ly, cfg.f_max)
    return (np.array([u.position for u in units], dtype=float),
            np.array([u.direction for u in units], dtype=float))


def _turn_from_x(d: Array) -> dict[str, float]:
    """Quaternion turning +x onto the unit vector ``d`` (an arrow points along its pose's x)."""
    cross = np.cross([1.0, 0.0, 0.0], d)
    w = 1.0 + float(d[0])
    if w < 1e-9:  # d = -x: half a turn about z
        return {"x": 0.0, "y": 0.0, "z": 1.0, "w": 0.0}
    q = np.array([*cross, w]) / math.sqrt(float(cross @ cross) + w * w)
    return dict(zip("xyzw", map(float, q), strict=True))


def _dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"))


def _entity_json(ns: int, frame: str, ident: str, **primitives: str) -> str:
    """:func:`foxglove.entity` as JSON text, with ``primitives`` given as JSON arrays' text."""
    return _entity_template(frame, ident, **primitives) % (ns // 1_000_000_000,
                                                           ns % 1_000_000_000)


def _entity_template(frame: str, ident: str, **primitives: str) -> str:
    """:func:`_entity_json` as a ``%`` template of the timestamp's seconds and nanoseconds
    (``%s``, ``%s``), then a ``%s`` wherever a primitive's text is ``"%s"``."""
    text = _dumps(fg.entity(0, frame, ident, **{k: [] for k in primitives})).replace("%", "%%")
    text = text.replace('"sec":0,"nsec":0', '"sec":%s,"nsec":%s', 1)  # the timestamp, first
    for kind, body in primitives.items():
        text = text.replace(f'"{kind}":[]', f'"{kind}":{body}', 1)
    return text


def vehicle_entity(ns: int, pos: Array, direction: Array) -> str:
    """The ``vehicle`` entity, in the body frame (it moves with ``/tf``): the hull as a
    translucent box and one arrow per thruster at its position ``pos`` (n, 3) along its
    force's direction ``direction`` (n, 3) when it pushes forward. Written once per config:
    the thrusters' demand is in ``/uuv/state`` (the layout plots it)."""
    hull = {"pose": fg.IDENTITY, "size": dict(zip("xyz", HULL, strict=True)),
            "color": fg.color(HULL_YELLOW, 0.35)}
    arrows = [{"pose": {"position": fg.xyz(p), "orientation": _turn_from_x(d)},
               "shaft_length": 0.75 * ARROW_LENGTH, "shaft_diameter": 0.03,
               "head_length": 0.25 * ARROW_LENGTH, "head_diameter": 0.07,
               "color": fg.color(THRUSTER_BLUE)} for p, d in zip(pos, direction, strict=True)]
    return _entity_json(ns, fg.VEHICLE, "vehicle", cubes=_dumps([hull]),
                        arrows=_dumps(arrows))


@lru_cache(maxsize=8)
def _points_template(n: int) -> bytes:
    return ("[" + ",".join(['{"x":%s,"y":%s,"z":%s}'] * n) + "]").encode()


def points_json(p: Array) -> str:
    """Positions (n, 3) as a JSON array of {x, y, z}, each number exact (``json_rows``)."""
    if len(p) == 0:
        return "[]"
    (tokens,) = json_rows(np.asarray(p, dtype=float).reshape(1, -1))
    return (_points_template(len(p)) % tuple(tokens)).decode()


def line_json(points_enu: Array, rgb: tuple[float, float, float], thickness: float) -> str:
    """A line strip (``foxglove.line``) as JSON text."""
    return _dumps([fg.line([], rgb, thickness)]).replace('"points":[]',
                                                        f'"points":{points_json(points_enu)}', 1)


def reference_entity(ns: int, path_ned: Array) -> str:
    return _entity_json(ns, fg.WORLD, "reference",
                        lines=line_json(fg.enu(path_ned), REF_GREY, 0.02))


PREDICTION_DECIMALS = 3
"""The predicted path is drawn to the millimetre: its numbers are then a few digits each,
written by the kernel from whole millimetres (``assemble.milli_slot``)."""


def prediction_doc(sec: Any, nsec: Any, points: list[tuple[Any, Any, Any]]) -> dict[str, Any]:
    """The scene update of the ``prediction`` entity (``world``) with its timestamp and its
    points' (x, y, z) given: the template of a recording's per-period ``/scene``."""
    entity = fg.entity(0, fg.WORLD, "prediction", lines=[{
        **fg.line(np.zeros((0, 3)), PRED_ORANGE, 0.03),
        "points": [dict(zip("xyz", p, strict=True)) for p in points]}])
    entity["timestamp"] = {"sec": sec, "nsec": nsec}
    return {"deletions": [], "entities": [entity]}


def prediction_columns(predicted: list[Array | None]) -> tuple[Array, Array]:
    """The points of the MPC's predicted poses (Np + 1, 4) NED of each period, in ``world``
    (ENU), in whole millimetres (n, 3 (Np + 1)) int64 (``assemble.milli_slot``'s columns),
    zero where a period has none; and whether it has (n,) bool (not if it has none, or one
    that is not finite, or of another length than the first's)."""
    length = next((len(p) for p in predicted if p is not None and len(p)), 0)
    has = np.array([p is not None and len(p) == length > 0 for p in predicted], dtype=bool)
    pts = np.zeros((len(predicted), length, 3))
    if has.any():
        pts[has] = np.array([p for p, h in zip(predicted, has, strict=True) if h],
                            dtype=float)[:, :, [1, 0, 2]]  # NED -> ENU: (y, x, -z)
        pts[:, :, 2] *= -1.0
        finite = np.isfinite(pts).all(axis=(1, 2))
        has &= finite & (np.abs(pts) < 1e12).all(axis=(1, 2))
        pts[~has] = 0.0
    return np.rint(pts * 10**PREDICTION_DECIMALS).astype(np.int64).reshape(
        len(predicted), 3 * length), has


def scene_update(*entities: str) -> bytes:
    """A foxglove.SceneUpdate message of entities given as JSON text."""
    return ('{"deletions":[],"entities":[' + ",".join(entities) + "]}").encode()


def _plot(title: str, paths: list[tuple[str, str]]) -> dict[str, Any]:
    return {"title": title, "paths": [
        {"value": p, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
        for p, label in paths], "showLegend": True, "legendDisplay": "floating",
        "showXAxisLabels": True, "showYAxisLabels": True, "xAxisVal": "timestamp",
        "isSynced": True}


def layout(n_thrusters: int) -> dict[str, Any]:
    """A Foxglove layout: the 3D panel following the vehicle, the normalised thrust of each
    thruster, the speed jump per DOF and the tracking of x, y, z."""
    thrust = [(f"/uuv/state.thrusters[{i}].demanded", f"T{i + 1}") for i in range(n_thrusters)]
    jump = [(f"/uuv/state.speed_jump.{c}", f"d{c}") for c in ("u", "v", "w", "r")]
    track = [(f"/uuv/state.{v}.{c}", f"{c}{'_d' if v == 'eta_d' else ''}")
             for c in ("x", "y", "z") for v in ("eta", "eta_d")]
    return {
        "configById": {
            "3D!uuv": {"followTf": fg.VEHICLE, "followMode": "follow-position",
                       "scene": {"enableStats": False},
                       "topics": {"/scene": {"visible": True}},
                       "transforms": {}, "layers": {"grid": {
                           "layerId": "foxglove.Grid", "visible": True, "frameId": fg.WORLD,
                           "size": 20, "divisions": 20}}},
            "Plot!thrust": _plot("normalised thrust (|T| > 1: saturated)", thrust),
            "Plot!jump": _plot("speed jump (command change per period)", jump),
            "Plot!track": _plot("position and reference (m, NED)", track),
        },
        "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
        "layout": {"direction": "row", "first": "3D!uuv", "splitPercentage": 55,
                   "second": {"direction": "column", "first": "Plot!thrust",
                              "second": {"direction": "column", "first": "Plot!jump",
                                         "second": "Plot!track"}}},
    }


def layout_json(n_thrusters: int = 5) -> str:
    return json.dumps(layout(n_thrusters), indent=2) + "\n"


def shipped_layout() -> str:
    """The text of the layout file shipped in the package."""
    return resources.files("uuv_dash").joinpath("data", LAYOUT_FILE).read_text("utf-8")
