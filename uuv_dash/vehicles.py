"""Vehicles as data: rigid body, added mass, damping and thrusters, read from JSON and checked.

A vehicle document (the shipped ones are in ``uuv_dash/data/vehicles/``, docs/plant.md cites
their sources) has the same two parts a run config has::

    {"name": "...", "source": "...",
     "vehicle": {"mass": kg, "inertia": [Ix, Iy, Iz] or 3 x 3 (kg m^2, about the CO),
                 "cg": [3] m, "cb": [3] m, "volume": m^3 or "buoyancy": N,
                 "rho": kg/m^3, "gravity": m/s^2,
                 "added_mass": [6] or 6 x 6, "linear_damping": [6], "quadratic_damping": [6]},
     "thrusters": {"units": [{"name", "position": [3] m, "direction": [3],
                              "f_min": N, "f_max": N, "time_constant": s}, ...]}}

Body axes are Fossen's: x forward, y starboard, z down, origin CO (the point the state refers
to); DOF order (u, v, w, p, q, r). Added mass follows the config's (Fossen's) sign convention:
the hydrodynamic derivatives X_udot, ..., N_rdot, negative, so M_A = -added_mass; a 6 x 6 is the
full matrix of derivatives (it must be symmetric to 1e-3 of its largest entry and is then
symmetrised, as Fossen's m2c does). Damping values are positive magnitudes:
D(nu_r) nu_r = (D_lin + D_quad |nu_r|) nu_r per DOF.

A thruster's direction is normalised on loading (a direction within 1e-12 of unit length is
kept as written, so a generated layout keeps its trigonometric values bit for bit). Its force
f lies in [f_min, f_max] with f_min < 0 < f_max (a reverse thrust smaller than the forward one
is common); ``time_constant`` T > 0 is a first-order lag f_dot = (f_cmd - f) / T, 0 none.

Errors are :class:`VehicleError` with the dotted field path (``vehicle.mass``,
``thrusters.units[2].direction``); this module imports nothing of the package, so that the
config can build on it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

Array = np.ndarray
VEHICLE_DIR = Path(__file__).resolve().parent / "data" / "vehicles"
DOF4 = (0, 1, 2, 5)
"""Indices of surge, sway, heave and yaw in the 6-DOF order: the DOFs the controllers command."""
UNIT_KEYS = ("name", "position", "direction", "f_min", "f_max", "time_constant")
MAX_THRUSTERS = 32
VEHICLE_KEYS = ("mass", "inertia", "cg", "cb", "volume", "buoyancy", "rho", "gravity",
                "added_mass", "linear_damping", "quadratic_damping")


class VehicleError(ValueError):
    """Invalid vehicle data; ``path`` is the dotted field path."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


@dataclass(frozen=True)
class ThrusterUnit:
    """One thruster: body-axes position (m) and unit direction, limits (N), lag (s)."""

    name: str
    position: tuple[float, float, float]
    direction: tuple[float, float, float]
    f_min: float
    f_max: float
    time_constant: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "position": list(self.position),
                "direction": list(self.direction), "f_min": self.f_min, "f_max": self.f_max,
                "time_constant": self.time_constant}


@dataclass(frozen=True)
class Vehicle:
    """A checked vehicle. Matrices are tuples of rows (hashable, exact JSON round trip)."""

    name: str
    source: str
    mass: float
    inertia: tuple[tuple[float, ...], ...]
    cg: tuple[float, float, float]
    cb: tuple[float, float, float]
    buoyancy: float
    rho: float
    gravity: float
    added_mass: tuple[tuple[float, ...], ...]
    linear_damping: tuple[float, ...]
    quadratic_damping: tuple[float, ...]
    units: tuple[ThrusterUnit, ...]

    @property
    def weight(self) -> float:
        """W = m g (N)."""
        return self.mass * self.gravity

    @property
    def n_thrusters(self) -> int:
        return len(self.units)

    def m_rb(self) -> Array:
        """Rigid-body inertia about the CO, (6, 6) (Fossen 2021 eq. 3.44)."""
        m, rg = self.mass, np.asarray(self.cg)
        s = skew(rg)
        ig = np.asarray(self.inertia)
        out = np.zeros((6, 6))
        out[:3, :3] = m * np.eye(3)
        out[:3, 3:] = -m * s
        out[3:, :3] = m * s
        out[3:, 3:] = ig
        return out

    def m_a(self) -> Array:
        """Added-mass matrix M_A = -added_mass, (6, 6), symmetric positive semi-definite."""
        return -np.asarray(self.added_mass, dtype=float)

    def dof4(self) -> dict[str, Any]:
        """The decoupled 4-DOF model's parameters (the run config's ``vehicle`` fields): the
        diagonal entries of surge, sway, heave and yaw."""
        a = np.asarray(self.added_mass)
        return {"mass": self.mass, "iz": self.inertia[2][2],
                "added_mass": tuple(float(a[i, i]) for i in DOF4),
                "linear_damping": tuple(self.linear_damping[i] for i in DOF4),
                "quadratic_damping": tuple(self.quadratic_damping[i] for i in DOF4)}

    def to_dict(self) -> dict[str, Any]:
        """The vehicle document (``from_dict(v.to_dict()) == v``)."""
        diag_i = _is_diag(self.inertia)
        diag_a = _is_diag(self.added_mass)
        body = {
            "mass": self.mass,
            "inertia": [self.inertia[i][i] for i in range(3)] if diag_i
            else [list(r) for r in self.inertia],
            "cg": list(self.cg), "cb": list(self.cb), "buoyancy": self.buoyancy,
            "rho": self.rho, "gravity": self.gravity,
            "added_mass": [self.added_mass[i][i] for i in range(6)] if diag_a
            else [list(r) for r in self.added_mass],
            "linear_damping": list(self.linear_damping),
            "quadratic_damping": list(self.quadratic_damping),
        }
        return {"name": self.name, "source": self.source, "vehicle": body,
                "thrusters": {"units": [u.to_dict() for u in self.units]}}


def skew(a: Array) -> Array:
    """S(a), (3, 3), with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _is_diag(rows: tuple[tuple[float, ...], ...]) -> bool:
    return all(rows[i][j] == 0.0 for i in range(len(rows)) for j in range(len(rows)) if i != j)


# ---------------------------------------------------------------------------------------------
# Thruster geometry
# ---------------------------------------------------------------------------------------------


def thrust_matrix6(units: tuple[ThrusterUnit, ...]) -> Array:
    """B, shape (6, N): thruster forces (N) -> tau = [X, Y, Z, K, M, N]; column [d; r x d].

    The cross product is written out in the order x*dy - y*dx etc., so a generated FALCON
    layout gives today's 4 x 5 matrix (rows X, Y, Z, N) bit for bit."""
    out = np.zeros((6, len(units)))
    for i, t in enumerate(units):
        (x, y, z), (dx, dy, dz) = t.position, t.direction
        out[:, i] = (dx, dy, dz, y * dz - z * dy, z * dx - x * dz, x * dy - y * dx)
    return out


def control_rows(b6: Array) -> tuple[int, ...]:
    """Rows of B the allocation matches: X, Y, Z and N (what the controllers command), and K
    and M too where the thrusters can produce them independently (each raises B's rank): there
    the allocation holds them at zero. The FALCON's thrusters make no roll or pitch moment:
    (0, 1, 2, 5). The BlueROV2 Heavy's eight make both: (0, 1, 2, 3, 4, 5)."""
    rows = list(DOF4)
    rank = int(np.linalg.matrix_rank(b6[rows]))
    for extra in (3, 4):
        trial = sorted([*rows, extra])
        r = int(np.linalg.matrix_rank(b6[trial]))
        if r > rank:
            rows, rank = trial, r
    return tuple(rows)


def check_rank(units: tuple[ThrusterUnit, ...], path: str = "thrusters.units") -> None:
    """Refuse a layout that cannot produce X, Y, Z and N independently (rank < 4)."""
    rank = int(np.linalg.matrix_rank(thrust_matrix6(units)[list(DOF4)]))
    if rank < 4:
        raise VehicleError(path, f"the thrusters cannot produce X, Y, Z and N independently "
                                 f"(rank {rank} < 4)")


def falcon_units(alpha_deg: float, lx: float, ly: float, f_max: float) -> tuple[ThrusterUnit,
                                                                                 ...]:
    """The FALCON's five thrusters from the layout generator's ``alpha_deg``, ``lx``, ``ly``
    (docs/paper.md): T1 front-port (+lx, -ly), T2 front-starboard (+lx, +ly), T3 rear-starboard
    (-lx, +ly), T4 rear-port (-lx, -ly), each at +-alpha from the surge axis, T5 central and
    vertical (thrust down, +Z); limits +-f_max, no lag."""
    a = np.deg2rad(alpha_deg)
    c, s = float(np.cos(a)), float(np.sin(a))
    layout = (("T1", (lx, -ly), (c, s)), ("T2", (lx, ly), (c, -s)),
              ("T3", (-lx, ly), (c, s)), ("T4", (-lx, -ly), (c, -s)))
    units = [ThrusterUnit(n, (float(px), float(py), 0.0), (dx, dy, 0.0), -f_max, f_max)
             for n, (px, py), (dx, dy) in layout]
    units.append(ThrusterUnit("T5", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), -f_max, f_max))
    return tuple(units)


# ---------------------------------------------------------------------------------------------
# Reading and checking
# ---------------------------------------------------------------------------------------------


def _number(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise VehicleError(path, f"expected a number, got {value!r}"[:120])
    if not math.isfinite(value):
        raise VehicleError(path, f"must be finite, got {value!r}")
    return float(value)


def _vector(path: str, value: Any, n: int) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise VehicleError(path, f"expected a list of {n} numbers")
    return tuple(_number(f"{path}[{i}]", x) for i, x in enumerate(value))


def _square(path: str, value: Any, n: int) -> tuple[tuple[float, ...], ...]:
    """A list of n numbers (a diagonal) or an n x n list of rows."""
    if isinstance(value, (list, tuple)) and value and isinstance(value[0], (list, tuple)):
        if len(value) != n:
            raise VehicleError(path, f"expected {n} numbers or {n} rows of {n}")
        rows = [_vector(f"{path}[{i}]", r, n) for i, r in enumerate(value)]
        a = np.array(rows)
        scale = max(float(np.abs(a).max()), 1e-300)
        if float(np.abs(a - a.T).max()) > 1e-3 * scale:
            raise VehicleError(path, "must be symmetric")
        a = 0.5 * (a + a.T)
        return tuple(tuple(float(x) for x in r) for r in a)
    d = _vector(path, value, n)
    return tuple(tuple(d[i] if i == j else 0.0 for j in range(n)) for i in range(n))


def _unknown(path: str, doc: dict[str, Any], allowed: tuple[str, ...]) -> None:
    for key in doc:
        if key not in allowed:
            where = f"{path}.{key}" if path else key
            raise VehicleError(where, f"unknown key (expected one of {', '.join(allowed)})")


def _object(path: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise VehicleError(path, "expected an object")
    return value


def unit_from_dict(path: str, doc: Any) -> ThrusterUnit:
    """One thruster of ``thrusters.units`` (``path`` names it in errors)."""
    doc = _object(path, doc)
    _unknown(path, doc, UNIT_KEYS)
    for key in UNIT_KEYS[:5]:
        if key not in doc:
            raise VehicleError(f"{path}.{key}", "missing")
    name = doc["name"]
    if not isinstance(name, str) or not name.strip():
        raise VehicleError(f"{path}.name", "expected a non-empty string")
    pos = _vector(f"{path}.position", doc["position"], 3)
    d = _vector(f"{path}.direction", doc["direction"], 3)
    norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if norm < 1e-9:
        raise VehicleError(f"{path}.direction", "must not be zero")
    if abs(norm - 1.0) > 1e-12:
        d = (d[0] / norm, d[1] / norm, d[2] / norm)
    f_min = _number(f"{path}.f_min", doc["f_min"])
    f_max = _number(f"{path}.f_max", doc["f_max"])
    if f_max <= 0.0:
        raise VehicleError(f"{path}.f_max", f"must be positive, got {f_max}")
    if f_min > f_max:
        raise VehicleError(f"{path}.f_min", f"must not exceed f_max ({f_min} > {f_max})")
    if f_min >= 0.0:
        raise VehicleError(f"{path}.f_min", f"must be negative (the reverse thrust), got {f_min}")
    tc = _number(f"{path}.time_constant", doc.get("time_constant", 0.0))
    if tc < 0.0:
        raise VehicleError(f"{path}.time_constant", f"must be >= 0, got {tc}")
    return ThrusterUnit(name, pos, d, f_min, f_max, tc)  # type: ignore[arg-type]


def units_from_list(path: str, value: Any) -> tuple[ThrusterUnit, ...]:
    """``thrusters.units``: a non-empty list of thrusters with distinct names."""
    if not isinstance(value, (list, tuple)) or not value:
        raise VehicleError(path, "expected a non-empty list of thrusters")
    if len(value) > MAX_THRUSTERS:
        raise VehicleError(path, f"at most {MAX_THRUSTERS} thrusters, got {len(value)}")
    units = tuple(unit_from_dict(f"{path}[{i}]", u) for i, u in enumerate(value))
    names = [u.name for u in units]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise VehicleError(f"{path}[{i}].name", f"duplicate thruster name {n!r}")
    return units


def body_from_dict(doc: Any, path: str = "vehicle") -> dict[str, Any]:
    """The checked rigid body, added mass and damping of a ``vehicle`` object (a dict of the
    :class:`Vehicle` fields of the same names)."""
    doc = _object(path, doc)
    _unknown(path, doc, VEHICLE_KEYS)
    for key in ("mass", "inertia", "cg", "cb", "added_mass", "linear_damping",
                "quadratic_damping"):
        if key not in doc:
            raise VehicleError(f"{path}.{key}", "missing")
    mass = _number(f"{path}.mass", doc["mass"])
    if mass <= 0.0:
        raise VehicleError(f"{path}.mass", f"must be positive, got {mass}")
    inertia = _square(f"{path}.inertia", doc["inertia"], 3)
    if min(inertia[i][i] for i in range(3)) <= 0.0 \
            or float(np.linalg.eigvalsh(np.array(inertia)).min()) <= 0.0:
        raise VehicleError(f"{path}.inertia", "must be positive definite")
    rho = _number(f"{path}.rho", doc.get("rho", 1025.0))
    gravity = _number(f"{path}.gravity", doc.get("gravity", 9.81))
    for key, v in (("rho", rho), ("gravity", gravity)):
        if v <= 0.0:
            raise VehicleError(f"{path}.{key}", f"must be positive, got {v}")
    if ("volume" in doc) == ("buoyancy" in doc):
        raise VehicleError(f"{path}.volume", "give exactly one of volume (m^3) and buoyancy (N)")
    if "volume" in doc:
        volume = _number(f"{path}.volume", doc["volume"])
        if volume <= 0.0:
            raise VehicleError(f"{path}.volume", f"must be positive, got {volume}")
        buoyancy = rho * gravity * volume
    else:
        buoyancy = _number(f"{path}.buoyancy", doc["buoyancy"])
        if buoyancy < 0.0:
            raise VehicleError(f"{path}.buoyancy", f"must be >= 0, got {buoyancy}")
    added = _square(f"{path}.added_mass", doc["added_mass"], 6)
    if float(np.linalg.eigvalsh(-np.array(added)).min()) < -1e-9 * max(
            1.0, float(np.abs(np.array(added)).max())):
        raise VehicleError(f"{path}.added_mass", "-added_mass (M_A) must be positive "
                                                 "semi-definite (derivatives are negative)")
    lin = _vector(f"{path}.linear_damping", doc["linear_damping"], 6)
    quad = _vector(f"{path}.quadratic_damping", doc["quadratic_damping"], 6)
    for key, vals in (("linear_damping", lin), ("quadratic_damping", quad)):
        for i, v in enumerate(vals):
            if v < 0.0:
                raise VehicleError(f"{path}.{key}[{i}]", f"must be >= 0 (a magnitude), got {v}")
    return {"mass": mass, "inertia": inertia, "cg": _vector(f"{path}.cg", doc["cg"], 3),
            "cb": _vector(f"{path}.cb", doc["cb"], 3), "buoyancy": buoyancy, "rho": rho,
            "gravity": gravity, "added_mass": added, "linear_damping": lin,
            "quadratic_damping": quad}


def from_dict(doc: Any) -> Vehicle:
    """A :class:`Vehicle` from its document (see the module docstring); VehicleError if bad."""
    doc = _object("", doc)
    _unknown("", doc, ("name", "source", "vehicle", "thrusters"))
    name = doc.get("name", "custom")
    if not isinstance(name, str) or not name:
        raise VehicleError("name", "expected a non-empty string")
    source = doc.get("source", "")
    if not isinstance(source, str):
        raise VehicleError("source", "expected a string")
    body = body_from_dict(doc.get("vehicle"))
    thrusters = _object("thrusters", doc.get("thrusters"))
    _unknown("thrusters", thrusters, ("units",))
    units = units_from_list("thrusters.units", thrusters.get("units"))
    vehicle = Vehicle(name=name, source=source, units=units, **body)
    m = vehicle.m_rb() + vehicle.m_a()
    if float(np.linalg.eigvalsh(0.5 * (m + m.T)).min()) <= 0.0:
        raise VehicleError("vehicle.added_mass", "M_RB + M_A must be positive definite")
    check_rank(units)
    return vehicle


def shipped_vehicles() -> list[str]:
    """Names of the vehicles shipped with the package, sorted."""
    return sorted(p.stem for p in VEHICLE_DIR.glob("*.json"))


@cache
def load_vehicle(name: str) -> Vehicle:
    """A shipped vehicle by name (``falcon``, ``bluerov2-heavy``, ``rexrov``)."""
    path = VEHICLE_DIR / f"{name}.json"
    if not name or "/" in name or not path.is_file():
        raise VehicleError("vehicle.name", f"no shipped vehicle {name!r} (shipped: "
                                           f"{', '.join(shipped_vehicles())})")
    return from_dict(json.loads(path.read_text(encoding="utf-8")))


HULL_FILL = 0.3
"""Share of its bounding box an ROV's displaced volume fills (frame, foam and housings leave
most of it open water): sets a drawn hull's height."""


def hull_box(v: Vehicle) -> tuple[Array, Array]:
    """A box standing for the hull in drawings, from the vehicle's data alone: its centre (3,)
    and size (length, width, height) (3,) in body axes, m.

    Length and width span the thrusters with a margin of 0.3 times the largest horizontal
    half-extent on each side; the height holds the thrusters and the displaced volume
    B / (rho g) at :data:`HULL_FILL` of the box. The BlueROV2 Heavy comes out 0.44 x 0.57 x
    0.18 m (the maker's 0.46 x 0.58 x 0.25), the RexROV 2.3 x 1.6 x 1.7 m, the FALCON
    0.91 x 0.65 x 0.33 m (its brochure 1.0 x 0.6 x 0.5)."""
    pos = np.array([u.position for u in v.units], dtype=float)
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    half = np.maximum(np.abs(lo), np.abs(hi))
    pad = 0.3 * float(max(half[0], half[1]))
    length, width = 2.0 * half[0] + 2.0 * pad, 2.0 * half[1] + 2.0 * pad
    volume = v.buoyancy / (v.rho * v.gravity)
    height = max(float(hi[2] - lo[2]) + pad, volume / (HULL_FILL * length * width))
    centre = np.array([0.0, 0.0, (lo[2] + hi[2]) / 2.0])
    return centre, np.array([length, width, height])
