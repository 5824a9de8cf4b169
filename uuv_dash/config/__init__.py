"""Run configuration: frozen dataclasses, validation that names the field, exact JSON round-trip.

A whole closed-loop run is described by one :class:`RunConfig`. Every section is a frozen
dataclass whose fields carry their own limits (``lo``/``hi``), unit and help text in the field
metadata, so validation, the CLI's ``--set`` and the dashboard's widgets all read one source.

JSON rules (see ``docs/config.md``):

* unknown keys, wrong types, NaN/inf, out-of-range and inconsistent values are errors
  (:class:`ConfigError`, whose ``path`` names the field, e.g. ``limits.nu_min[2]``);
* ``loads(dumps(cfg)) == cfg`` for every valid config, and ``dumps`` is deterministic;
* a missing key takes its default, so a preset only needs to say what differs.

All quantities are SI with angles in radians, except ``thrusters.alpha_deg``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, Union

from uuv_dash.controllers import CONTROLLER_NAMES

SCHEMA_VERSION = 1
MAX_DOCUMENT_BYTES = 1_000_000
MAX_LIST_LENGTH = 2000

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Vec5 = tuple[float, float, float, float, float]
DOF_NAMES = ("u", "v", "w", "r")
CONTROLLERS = CONTROLLER_NAMES
"""The registered controller names, live (``uuv_dash.controllers``): a controller registered
later (a plugin, a test) is a valid ``controller`` value from then on."""
ALLOCATIONS = ("pinv", "scaled", "qp")
N_THRUSTERS = 5


class ConfigError(ValueError):
    """An invalid configuration. ``path`` is the dotted field path (``""`` for the document)."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)

    def under(self, prefix: str) -> ConfigError:
        """The same error seen from a parent section called ``prefix``."""
        if not prefix:
            return self
        joined = prefix if not self.path else (
            f"{prefix}{self.path}" if self.path.startswith("[") else f"{prefix}.{self.path}"
        )
        return ConfigError(joined, self.message)


def spec(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    open_lo: bool = False,
    choices: typing.Sequence[str] | None = None,
    length: int | None = None,
    unit: str = "",
    help: str = "",
    log: bool = False,
    omit_default: bool = False,
) -> Any:
    """A dataclass field with validation metadata (bounds are inclusive unless ``open_lo``).

    ``log`` marks a weight or gain whose useful values span decades: searches (``tune``,
    ``sweep --sample``) draw it on a log scale. ``omit_default``: ``to_dict`` leaves the
    field out while it holds its default, so that documents written before the field existed
    stay in canonical form."""
    meta = {"lo": lo, "hi": hi, "open_lo": open_lo, "choices": choices, "length": length,
            "unit": unit, "help": help, "log": log, "omit_default": omit_default}
    if dataclasses.is_dataclass(default):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


def field_meta(cls: type, name: str) -> dict[str, Any]:
    """Validation metadata of field ``name`` of section ``cls`` (for widgets and messages)."""
    return dict(next(f for f in dataclasses.fields(cls) if f.name == name).metadata)


# ---------------------------------------------------------------------------------------------
# Field checking shared by construction and loading
# ---------------------------------------------------------------------------------------------


def _fmt(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_number(path: str, value: Any, meta: dict[str, Any], integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        kind = "an integer" if integer else "a number"
        raise ConfigError(path, f"expected {kind}, got {_fmt(value)}")
    if integer and not isinstance(value, int):
        if not (isinstance(value, float) and value.is_integer()):
            raise ConfigError(path, f"expected an integer, got {_fmt(value)}")
        value = int(value)
    if not integer:
        try:
            value = float(value)
        except OverflowError:  # an integer literal beyond the float range
            raise ConfigError(path, f"must be finite, got {_fmt(value)}") from None
        if not math.isfinite(value):
            raise ConfigError(path, f"must be finite, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and (value < lo or (meta.get("open_lo") and value == lo)):
        rel = ">" if meta.get("open_lo") else ">="
        raise ConfigError(path, f"must be {rel} {lo:g}, got {_fmt(value)}")
    if hi is not None and value > hi:
        raise ConfigError(path, f"must be <= {hi:g}, got {_fmt(value)}")
    return value


def _check_value(path: str, tp: Any, value: Any, meta: dict[str, Any]) -> Any:
    """Check (and normalise: list -> tuple, int -> float) one value against type ``tp``."""
    origin = typing.get_origin(tp)
    if tp is float:
        return _check_number(path, value, meta, integer=False)
    if tp is int:
        return _check_number(path, value, meta, integer=True)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_fmt(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_fmt(value)}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ConfigError(path, f"must be one of {', '.join(choices)}; got {_fmt(value)}")
        if len(value) > 10_000:
            raise ConfigError(path, "string is too long (over 10000 characters)")
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            raise ConfigError(path, "string is not valid Unicode (lone surrogate)") from None
        return value
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(path, f"must be {typing.get_args(tp)[0]!r}, got {_fmt(value)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {_fmt(value)}")
        if len(value) > MAX_LIST_LENGTH:
            raise ConfigError(path, f"list is too long ({len(value)} > {MAX_LIST_LENGTH})")
        if len(args) == 2 and args[1] is Ellipsis:
            item_tp, n = args[0], meta.get("length")
        else:
            item_tp, n = args[0], len(args)
        if n is not None and len(value) != n:
            raise ConfigError(path, f"expected {n} values, got {len(value)}")
        inner = dict(meta, length=None)
        return tuple(_check_value(f"{path}[{i}]", item_tp, v, inner) for i, v in enumerate(value))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, tp):
            raise ConfigError(path, f"expected a {tp.__name__} section, got {_fmt(value)}")
        return value
    if origin in (Union, types.UnionType):
        if not isinstance(value, typing.get_args(tp)):
            raise ConfigError(path, f"expected a reference section, got {_fmt(value)}")
        return value
    raise TypeError(f"unsupported config type {tp!r} at {path}")  # programming error


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """Resolved field types of a section (cached: resolving them dominated validation time)."""
    return typing.get_type_hints(cls)


class Section:
    """Mixin: type and range checks of every field at construction, then ``_consistency``."""

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = _check_value(f.name, hints[f.name], getattr(self, f.name), dict(f.metadata))
            object.__setattr__(self, f.name, value)
        self._consistency()

    def _consistency(self) -> None:
        """Cross-field checks; raise ConfigError with the field path relative to this section."""


# ---------------------------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------------------------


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


@dataclass(frozen=True)
class ThrusterConfig(Section):
    """FALCON layout: four vectored horizontal thrusters at (+-lx, +-ly), one vertical."""

    alpha_deg: float = spec(45.0, lo=5.0, hi=85.0, unit="deg",
                            help="horizontal thruster angle from the surge axis")
    lx: float = spec(0.35, lo=0.01, hi=10.0, unit="m", help="longitudinal arm")
    ly: float = spec(0.22, lo=0.01, hi=10.0, unit="m", help="lateral arm")
    f_max: float = spec(127.5, lo=0.1, hi=1e5, unit="N", help="max thrust per thruster")
    saturate: bool = spec(True, help="clip the applied thrust at +-f_max (demand is always logged)")
    allocation: str = spec("pinv", choices=ALLOCATIONS,
                           help="pinv: B^+ tau, each thruster clipped; scaled: B^+ tau shrunk "
                                "as one vector; qp: least weighted tau error within the limits")
    allocation_weights: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.01, hi=100.0,
                                    help="W per DOF (X, Y, Z, N) of the qp allocation: a larger "
                                         "weight gives way last")


@dataclass(frozen=True)
class SpiralReference(Section):
    """Helix x = cx + R sin(w t), y = cy - R cos(w t), z = cz + c t, psi = w t (Sec. IV.1)."""

    kind: Literal["spiral"] = "spiral"
    radius: float = spec(1.0, lo=0.01, hi=1e3, unit="m")
    omega: float = spec(0.5, lo=-10.0, hi=10.0, unit="rad/s")
    climb_rate: float = spec(0.1, lo=-10.0, hi=10.0, unit="m/s")
    center: Vec3 = spec((0.0, 0.0, 0.0), lo=-1e4, hi=1e4, unit="m")

    def _consistency(self) -> None:
        if self.omega == 0.0:
            raise ConfigError("omega", "must be non-zero (a spiral needs a turn rate)")


@dataclass(frozen=True)
class WaypointsReference(Section):
    """Straight segments through ``points`` at ``speeds`` (one per segment, or one for all).

    Heading ``path`` points along each segment's horizontal direction (it jumps at corners, as in
    the paper's polyline); ``fixed`` holds ``heading``. After the last point the reference holds it.
    """

    kind: Literal["waypoints"] = "waypoints"
    points: tuple[Vec3, ...] = spec(((0.0, 0.0, 0.0), (5.0, 0.0, 0.0)), lo=-1e4, hi=1e4,
                                    unit="m")
    speeds: tuple[float, ...] = spec((0.5,), lo=0.0, hi=20.0, open_lo=True, unit="m/s")
    heading_mode: str = spec("path", choices=("path", "fixed"))
    heading: float = spec(0.0, lo=-100.0, hi=100.0, unit="rad", help="used when fixed")

    def _consistency(self) -> None:
        if len(self.points) < 2:
            raise ConfigError("points", f"needs at least 2 points, got {len(self.points)}")
        n_seg = len(self.points) - 1
        if len(self.speeds) not in (1, n_seg):
            raise ConfigError("speeds", f"needs 1 or {n_seg} values, got {len(self.speeds)}")
        for i in range(n_seg):
            if self.points[i] == self.points[i + 1]:
                raise ConfigError(f"points[{i + 1}]", "repeats the previous point")


@dataclass(frozen=True)
class LawnmowerReference(Section):
    """Survey pattern: ``lanes`` parallel lanes along x, ``lane_spacing`` apart in y."""

    kind: Literal["lawnmower"] = "lawnmower"
    origin: Vec3 = spec((0.0, 0.0, 1.0), lo=-1e4, hi=1e4, unit="m")
    lane_length: float = spec(8.0, lo=0.1, hi=1e4, unit="m")
    lane_spacing: float = spec(2.0, lo=0.1, hi=1e3, unit="m")
    lanes: int = spec(4, lo=1, hi=200)
    speed: float = spec(0.5, lo=0.01, hi=20.0, unit="m/s")


ReferenceConfig = SpiralReference | WaypointsReference | LawnmowerReference
REFERENCE_KINDS: dict[str, type] = {
    "spiral": SpiralReference, "waypoints": WaypointsReference, "lawnmower": LawnmowerReference,
}


@dataclass(frozen=True)
class InitialState(Section):
    """Initial pose eta = (x, y, z, psi), earth frame, and velocity nu = (u, v, w, r), body."""

    eta: Vec4 = spec((0.0, 0.0, 0.0, 0.0), lo=-1e4, hi=1e4, unit="m, rad")
    nu: Vec4 = spec((0.0, 0.0, 0.0, 0.0), lo=-20.0, hi=20.0, unit="m/s, rad/s")


@dataclass(frozen=True)
class MpcConfig(Section):
    """Kinematic MPC on velocity increments (paper eqs. 8-19). ``sample_time`` is the outer-loop
    period T of every outer controller (MPC, backstepping), so comparisons are like for like."""

    np: int = spec(10, lo=1, hi=100, help="prediction horizon Np (samples)")
    nc: int = spec(5, lo=1, hi=100, help="control horizon Nc (free increments)")
    q: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.0, hi=1e8, help="weights on x, y, z, psi",
                   log=True)
    r: Vec4 = spec((20.0, 20.0, 10.0, 5.0), lo=1e-9, hi=1e8, help="weight on du, dv, dw, dr",
                   log=True)
    sample_time: float = spec(0.1, lo=0.005, hi=2.0, unit="s", help="control period T")

    def _consistency(self) -> None:
        if self.nc > self.np:
            raise ConfigError("nc", f"must be <= np ({self.np}), got {self.nc}")


@dataclass(frozen=True)
class SmcConfig(Section):
    """Adaptive sliding-mode velocity loop (eqs. 20-26; implementable form in docs/paper.md)."""

    lam: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.01, hi=1e3, unit="1/s", help="Lambda", log=True)
    k: Vec4 = spec((90.0, 110.0, 130.0, 9.0), lo=0.0, hi=1e7, help="K, N/(m/s), Nm/(rad/s)",
                   log=True)
    gamma: Vec4 = spec((22.5, 27.5, 32.5, 2.25), lo=0.0, hi=1e7, help="adaptation Gamma",
                       log=True)
    feedforward: bool = spec(True, help="use the command's rate nu_c_dot in tau_eq")
    command_hold: str = spec("ramp", choices=("ramp", "step"),
                             help="ramp: interpolate nu_c across the period; step: hold it")


@dataclass(frozen=True)
class LimitsConfig(Section):
    """Velocity command limits of Table 1: absolute (nu) and per-sample change (dnu); u, v, w, r."""

    nu_min: Vec4 = spec((-3.0, -2.0, -2.0, -2.0), lo=-50.0, hi=50.0, unit="m/s, rad/s")
    nu_max: Vec4 = spec((3.0, 2.0, 2.0, 2.0), lo=-50.0, hi=50.0, unit="m/s, rad/s")
    dnu_min: Vec4 = spec((-0.5, -0.25, -0.25, -0.25), lo=-50.0, hi=50.0, help="per sample")
    dnu_max: Vec4 = spec((0.5, 0.25, 0.25, 0.25), lo=-50.0, hi=50.0, help="per sample")

    def _consistency(self) -> None:
        for i in range(4):
            if not self.nu_min[i] < self.nu_max[i]:
                raise ConfigError(f"nu_min[{i}]", f"must be < nu_max[{i}] ({self.nu_max[i]:g}), "
                                                  f"got {self.nu_min[i]:g}")
            if not self.dnu_min[i] < 0.0:
                raise ConfigError(f"dnu_min[{i}]", f"must be < 0, got {self.dnu_min[i]:g}")
            if not self.dnu_max[i] > 0.0:
                raise ConfigError(f"dnu_max[{i}]", f"must be > 0, got {self.dnu_max[i]:g}")


@dataclass(frozen=True)
class BacksteppingConfig(Section):
    """Kinematic backstepping gains k1 (x, y), k2 (z), k3 (psi); the paper uses 12 for all."""

    k: Vec3 = spec((12.0, 12.0, 12.0), lo=0.0, hi=1e4, unit="1/s", log=True)


@dataclass(frozen=True)
class PidConfig(Section):
    """Force-level PID on the earth-frame pose error (paper: kp = 100, ki = 5, kd = 1)."""

    kp: Vec4 = spec((100.0, 100.0, 100.0, 100.0), lo=0.0, hi=1e7, log=True)
    ki: Vec4 = spec((5.0, 5.0, 5.0, 5.0), lo=0.0, hi=1e7, log=True)
    kd: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.0, hi=1e7, log=True)


@dataclass(frozen=True)
class DisturbanceStep(Section):
    """One step of ``disturbance.schedule``: from ``at`` on, this current and force replace the
    ones in force before, reached linearly over ``ramp_s`` (0: at once)."""

    at: float = spec(0.0, lo=0.0, hi=1e5, unit="s", help="time the step starts")
    current: Vec3 = spec((0.0, 0.0, 0.0), lo=-5.0, hi=5.0, unit="m/s",
                         help="ocean current, earth frame")
    tau: Vec4 = spec((0.0, 0.0, 0.0, 0.0), lo=-1e4, hi=1e4, unit="N, Nm",
                     help="body-frame force disturbance")
    ramp_s: float = spec(0.0, lo=0.0, hi=1e4, unit="s", help="ramp time from the values before")


@dataclass(frozen=True)
class DisturbanceConfig(Section):
    """Plant-side effects, applied identically to every compared controller."""

    current: Vec3 = spec((0.0, 0.0, 0.0), lo=-5.0, hi=5.0, unit="m/s",
                         help="ocean current, earth frame (enters as relative velocity)")
    tau: Vec4 = spec((0.0, 0.0, 0.0, 0.0), lo=-1e4, hi=1e4, unit="N, Nm",
                     help="constant body-frame force disturbance")
    mass_mismatch: float = spec(0.0, lo=-0.9, hi=1.0,
                                help="controller's M = plant's M x (1 + this)")
    damping_mismatch: float = spec(0.0, lo=-0.9, hi=1.0,
                                   help="controller's D = plant's D x (1 + this)")
    noise_eta_std: Vec4 = spec((0.0, 0.0, 0.0, 0.0), lo=0.0, hi=10.0, unit="m, rad")
    noise_nu_std: Vec4 = spec((0.0, 0.0, 0.0, 0.0), lo=0.0, hi=10.0, unit="m/s, rad/s")
    schedule: tuple[DisturbanceStep, ...] = spec(
        (), help="steps replacing current and tau from their time on (times increasing)")

    def _consistency(self) -> None:
        for i in range(1, len(self.schedule)):
            if not self.schedule[i].at > self.schedule[i - 1].at:
                raise ConfigError(f"schedule[{i}].at", f"must be > schedule[{i - 1}].at "
                                  f"({self.schedule[i - 1].at:g}), got {self.schedule[i].at:g}")


@dataclass(frozen=True)
class FaultEvent(Section):
    """From ``at`` on, thruster ``thruster`` (1..5) gives ``efficiency`` of its commanded thrust
    (0: dead, 0.5: half)."""

    thruster: int = spec(1, lo=1, hi=N_THRUSTERS, help="T1..T5 (docs/paper.md's layout)")
    at: float = spec(0.0, lo=0.0, hi=1e5, unit="s")
    efficiency: float = spec(0.0, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class FaultsConfig(Section):
    """Thruster health, applied by the plant whatever the allocation knows.

    The efficiency of thruster i at time t is ``efficiency[i]`` (the dashboard's sliders) times
    that of its latest event with ``at <= t`` (1 before any; of equal times, the later entry).
    """

    efficiency: Vec5 = spec((1.0,) * N_THRUSTERS, lo=0.0, hi=1.0,
                            help="health of T1..T5 from t = 0 (1: healthy, 0: dead)")
    events: tuple[FaultEvent, ...] = spec((), help="scripted faults {thruster, at, efficiency}")
    aware: bool = spec(True, help="the allocation knows the efficiencies (false: allocates as "
                                  "if every thruster were healthy)")


@dataclass(frozen=True)
class SimConfig(Section):
    """Simulation length, inner (dynamics and SMC) step and noise seed."""

    duration: float = spec(30.0, lo=0.01, hi=1e5, unit="s")
    inner_dt: float = spec(0.01, lo=1e-4, hi=1.0, unit="s", help="RK4 and SMC step")
    seed: int = spec(0, lo=0, hi=2**32 - 1)


@dataclass(frozen=True)
class CalibrationMeta(Section):
    """How a calibrated preset's values were fitted (``python -m uuv_dash calibrate``); empty
    for presets that were not fitted. ``objective`` names the distance to the paper's tables
    that was minimised and ``value`` is its value at the stored values."""

    fit: str = spec("", help="the paper's tables the fit used, e.g. 'spiral' or 'spiral+polyline'")
    objective: str = spec("", help="what was minimised")
    value: float = spec(0.0, lo=0.0, hi=1e12, help="the objective at the stored values")
    trials: int = spec(0, lo=0, hi=10**9, help="evaluated trials")
    seed: int = spec(0, lo=0, hi=2**32 - 1, help="the sampler's seed")
    date: str = spec("", help="ISO 8601 time of the fit")
    unknowns: tuple[str, ...] = spec((), help="names of the fitted unknowns")


@dataclass(frozen=True)
class MetaConfig(Section):
    """Provenance, ignored by the simulation: where a config came from and what wrote it."""

    preset: str = ""
    exported_at: str = ""
    versions: tuple[tuple[str, str], ...] = ()
    calibration: CalibrationMeta = spec(CalibrationMeta(), omit_default=True)


@dataclass(frozen=True)
class RunConfig(Section):
    """A whole closed-loop run; the JSON document of presets and exports."""

    schema_version: int = spec(SCHEMA_VERSION, lo=SCHEMA_VERSION, hi=SCHEMA_VERSION)
    name: str = ""
    description: str = ""
    controller: str = spec("mpc-smc", choices=CONTROLLERS)
    vehicle: VehicleConfig = spec(VehicleConfig())
    thrusters: ThrusterConfig = spec(ThrusterConfig())
    reference: ReferenceConfig = spec(SpiralReference())
    initial_state: InitialState = spec(InitialState())
    mpc: MpcConfig = spec(MpcConfig())
    smc: SmcConfig = spec(SmcConfig())
    limits: LimitsConfig = spec(LimitsConfig())
    backstepping: BacksteppingConfig = spec(BacksteppingConfig())
    pid: PidConfig = spec(PidConfig())
    disturbance: DisturbanceConfig = spec(DisturbanceConfig())
    faults: FaultsConfig = spec(FaultsConfig())
    sim: SimConfig = spec(SimConfig())
    meta: MetaConfig = spec(MetaConfig())
    controller_overrides: tuple[str, ...] = spec(
        (), omit_default=True,
        help="values that hold only under one controller, 'CONTROLLER:SECTION.FIELD=JSON' "
             "(e.g. the inner-loop gains a calibration found for backstepping); "
             "applied by for_controller")

    def _consistency(self) -> None:
        ratio = self.mpc.sample_time / self.sim.inner_dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio):
            raise ConfigError("sim.inner_dt", f"must divide mpc.sample_time ("
                              f"{self.mpc.sample_time:g} s), got {self.sim.inner_dt:g}")
        if round(ratio) > 10_000:
            raise ConfigError("sim.inner_dt", "is over 10000 times smaller than mpc.sample_time")
        if self.controller_overrides:
            for controller in CONTROLLERS:  # each controller's view must be a valid config
                _overridden(self, controller)

    @property
    def inner_steps(self) -> int:
        """Inner steps per control period."""
        return round(self.mpc.sample_time / self.sim.inner_dt)


def parse_override(text: str, path: str = "controller_overrides") -> tuple[str, str, Any]:
    """(controller, dotted field path, value) of one ``CONTROLLER:SECTION.FIELD=JSON`` string."""
    controller, sep, assignment = text.partition(":")
    if not sep or controller not in CONTROLLERS:
        raise ConfigError(path, f"expected CONTROLLER:SECTION.FIELD=JSON with CONTROLLER one of "
                                f"{', '.join(CONTROLLERS)}; got {_fmt(text)}")
    try:
        field_path, value = parse_assignment(assignment)
    except ConfigError as err:
        raise ConfigError(path, err.message) from None
    if field_path.split(".")[0].split("[")[0] in ("controller", "controller_overrides", "meta"):
        raise ConfigError(path, f"cannot override {field_path!r} per controller")
    return controller, field_path, value


def _overridden(cfg: RunConfig, controller: str) -> RunConfig:
    """``cfg`` run by ``controller`` with that controller's overrides applied: a plain config
    without overrides (what the run uses; keeping them would re-apply them on validation)."""
    data = to_dict(cfg, complete=True)
    data["controller"] = controller
    data.pop("controller_overrides", None)
    for i, text in enumerate(cfg.controller_overrides):
        where = f"controller_overrides[{i}]"
        name, field_path, value = parse_override(text, where)
        if name != controller:
            continue
        try:
            _set_path(data, field_path, value)
        except ConfigError as err:
            raise ConfigError(where, f"{err.path}: {err.message}") from None
    try:
        return from_dict(RunConfig, data)
    except ConfigError as err:
        raise ConfigError("controller_overrides", f"under {controller}: {err}") from None


def for_controller(cfg: RunConfig, controller: str | None = None) -> RunConfig:
    """The config a run of ``controller`` (default ``cfg.controller``) uses: ``cfg`` with that
    controller selected and its ``controller_overrides`` applied. Without overrides this is
    ``cfg`` with only the controller changed."""
    controller = controller or cfg.controller
    if not cfg.controller_overrides:
        return cfg if controller == cfg.controller else dataclasses.replace(cfg,
                                                                            controller=controller)
    return _overridden(cfg, controller)


# ---------------------------------------------------------------------------------------------
# Dict / JSON conversion
# ---------------------------------------------------------------------------------------------


def to_dict(section: Any, complete: bool = False) -> dict[str, Any]:
    """Plain JSON-ready dict of a section (tuples become lists; ``meta.versions`` a mapping).
    Fields declared ``omit_default`` are left out while at their default unless ``complete``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        if not complete and f.metadata.get("omit_default") and value == _default(f):
            continue
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value, complete)
        elif f.name == "versions":
            out[f.name] = dict(value)
        else:
            out[f.name] = _plain(value)
    return out


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default is dataclasses.MISSING else f.default  # type: ignore[misc]


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value):  # an entry of a list of sections (faults.events)
        return to_dict(value)
    return [_plain(v) for v in value] if isinstance(value, tuple) else value


def _section_list_item(tp: Any) -> type | None:
    """The section type of a ``tuple[Section, ...]`` field (a list of objects), else None."""
    if typing.get_origin(tp) is tuple:
        item = typing.get_args(tp)[0]
        if dataclasses.is_dataclass(item):
            return item  # type: ignore[return-value]
    return None


def _sections_from_list(item_tp: type, value: Any, path: str) -> Any:
    """Build every entry of a list of sections, each error naming ``path[i].field``."""
    if not isinstance(value, list):
        return value  # the field check names the wrong type
    if len(value) > MAX_LIST_LENGTH:
        raise ConfigError(path, f"list is too long ({len(value)} > {MAX_LIST_LENGTH})")
    return tuple(from_dict(item_tp, v, f"{path}[{i}]") for i, v in enumerate(value))


def from_dict(cls: type, data: Any, path: str = "") -> Any:
    """Build section ``cls`` from a parsed JSON object; every error names its field path."""
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected an object, got {_fmt(data)}")
    dup = getattr(data, "duplicate", None)
    if dup is not None:
        raise ConfigError(f"{path}.{dup}" if path else dup, "duplicate key")
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        key = unknown[0] if unknown[0].isprintable() and len(unknown[0]) <= 60 \
            else repr(unknown[0][:60])
        where = f"{path}.{key}" if path else key
        raise ConfigError(where, f"unknown key (known: {', '.join(sorted(names))})")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        sub = f"{path}.{name}" if path else name
        tp = hints[name]
        if typing.get_origin(tp) in (Union, types.UnionType):
            kwargs[name] = _reference_from_dict(value, sub)
        elif dataclasses.is_dataclass(tp):
            kwargs[name] = from_dict(tp, value, sub)
        elif (item_tp := _section_list_item(tp)) is not None:
            kwargs[name] = _sections_from_list(item_tp, value, sub)
        elif name == "versions":
            if not isinstance(value, dict) or not all(
                    isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
                raise ConfigError(sub, "expected an object of string versions")
            kwargs[name] = tuple(sorted(value.items()))
        else:
            kwargs[name] = value
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise err.under(path) from None


def _reference_from_dict(data: Any, path: str) -> ReferenceConfig:
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected an object, got {_fmt(data)}")
    kind = data.get("kind", "spiral")
    if not isinstance(kind, str) or kind not in REFERENCE_KINDS:
        raise ConfigError(f"{path}.kind", f"must be one of {', '.join(REFERENCE_KINDS)}; "
                                          f"got {_fmt(kind)}")
    return from_dict(REFERENCE_KINDS[kind], data, path)


def _constant(name: str) -> float:
    # NaN/Infinity parse to floats so that the field check rejects them *with* the field's path.
    return float(name.replace("Infinity", "inf"))


class _Object(dict):
    """A parsed JSON object that remembers a repeated key, so that ``from_dict`` can name it
    with its full path (the parser's hook does not know where in the document it is)."""

    duplicate: str | None = None


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = _Object()
    for key, value in pairs:
        if key in out and out.duplicate is None:
            out.duplicate = key
        out[key] = value
    return out


def parse_json(text: str | bytes) -> Any:
    """Parse JSON strictly: size-limited, no NaN/Infinity, no duplicate keys."""
    size = len(text) if isinstance(text, bytes) else len(text.encode("utf-8", "surrogatepass"))
    if size > MAX_DOCUMENT_BYTES:
        raise ConfigError("", f"document is too large ({size} bytes > {MAX_DOCUMENT_BYTES})")
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as err:
            raise ConfigError("", f"not UTF-8 text ({err.reason} at byte {err.start})") from None
    try:
        return json.loads(text, parse_constant=_constant, object_pairs_hook=_no_duplicates)
    except ConfigError:
        raise
    except json.JSONDecodeError as err:
        raise ConfigError("", f"malformed JSON: {err.msg} at line {err.lineno} "
                              f"column {err.colno}") from None
    except ValueError as err:  # e.g. an integer literal with more digits than Python parses
        raise ConfigError("", f"malformed JSON: {err}") from None
    except RecursionError:
        raise ConfigError("", "document is nested too deeply") from None


def loads(text: str | bytes) -> RunConfig:
    """Parse and validate a JSON config document."""
    return from_dict(RunConfig, parse_json(text))


def dumps(cfg: RunConfig) -> str:
    """Serialise a config as indented JSON; ``loads(dumps(cfg)) == cfg`` exactly."""
    return _write(to_dict(cfg), 0) + "\n"


def _write(value: Any, depth: int) -> str:
    """Indented JSON with vectors of scalars on one line (readable presets, stable diffs)."""
    pad, inner = "  " * depth, "  " * (depth + 1)
    if isinstance(value, dict):
        if not value:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_write(v, depth + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[\n" + ",\n".join(inner + _write(v, depth + 1) for v in value) + "\n" + pad + "]"
    return json.dumps(value, allow_nan=False)


def load(path: str) -> RunConfig:
    """Read a config file; errors name the file and the field."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_DOCUMENT_BYTES + 1)
    except OSError as err:
        raise ConfigError("", f"cannot read {path}: {err.strerror}") from None
    return loads(data)


def split_path(dotted: str) -> tuple[list[str], int | None]:
    """``"limits.nu_max[0]"`` -> (["limits", "nu_max"], 0); ``"mpc.np"`` -> (["mpc", "np"], None).

    The one parser of dotted config paths (``with_values``, ``get_path``, ``path_meta``, the
    dashboard's widgets and the change classification all use it). Raises ConfigError for an
    index that is not a whole number.
    """
    index: int | None = None
    key_path = dotted
    if dotted.endswith("]") and "[" in dotted:
        key_path, _, idx = dotted[:-1].rpartition("[")
        if not (idx.isascii() and idx.isdigit()):
            raise ConfigError(dotted, "index must be a whole number")
        index = int(idx)
    return key_path.split("."), index


def get_path(cfg: Any, dotted: str) -> Any:
    """The value at a dotted path of a config (or of any section, relative to it)."""
    parts, index = split_path(dotted)
    node: Any = cfg
    for depth, part in enumerate(parts):
        if not dataclasses.is_dataclass(node) or part not in {f.name for f in
                                                                dataclasses.fields(node)}:
            raise ConfigError(".".join(parts[: depth + 1]), "unknown key")
        node = getattr(node, part)
    if index is None:
        return node
    if not isinstance(node, tuple) or index >= len(node):
        raise ConfigError(dotted, "index out of range")
    return node[index]


def path_meta(dotted: str, cfg: Any = None) -> dict[str, Any]:
    """The field metadata of a dotted path (lo, hi, open_lo, choices, length, unit, help and
    any key a ``spec`` adds), plus its Python type under ``"type"`` (``float`` for an element
    ``[i]`` of a float vector, the tuple type for the whole vector), ``vector`` (a whole vector
    field), ``item`` (the name of one value's type: "float", "int", "bool", "str", "list"),
    ``length`` (a whole vector's, None for variable length or a scalar) and ``default`` (the
    schema's value; None for an element beyond a variable-length default). A field of the
    reference union resolves in ``cfg``'s reference kind when ``cfg`` is given, else in the
    first kind that has it."""
    parts, index = split_path(dotted)
    cls: Any = RunConfig
    node: Any = cfg
    meta: dict[str, Any] = {}
    tp: Any = RunConfig
    for depth, part in enumerate(parts):
        candidates = [node.__class__] if dataclasses.is_dataclass(node) else (
            list(typing.get_args(cls)) if typing.get_origin(cls) in (Union, types.UnionType)
            else [cls])
        owner = next((c for c in candidates if dataclasses.is_dataclass(c)
                      and part in _hints(c)), None)
        if owner is None:
            raise ConfigError(".".join(parts[: depth + 1]), "unknown key")
        tp = _hints(owner)[part]
        meta = field_meta(owner, part)
        default = getattr(owner(), part)
        node = getattr(node, part) if node is not None else None
        cls = tp
    args = typing.get_args(tp)
    vector = typing.get_origin(tp) is tuple
    length = (meta.get("length") or (None if args[-1] is Ellipsis else len(args))) if vector \
        else None
    if index is not None:
        if not vector:
            raise ConfigError(dotted, "not a vector field")
        if length is not None and index >= length:
            raise ConfigError(dotted, "index out of range")
        tp, vector, length = args[0], False, None
        default = default[index] if index < len(default) else None
    meta = {**_NO_META, **meta}  # a field without spec() has the defaults
    if meta["choices"] is not None:  # a snapshot of a live view (the controller names)
        meta["choices"] = tuple(meta["choices"])
    return {**meta, "type": tp, "vector": vector, "length": length, "default": default,
            "item": _type_name(args[0] if vector else tp)}


def _type_name(tp: Any) -> str:
    if tp in (float, int, bool, str):
        return tp.__name__
    if typing.get_origin(tp) is Literal:
        return "str"
    return "list"


_NO_META: dict[str, Any] = {"lo": None, "hi": None, "open_lo": False, "choices": None,
                            "length": None, "unit": "", "help": "", "log": False}


def leaf_paths(cfg: Any, prefix: str = "") -> list[str]:
    """Every scalar field of ``cfg`` as a dotted path, vectors element by element
    (``"limits.nu_max[0]"``); ``meta.versions`` and a list of sections (``faults.events``) as
    one path each."""
    out: list[str] = []
    for f in dataclasses.fields(cfg):
        value, path = getattr(cfg, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            out += leaf_paths(value, path + ".")
        elif isinstance(value, tuple) and f.name != "versions" \
                and _section_list_item(_hints(type(cfg))[f.name]) is None:
            out += [f"{path}[{i}]" for i in range(len(value))]
        else:
            out.append(path)
    return out


def with_values(cfg: RunConfig, values: dict[str, Any]) -> RunConfig:
    """A copy of ``cfg`` with dotted-path fields replaced, validated as a whole.

    Paths are ``section.field`` or ``section.field[i]`` (one element of a vector), e.g.
    ``{"mpc.np": 20, "limits.nu_max[0]": 2.5}``. Unknown paths raise :class:`ConfigError`.
    """
    data = to_dict(cfg, complete=True)
    for dotted, value in values.items():
        _set_path(data, dotted, value)
    return from_dict(RunConfig, data)


def _set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    parts, index = split_path(dotted)
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(".".join(parts[: depth + 1]), "unknown section")
        node = node[part]
    last = parts[-1]
    if not isinstance(node, dict) or last not in node:
        raise ConfigError(".".join(parts), "unknown key")
    if index is None:
        node[last] = value
        return
    if not isinstance(node[last], list) or index >= len(node[last]):
        raise ConfigError(dotted, "index out of range")
    node[last] = list(node[last])
    node[last][index] = value


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``section.field=JSON`` (a bare word that is not JSON is taken as a string)."""
    path, sep, raw = text.partition("=")
    if not sep or not path.strip():
        raise ConfigError("", f"--set expects SECTION.FIELD=VALUE, got {_fmt(text)}")
    try:
        value = json.loads(raw, parse_constant=_constant)
    except (ValueError, RecursionError):  # not JSON: a bare word
        value = raw
    return path.strip(), value


