"""The recording's 3D scene (``/scene``, foxglove.SceneUpdate) and its Foxglove layout.

Entities: ``reference`` (the whole reference path, grey, in ``world``), ``vehicle`` (the hull as
a translucent box and one arrow per thruster along its force, scaled and coloured by the
normalised demand, in the body frame ``vehicle`` so it moves with the pose) and ``prediction``
(the MPC's predicted path of the period, orange). Each is replaced by the next message with
its id.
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

Array = np.ndarray
HULL = (1.0, 0.6, 0.5)
"""FALCON length, width, height (m)."""
ARROW_PER_UNIT, ARROW_MIN, ARROW_MAX = 0.5, 0.05, 1.0
"""Thruster arrow length (m) per unit of normalised thrust, and its bounds."""
REF_GREY, HULL_YELLOW, PRED_ORANGE = (0.6, 0.6, 0.6), (0.94, 0.78, 0.16), (1.0, 0.47, 0.0)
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


THRUST_RGB = ((0.16, 0.71, 0.27), (1.0, 0.67, 0.0), (1.0, 0.35, 0.0), (0.86, 0.12, 0.12))
"""Green up to 0.6 of the limit, amber below 0.85, orange below 1, red from 1."""


def thrust_level(m: float) -> int:
    """The index in ``THRUST_RGB`` of |normalised thrust| ``m``."""
    return 0 if m <= 0.6 else 1 if m < 0.85 else 2 if m < 1.0 else 3


def _dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"))


def _entity_json(ns: int, frame: str, ident: str, **primitives: str) -> str:
    """:func:`foxglove.entity` as JSON text, with ``primitives`` given as JSON arrays' text."""
    return _entity_template(frame, ident, **primitives) % (ns // 1_000_000_000,
                                                           ns % 1_000_000_000)


def _entity_template(frame: str, ident: str, **primitives: str) -> str:
    """:func:`_entity_json` as a ``%`` template of the timestamp's seconds and nanoseconds
    (``%d``, ``%d``), then a ``%s`` wherever a primitive's text is ``"%s"``."""
    text = _dumps(fg.entity(0, frame, ident, **{k: [] for k in primitives})).replace("%", "%%")
    text = text.replace('"sec":0,"nsec":0', '"sec":%d,"nsec":%d', 1)  # the timestamp, first
    for kind, body in primitives.items():
        text = text.replace(f'"{kind}":[]', f'"{kind}":{body}', 1)
    return text


_ARROW = ('{"pose":%s,"shaft_length":%.6g,"shaft_diameter":0.03,"head_length":%.6g,'
          '"head_diameter":0.07,"color":%s}')


class VehicleDrawing:
    """The ``vehicle`` entity of one vehicle: the hull as a translucent box and one arrow per
    thruster along its force, its length |T| * ``ARROW_PER_UNIT`` (within ``ARROW_MIN``,
    ``ARROW_MAX``, to the millimetre) and its colour by |T|. The parts that do not change are
    written once, as JSON text: a recording writes this entity every control period."""

    def __init__(self, pos: Array, direction: Array) -> None:
        self.n = len(pos)
        hull = {"pose": fg.IDENTITY, "size": dict(zip("xyz", HULL, strict=True)),
                "color": fg.color(HULL_YELLOW, 0.35)}
        self._cubes = _dumps([hull])
        self._poses = [[_dumps({"position": fg.xyz(p), "orientation": _turn_from_x(sign * d)})
                        for sign in (1.0, -1.0)] for p, d in zip(pos, direction, strict=True)]
        self._colors = [_dumps(fg.color(rgb)) for rgb in THRUST_RGB]
        self._template = _entity_template(fg.VEHICLE, "vehicle", cubes=self._cubes,
                                          arrows="[%s]")

    def entity_json(self, ns: int, thrust: Array) -> str:
        """The entity for normalised demands ``thrust`` (n,), as JSON text."""
        arrows = []
        for poses, t in zip(self._poses, thrust.tolist(), strict=True):
            t = t if math.isfinite(t) else 0.0
            m = abs(t)
            length = round(min(max(m * ARROW_PER_UNIT, ARROW_MIN), ARROW_MAX), 3)
            arrows.append(_ARROW % (poses[t < 0], 0.75 * length, 0.25 * length,
                                    self._colors[thrust_level(m)]))
        return self._template % (ns // 1_000_000_000, ns % 1_000_000_000, ",".join(arrows))


_POINT = '{"x":%.16e,"y":%.16e,"z":%.16e}'


@lru_cache(maxsize=8)
def _points_template(n: int) -> str:
    return "[" + ",".join([_POINT] * n) + "]"


def points_json(p: Array) -> str:
    """Finite positions (n, 3) as a JSON array of {x, y, z} (17 significant digits: exact)."""
    return _points_template(len(p)) % tuple(p.ravel().tolist())


def line_json(points_enu: Array, rgb: tuple[float, float, float], thickness: float) -> str:
    """A line strip (``foxglove.line``) as JSON text."""
    return _dumps([fg.line([], rgb, thickness)]).replace('"points":[]',
                                                        f'"points":{points_json(points_enu)}', 1)


def reference_entity(ns: int, path_ned: Array) -> str:
    return _entity_json(ns, fg.WORLD, "reference",
                        lines=line_json(fg.enu(path_ned), REF_GREY, 0.02))


_PREDICTION = _entity_template(fg.WORLD, "prediction", lines=line_json(
    np.zeros((0, 3)), PRED_ORANGE, 0.03).replace('"points":[]', '"points":%s', 1))


def prediction_entity(ns: int, predicted: Array | None) -> str:
    """The ``prediction`` entity: the MPC's predicted positions (Np + 1, 3+) NED, or none."""
    sec, nsec = ns // 1_000_000_000, ns % 1_000_000_000
    if predicted is None:
        return _PREDICTION % (sec, nsec, "[]")
    pts = np.asarray(predicted, dtype=float)[:, [1, 0, 2]]  # NED -> ENU: (y, x, -z)
    pts[:, 2] *= -1.0
    if not np.isfinite(pts).all():
        return _PREDICTION % (sec, nsec, "[]")
    return _PREDICTION % (sec, nsec, points_json(pts))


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
