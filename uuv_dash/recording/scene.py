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


def thrust_rgb(t: float) -> tuple[float, float, float]:
    """Green below 0.6 of the limit, amber at 0.85, red from 1 (as the dashboard draws)."""
    m = abs(t) if math.isfinite(t) else 0.0
    if m <= 0.6:
        return (0.16, 0.71, 0.27)
    if m < 1.0:
        return (1.0, 0.67, 0.0) if m < 0.85 else (1.0, 0.35, 0.0)
    return (0.86, 0.12, 0.12)


def vehicle_entity(ns: int, pos: Array, direction: Array, thrust: Array) -> dict[str, Any]:
    """The hull and the thrusters' arrows for normalised demands ``thrust`` (n,)."""
    hull = {"pose": fg.IDENTITY, "size": dict(zip("xyz", HULL, strict=True)),
            "color": fg.color(HULL_YELLOW, 0.35)}
    arrows = []
    for p, d, t in zip(pos, direction, np.asarray(thrust, dtype=float), strict=True):
        t = t if math.isfinite(t) else 0.0
        length = min(max(abs(t) * ARROW_PER_UNIT, ARROW_MIN), ARROW_MAX)
        arrows.append({"pose": {"position": fg.xyz(p),
                                "orientation": _turn_from_x(d if t >= 0 else -d)},
                       "shaft_length": 0.75 * length, "shaft_diameter": 0.03,
                       "head_length": 0.25 * length, "head_diameter": 0.07,
                       "color": fg.color(thrust_rgb(t))})
    return fg.entity(ns, fg.VEHICLE, "vehicle", cubes=[hull], arrows=arrows)


def reference_entity(ns: int, path_ned: Array) -> dict[str, Any]:
    return fg.entity(ns, fg.WORLD, "reference",
                     lines=[fg.line(fg.enu(path_ned), REF_GREY, 0.02)])


def prediction_entity(ns: int, predicted: Array | None) -> dict[str, Any]:
    pts = [] if predicted is None else fg.enu(np.asarray(predicted)[:, :3])
    return fg.entity(ns, fg.WORLD, "prediction", lines=[fg.line(pts, PRED_ORANGE, 0.03)])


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
