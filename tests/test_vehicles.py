"""Vehicles as data: the shipped files, the checks of a vehicle document, the thrust matrix."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from uuv_dash.allocation import thrust_matrix
from uuv_dash.config import ThrusterConfig, VehicleConfig
from uuv_dash.vehicles import (
    VehicleError,
    control_rows,
    falcon_units,
    from_dict,
    load_vehicle,
    shipped_vehicles,
    thrust_matrix6,
)


def test_shipped_vehicles_load_and_round_trip() -> None:
    assert shipped_vehicles() == ["bluerov2-heavy", "falcon", "rexrov"]
    for name in shipped_vehicles():
        v = load_vehicle(name)
        assert v.name == name
        doc = json.loads(json.dumps(v.to_dict()))
        assert from_dict(doc) == v


@pytest.mark.parametrize("alpha, lx, ly", [(45.0, 0.35, 0.22), (31.0, 0.35, 0.22),
                                           (5.0, 1.0, 0.3), (85.0, 0.01, 10.0),
                                           (33.3, 2.5, 0.7)])
def test_falcon_layout_generator_gives_todays_matrix_bit_for_bit(alpha: float, lx: float,
                                                                  ly: float) -> None:
    cfg = ThrusterConfig(alpha_deg=alpha, lx=lx, ly=ly)
    b6 = thrust_matrix6(falcon_units(alpha, lx, ly, cfg.f_max))
    assert control_rows(b6) == (0, 1, 2, 5)
    b4 = b6[list(control_rows(b6))]
    assert b4.tobytes() == thrust_matrix(cfg).tobytes()
    assert np.all(b6[3:5] == 0.0)  # no roll or pitch moment from a flat layout


def test_shipped_falcon_is_todays_vehicle() -> None:
    v = load_vehicle("falcon")
    cfg = ThrusterConfig()
    assert thrust_matrix6(v.units)[[0, 1, 2, 5]].tobytes() == thrust_matrix(cfg).tobytes()
    assert all(u.f_max == cfg.f_max and u.f_min == -cfg.f_max for u in v.units)
    assert all(u.time_constant == 0.0 for u in v.units)
    assert VehicleConfig(**v.dof4()) == VehicleConfig()
    assert v.buoyancy == v.weight  # neutral, as the 4-DOF model assumes


def test_bluerov2_heavy_numbers() -> None:
    v = load_vehicle("bluerov2-heavy")
    assert v.n_thrusters == 8
    assert v.weight == pytest.approx(132.57)
    assert v.buoyancy == pytest.approx(1000 * 9.82 * 0.0134)
    b6 = thrust_matrix6(v.units)
    assert control_rows(b6) == (0, 1, 2, 3, 4, 5)  # eight thrusters make roll and pitch too
    assert np.linalg.matrix_rank(b6) == 6
    # the vertical T5 at Rz(0) [0.12, 0.218, 0] pushing up: r x d = (-0.218, 0.12, 0)
    np.testing.assert_allclose(b6[:, 4], [0, 0, -1, -0.218, 0.12, 0], atol=1e-12)
    for u in v.units:
        assert math.isclose(float(np.linalg.norm(u.direction)), 1.0, rel_tol=1e-12)


def test_rexrov_is_two_orders_heavier_with_full_added_mass() -> None:
    v = load_vehicle("rexrov")
    assert v.mass == pytest.approx(1862.87)
    a = np.asarray(v.added_mass)
    assert np.count_nonzero(a - np.diag(np.diag(a))) > 0
    np.testing.assert_allclose(-np.diag(a), [779.79, 1222, 3659.9, 534.9, 842.69, 224.32])
    assert np.array_equal(a, a.T)
    assert v.mass / load_vehicle("bluerov2-heavy").mass > 100


def _bad(path: list[str | int], value: object) -> dict:
    doc = copy.deepcopy(load_vehicle("bluerov2-heavy").to_dict())
    node: dict = doc
    for key in path[:-1]:
        node = node[key]  # type: ignore[index]
    node[path[-1]] = value  # type: ignore[index]
    return doc


@pytest.mark.parametrize("path, value, field", [
    (["vehicle", "mass"], 0.0, "vehicle.mass"),
    (["vehicle", "mass"], -3.0, "vehicle.mass"),
    (["vehicle", "mass"], float("nan"), "vehicle.mass"),
    (["vehicle", "inertia"], [0.26, 0.0, 0.37], "vehicle.inertia"),
    (["vehicle", "inertia"], [0.26, float("inf"), 0.37], "vehicle.inertia[1]"),
    (["vehicle", "added_mass"], [6.36, -7.12, -18.68, -0.189, -0.135, -0.222],
     "vehicle.added_mass"),
    (["vehicle", "linear_damping"], [1, 2, 3, 4, 5], "vehicle.linear_damping"),
    (["vehicle", "quadratic_damping"], [1, 2, -3, 4, 5, 6], "vehicle.quadratic_damping[2]"),
    (["vehicle", "colour"], "blue", "vehicle.colour"),
    (["thrusters", "units", 2, "direction"], [0, 0, 0], "thrusters.units[2].direction"),
    (["thrusters", "units", 1, "f_min"], 40.0, "thrusters.units[1].f_min"),
    (["thrusters", "units", 0, "f_max"], float("nan"), "thrusters.units[0].f_max"),
    (["thrusters", "units", 3, "time_constant"], -0.1, "thrusters.units[3].time_constant"),
    (["thrusters", "units", 3, "name"], "T1", "thrusters.units[3].name"),
    (["thrusters", "units"], [], "thrusters.units"),
])
def test_bad_vehicle_names_the_field(path: list, value: object, field: str) -> None:
    with pytest.raises(VehicleError) as err:
        from_dict(_bad(path, value))
    assert err.value.path == field


def test_layout_without_yaw_is_refused_naming_units() -> None:
    doc = load_vehicle("bluerov2-heavy").to_dict()
    for u in doc["thrusters"]["units"][:4]:  # all horizontal thrusters pushing straight ahead
        u["direction"] = [1.0, 0.0, 0.0]
        u["position"] = [0.0, 0.0, 0.0]
    with pytest.raises(VehicleError) as err:
        from_dict(doc)
    assert err.value.path == "thrusters.units" and "rank" in err.value.message


def test_direction_is_normalised() -> None:
    doc = load_vehicle("bluerov2-heavy").to_dict()
    doc["thrusters"]["units"][4]["direction"] = [0.0, 0.0, -3.0]
    assert from_dict(doc).units[4].direction == (0.0, 0.0, -1.0)


def test_unknown_vehicle_name_lists_the_shipped_ones() -> None:
    with pytest.raises(VehicleError, match="bluerov2-heavy, falcon, rexrov") as err:
        load_vehicle("nautilus")
    assert err.value.path == "vehicle.name"
