"""The vehicle's sections beyond the 4-DOF model: the plant model, thrusters as data, and the
bridge to ``uuv_dash.vehicles`` (a shipped vehicle by name, the full data a run uses).

The config's ``vehicle`` keeps the decoupled 4-DOF model's fields (mass, iz, and the surge,
sway, heave and yaw entries of added mass and damping: what the controllers' model and the
4-DOF plant use) and completes them with the 6-DOF data in fields of their own (roll and
pitch inertia and hydrodynamics, inertia products, added-mass couplings, CG, CB, buoyancy),
each defaulting to the FALCON's and left out of a document while it holds that default, so
documents written before them load and write unchanged. ``thrusters.units`` lists the
thrusters as data; empty, the FALCON layout generator (``alpha_deg``, ``lx``, ``ly``,
``f_max``) makes them.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

from uuv_dash.config.fields import ALLOCATIONS, ConfigError, Section, Vec3, Vec4, spec
from uuv_dash.vehicles import (
    DOF4,
    ThrusterUnit,
    Vehicle,
    VehicleError,
    falcon_units,
    from_dict,
    load_vehicle,
    shipped_vehicles,
    units_from_list,
)

PLANT_MODELS = ("4dof", "6dof")
Vec2 = tuple[float, float]
COUPLING_PAIRS = tuple((i, j) for i in range(6) for j in range(i + 1, 6))
"""The 15 (row, column) pairs above the diagonal of the 6 x 6 added mass, in row order."""


@dataclass(frozen=True)
class PlantConfig(Section):
    """The truth model the controllers act on (docs/plant.md)."""

    model: str = spec("4dof", choices=PLANT_MODELS,
                      help="4dof: the paper's decoupled model (the controllers' own design "
                           "model); 6dof: Fossen's rigid body with Coriolis, restoring forces "
                           "and thruster lag")
    attitude_kp: Vec2 = spec((0.0, 0.0), lo=0.0, hi=1e6, omit_default=True, unit="N m/rad",
                             help="6dof: roll and pitch hold K = -kp phi - kd p, M = -kp theta "
                                  "- kd q, where the thrusters make K and M (0: K = M = 0)")
    attitude_kd: Vec2 = spec((0.0, 0.0), lo=0.0, hi=1e6, omit_default=True,
                             unit="N m s/rad", help="6dof: the hold's rate gains (roll, pitch)")

    @property
    def attitude(self) -> tuple[float, float, float, float]:
        """(kp roll, kp pitch, kd roll, kd pitch)."""
        return (*self.attitude_kp, *self.attitude_kd)


@dataclass(frozen=True)
class ThrusterUnitConfig(Section):
    """One thruster in body axes (x forward, y starboard, z down); direction normalised."""

    name: str = spec("T1")
    position: Vec3 = spec((0.0, 0.0, 0.0), lo=-100.0, hi=100.0, unit="m")
    direction: Vec3 = spec((1.0, 0.0, 0.0), lo=-1e3, hi=1e3)
    f_min: float = spec(-127.5, lo=-1e6, hi=0.0, unit="N", help="largest reverse thrust (< 0)")
    f_max: float = spec(127.5, lo=0.0, hi=1e6, open_lo=True, unit="N")
    time_constant: float = spec(0.0, lo=0.0, hi=10.0, unit="s", help="first-order lag, 0: none")

    def _consistency(self) -> None:
        if not self.name.strip():
            raise ConfigError("name", "expected a non-empty string")
        if math.sqrt(sum(d * d for d in self.direction)) < 1e-9:
            raise ConfigError("direction", "must not be zero")
        if self.f_min > self.f_max:
            raise ConfigError("f_min", f"must not exceed f_max ({self.f_min} > {self.f_max})")
        if self.f_min >= 0.0:
            raise ConfigError("f_min", f"must be negative (the reverse thrust), got "
                                       f"{self.f_min}")

    def unit(self) -> dict[str, Any]:
        return {"name": self.name, "position": list(self.position),
                "direction": list(self.direction), "f_min": self.f_min, "f_max": self.f_max,
                "time_constant": self.time_constant}


@dataclass(frozen=True)
class VehicleConfig(Section):
    """4-DOF decoupled model of paper eq. 4 (corrected): M nu_dot + D(nu) nu = tau.

    Defaults: the assumed Saab Seaeye FALCON set of ``docs/paper.md``. Added-mass derivatives are
    negative (Fossen's convention), damping coefficients positive magnitudes; order (u, v, w, r).
    """

    mass: float = spec(60.0, lo=1.0, hi=1e5, open_lo=False, unit="kg", help="m")
    iz: float = spec(5.0, lo=0.01, hi=1e5, unit="kg m^2", help="yaw inertia Iz")
    added_mass: Vec4 = spec((-30.0, -50.0, -70.0, -4.0), lo=-1e5, hi=0.0, unit="kg, kg m^2",
                            help="X_udot, Y_vdot, Z_wdot, N_rdot")
    linear_damping: Vec4 = spec((20.0, 30.0, 40.0, 10.0), lo=0.0, hi=1e5,
                                help="X_u, Y_v, Z_w, N_r")
    quadratic_damping: Vec4 = spec((150.0, 250.0, 350.0, 40.0), lo=0.0, hi=1e5,
                                   help="X_uu, Y_vv, Z_ww, N_rr")
    # The rest of the 6-DOF data (plant.model "6dof"; docs/plant.md), the FALCON's by default
    # and left out of a document while at it, so that older documents stay as they were.
    name: str = spec("", omit_default=True, help="the shipped vehicle the data is "
                     "(falcon, bluerov2-heavy, rexrov); a document's vehicle {\"name\": NAME} "
                     "alone takes all of its data")
    ix: float = spec(2.2, lo=1e-4, hi=1e6, omit_default=True, unit="kg m^2", help="roll inertia")
    iy: float = spec(4.6, lo=1e-4, hi=1e6, omit_default=True, unit="kg m^2",
                     help="pitch inertia")
    inertia_products: Vec3 = spec((0.0, 0.0, 0.0), lo=-1e6, hi=1e6, omit_default=True,
                                  unit="kg m^2", help="entries (x, y), (x, z), (y, z) of the "
                                                      "inertia matrix about the body origin")
    added_mass_pq: Vec2 = spec((-1.5, -3.0), lo=-1e6, hi=0.0, omit_default=True,
                               unit="kg m^2", help="K_pdot, M_qdot")
    added_mass_coupling: tuple[float, ...] = spec(
        (), lo=-1e6, hi=1e6, omit_default=True,
        help="the 15 added-mass derivatives above the diagonal of the 6 x 6, row by row "
             "(empty: none)")
    damping_pq: Vec2 = spec((8.0, 12.0), lo=0.0, hi=1e6, omit_default=True, help="K_p, M_q")
    quadratic_damping_pq: Vec2 = spec((15.0, 25.0), lo=0.0, hi=1e6, omit_default=True,
                                      help="K_pp, M_qq")
    cg: Vec3 = spec((0.0, 0.0, 0.0), lo=-100.0, hi=100.0, omit_default=True, unit="m",
                    help="centre of gravity, body axes")
    cb: Vec3 = spec((0.0, 0.0, -0.05), lo=-100.0, hi=100.0, omit_default=True, unit="m",
                    help="centre of buoyancy, body axes (z down: above the CG is negative)")
    buoyancy: float = spec(0.0, lo=0.0, hi=1e8, omit_default=True, unit="N",
                           help="B = rho g V; 0: neutral (B = W = m g)")
    gravity: float = spec(9.81, lo=0.1, hi=100.0, omit_default=True, unit="m/s^2")

    def _consistency(self) -> None:
        if self.added_mass_coupling and len(self.added_mass_coupling) != len(COUPLING_PAIRS):
            raise ConfigError("added_mass_coupling", f"expected {len(COUPLING_PAIRS)} values "
                              f"or none, got {len(self.added_mass_coupling)}")


@dataclass(frozen=True)
class ThrusterConfig(Section):
    """FALCON layout: four vectored horizontal thrusters at (+-lx, +-ly), one vertical."""

    alpha_deg: float = spec(45.0, lo=5.0, hi=85.0, unit="deg",
                            help="horizontal thruster angle from the surge axis")
    lx: float = spec(0.35, lo=0.01, hi=10.0, unit="m", help="longitudinal arm")
    ly: float = spec(0.22, lo=0.01, hi=10.0, unit="m", help="lateral arm")
    f_max: float = spec(127.5, lo=0.1, hi=1e5, unit="N", help="max thrust per thruster")
    saturate: bool = spec(True, help="clip the applied thrust at +-f_max (demand is always logged)")
    units: tuple[ThrusterUnitConfig, ...] = spec(
        (), omit_default=True, help="the thrusters as data {name, position, direction, f_min, "
                                    "f_max, time_constant}; empty: the FALCON layout of "
                                    "alpha_deg, lx, ly and f_max")
    allocation: str = spec("pinv", choices=ALLOCATIONS,
                           help="pinv: B^+ tau, each thruster clipped; scaled: B^+ tau shrunk "
                                "as one vector; qp: least weighted tau error within the limits")
    allocation_weights: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.01, hi=100.0,
                                    help="W per DOF (X, Y, Z, N) of the qp allocation: a larger "
                                         "weight gives way last")



def thruster_units(units: tuple[ThrusterUnitConfig, ...], alpha_deg: float, lx: float,
                   ly: float, f_max: float) -> tuple[ThrusterUnit, ...]:
    """The run's thrusters: ``thrusters.units`` (directions normalised), or the FALCON layout
    generated from ``alpha_deg``, ``lx``, ``ly``, ``f_max`` when it is empty."""
    if not units:
        return falcon_units(alpha_deg, lx, ly, f_max)
    try:
        return units_from_list("thrusters.units", [u.unit() for u in units])
    except VehicleError as err:
        raise ConfigError(err.path, err.message) from None


def vehicle_document(v: Any, units: tuple[ThrusterUnit, ...]) -> dict[str, Any]:
    """The ``uuv_dash.vehicles`` document of a ``VehicleConfig`` ``v`` with ``units``."""
    a4, l4, q4 = v.added_mass, v.linear_damping, v.quadratic_damping
    added = [[0.0] * 6 for _ in range(6)]
    for k, i in enumerate(DOF4):
        added[i][i] = a4[k]
    added[3][3], added[4][4] = v.added_mass_pq
    for (i, j), value in zip(COUPLING_PAIRS, v.added_mass_coupling, strict=False):
        added[i][j] = added[j][i] = value
    ixy, ixz, iyz = v.inertia_products
    inertia = [[v.ix, ixy, ixz], [ixy, v.iy, iyz], [ixz, iyz, v.iz]]
    weight = v.mass * v.gravity
    return {
        "name": v.name or "falcon", "source": "",
        "vehicle": {
            "mass": v.mass, "inertia": inertia, "cg": list(v.cg), "cb": list(v.cb),
            "buoyancy": weight if v.buoyancy == 0.0 else v.buoyancy, "gravity": v.gravity,
            "added_mass": added,
            "linear_damping": [l4[0], l4[1], l4[2], *v.damping_pq, l4[3]],
            "quadratic_damping": [q4[0], q4[1], q4[2], *v.quadratic_damping_pq, q4[3]]},
        "thrusters": {"units": [u.to_dict() for u in units]},
    }


_PATHS = {"vehicle.inertia": "vehicle.inertia_products",
          "vehicle.added_mass": "vehicle.added_mass_coupling"}


@functools.lru_cache(maxsize=64)
def vehicle_of(v: Any, units: tuple[ThrusterUnit, ...]) -> Vehicle:
    """The checked 6-DOF vehicle of a ``VehicleConfig`` and its thrusters; ConfigError naming
    the config's field otherwise (positive definite inertia and mass matrix, the rank)."""
    try:
        return from_dict(vehicle_document(v, units))
    except VehicleError as err:
        path = _PATHS.get(err.path, err.path)
        raise ConfigError(path, err.message) from None


def vehicle_fields(vehicle: Vehicle) -> dict[str, Any]:
    """The ``vehicle`` fields of a config holding ``vehicle``'s data (a shipped one's)."""
    a = vehicle.added_mass
    i = vehicle.inertia
    out = dict(vehicle.dof4())
    out.update({
        "name": vehicle.name, "ix": i[0][0], "iy": i[1][1],
        "inertia_products": (i[0][1], i[0][2], i[1][2]),
        "added_mass_pq": (a[3][3], a[4][4]),
        "added_mass_coupling": tuple(a[r][c] for r, c in COUPLING_PAIRS)
        if any(a[r][c] for r, c in COUPLING_PAIRS) else (),
        "damping_pq": (vehicle.linear_damping[3], vehicle.linear_damping[4]),
        "quadratic_damping_pq": (vehicle.quadratic_damping[3], vehicle.quadratic_damping[4]),
        "cg": vehicle.cg, "cb": vehicle.cb,
        "buoyancy": 0.0 if vehicle.buoyancy == vehicle.weight else vehicle.buoyancy,
        "gravity": vehicle.gravity})
    return out


def shipped_document(name: str) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(``vehicle`` fields, ``thrusters.units`` list) of a shipped vehicle, JSON-ready;
    ConfigError naming ``vehicle.name`` for an unknown one."""
    if name not in shipped_vehicles():
        raise ConfigError("vehicle.name", f"no shipped vehicle {name!r} (shipped: "
                                          f"{', '.join(shipped_vehicles())})")
    v = load_vehicle(name)
    fields = {k: list(val) if isinstance(val, tuple) else val
              for k, val in vehicle_fields(v).items()}
    return fields, [u.to_dict() for u in v.units]


def upgrade(data: Any) -> Any:
    """A version-1 document as version 2: the same values (version 2 only added fields, each
    defaulting to what version 1 meant), then :func:`expand_vehicle`."""
    # ``type is int``: JSON true equals 1 in Python and must stay an error naming the field
    if isinstance(data, dict) and type(data.get("schema_version")) is int \
            and data["schema_version"] == 1:
        data = dict(data, schema_version=2)
    return expand_vehicle(data)


def expand_vehicle(data: Any) -> Any:
    """A document whose ``vehicle`` is only ``{"name": NAME}`` with every field of that
    shipped vehicle (and its ``thrusters.units``, unless the document gives them, and all-
    healthy ``faults.efficiency`` for its thrusters unless given); any other document as it
    is. A vehicle object with more keys is complete data: missing keys take the FALCON's
    values, as an exported config writes them."""
    if not isinstance(data, dict):
        return data
    vehicle = data.get("vehicle")
    if not isinstance(vehicle, dict) or set(vehicle) != {"name"} \
            or not isinstance(vehicle["name"], str):
        return data
    fields, units = shipped_document(vehicle["name"])
    out = dict(data)
    out["vehicle"] = fields
    thrusters = dict(out.get("thrusters") or {})
    thrusters.setdefault("units", units)
    out["thrusters"] = thrusters
    faults = dict(out.get("faults") or {})
    faults.setdefault("efficiency", [1.0] * len(thrusters["units"]))
    out["faults"] = faults
    return out


_GENERATOR = ("thrusters.alpha_deg", "thrusters.lx", "thrusters.ly", "thrusters.f_max")


def choose_vehicle(data: dict[str, Any], before: Any, values: dict[str, Any]) -> dict[str, Any]:
    """A complete config document after ``with_values`` set ``vehicle`` or ``vehicle.name``:
    when the vehicle is ``{"name": NAME}`` alone, or its name changed to a shipped vehicle's,
    the document with that vehicle's data, its ``thrusters.units`` and all-healthy
    ``faults.efficiency`` (each unless ``values`` sets it); otherwise as it is."""
    vehicle = data["vehicle"]
    name = vehicle.get("name")
    alone = set(vehicle) == {"name"}
    if not isinstance(name, str) or not (alone or (name != before
                                                   and name in shipped_vehicles())):
        return data
    fields, units = shipped_document(name)
    out = dict(data, vehicle=fields)
    if "thrusters.units" not in values:
        # the FALCON's thrusters are its generator's at the defaults (bit for bit, a test):
        # choosing it gives back the default config's form, not a list of five units
        falcon = name == "falcon" and all(k not in values for k in _GENERATOR)
        thrusters = dict(out.get("thrusters") or {}, units=[] if falcon else units)
        if falcon:
            thrusters.update({k.split(".")[1]: getattr(ThrusterConfig(), k.split(".")[1])
                              for k in _GENERATOR})
            out["vehicle"] = dict(fields, name="")
        out["thrusters"] = thrusters
    if "faults.efficiency" not in values:
        out["faults"] = dict(out.get("faults") or {}, efficiency=[1.0] * len(units))
    return out
