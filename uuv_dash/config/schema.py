"""The schema: every section of a run's config as a frozen dataclass (fields declared with
``spec``), ``RunConfig`` the whole document, the per-controller overrides, and reading and
writing JSON documents."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal

from uuv_dash.config.codec import _write, from_dict, parse_json, to_dict
from uuv_dash.config.fields import (
    MAX_DOCUMENT_BYTES,
    N_THRUSTERS,
    SCHEMA_VERSION,
    ConfigError,
    Section,
    Vec3,
    Vec4,
    _fmt,
    spec,
)
from uuv_dash.config.paths import _set_path, field_info, parse_assignment
from uuv_dash.config.vehicle import (
    PlantConfig,
    ThrusterConfig,
    VehicleConfig,
    thruster_units,
    upgrade,
    vehicle_of,
)
from uuv_dash.registry import CONTROLLER_NAMES
from uuv_dash.trajectory import TrajectoryError, load_trajectory, resolve
from uuv_dash.vehicles import MAX_THRUSTERS, ThrusterUnit, Vehicle, control_rows, thrust_matrix6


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


@dataclass(frozen=True)
class RecordedReference(Section):
    """A logged trajectory to follow (``uuv_dash.trajectory``, docs/recording.md): a CSV of
    t, x, y, z, psi (rates optional) or one of our recordings. A relative ``path`` is looked up
    in the working folder, then in the shipped presets' folder. After its last sample the
    reference holds the last pose."""

    kind: Literal["recorded"] = "recorded"
    path: str = spec("spiral-log.csv", help="CSV (t, x, y, z, psi[, x_dot, y_dot, z_dot, "
                                            "psi_dot]) or a recording (.mcap)")

    def _consistency(self) -> None:
        try:
            load_trajectory(resolve(self.path))
        except TrajectoryError as err:
            raise ConfigError("path", str(err)) from None


ReferenceConfig = SpiralReference | WaypointsReference | LawnmowerReference | RecordedReference
REFERENCE_KINDS: dict[str, type] = {
    "spiral": SpiralReference, "waypoints": WaypointsReference, "lawnmower": LawnmowerReference,
    "recorded": RecordedReference,
}


@dataclass(frozen=True)
class InitialState(Section):
    """Initial pose eta = (x, y, z, psi), earth frame, and velocity nu = (u, v, w, r), body."""

    eta: tuple[float, ...] = spec((0.0, 0.0, 0.0, 0.0), lo=-1e4, hi=1e4, unit="m, rad",
                                  help="(x, y, z, psi), or (x, y, z, phi, theta, psi) under "
                                       "plant.model 6dof")
    nu: tuple[float, ...] = spec((0.0, 0.0, 0.0, 0.0), lo=-20.0, hi=20.0, unit="m/s, rad/s",
                                 help="(u, v, w, r), or (u, v, w, p, q, r) under 6dof")

    def _consistency(self) -> None:
        for name in ("eta", "nu"):
            if len(getattr(self, name)) not in (4, 6):
                raise ConfigError(name, f"expected 4 or 6 values, got {len(getattr(self, name))}")

    @property
    def eta6(self) -> tuple[float, ...]:
        """eta with zero roll and pitch filled in when 4 values are given."""
        e = self.eta
        return e if len(e) == 6 else (e[0], e[1], e[2], 0.0, 0.0, e[3])

    @property
    def nu6(self) -> tuple[float, ...]:
        n = self.nu
        return n if len(n) == 6 else (n[0], n[1], n[2], 0.0, 0.0, n[3])

    @property
    def eta4(self) -> tuple[float, ...]:
        """(x, y, z, psi): the controllers' part."""
        e = self.eta6
        return (e[0], e[1], e[2], e[5])

    @property
    def nu4(self) -> tuple[float, ...]:
        n = self.nu6
        return (n[0], n[1], n[2], n[5])


@dataclass(frozen=True)
class MpcConfig(Section):
    """Kinematic MPC on velocity increments (paper eqs. 8-19). ``sample_time`` is the outer-loop
    period T of every outer controller (MPC, backstepping), so comparisons are like for like."""

    np: int = spec(10, lo=1, hi=100, help="prediction horizon Np (samples)")
    nc: int = spec(5, lo=1, hi=100, help="control horizon Nc (free increments)")
    q: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.0, hi=1e8, help="weights on x, y, z, psi",
                   log=True, typical=(0.01, 1e3))
    r: Vec4 = spec((20.0, 20.0, 10.0, 5.0), lo=1e-9, hi=1e8, help="weight on du, dv, dw, dr",
                   log=True, typical=(0.01, 1e4))
    sample_time: float = spec(0.1, lo=0.005, hi=2.0, unit="s", help="control period T")

    def _consistency(self) -> None:
        if self.nc > self.np:
            raise ConfigError("nc", f"must be <= np ({self.np}), got {self.nc}")


@dataclass(frozen=True)
class SmcConfig(Section):
    """Adaptive sliding-mode velocity loop (eqs. 20-26; implementable form in docs/paper.md)."""

    lam: Vec4 = spec((1.0, 1.0, 1.0, 1.0), lo=0.01, hi=1e3, unit="1/s", help="Lambda", log=True,
                   typical=(0.05, 50.0))
    k: Vec4 = spec((90.0, 110.0, 130.0, 9.0), lo=0.0, hi=1e7, help="K, N/(m/s), Nm/(rad/s)",
                   log=True, typical=(0.1, 1e4))
    gamma: Vec4 = spec((22.5, 27.5, 32.5, 2.25), lo=0.0, hi=1e7, help="adaptation Gamma",
                       log=True, typical=(0.01, 1e3))
    feedforward: bool = spec(True, help="use the command's rate nu_c_dot in tau_eq")
    command_hold: str = spec("ramp", choices=("ramp", "step"),
                             help="ramp: interpolate nu_c across the period; step: hold it")


@dataclass(frozen=True)
class LimitsConfig(Section):
    """Velocity command limits of Table 1: absolute (nu) and per-sample change (dnu); u, v, w, r."""

    nu_min: Vec4 = spec((-3.0, -2.0, -2.0, -2.0), lo=-50.0, hi=50.0, unit="m/s, rad/s",
                        typical=(-5.0, 0.0))
    nu_max: Vec4 = spec((3.0, 2.0, 2.0, 2.0), lo=-50.0, hi=50.0, unit="m/s, rad/s",
                        typical=(0.0, 5.0))
    dnu_min: Vec4 = spec((-0.5, -0.25, -0.25, -0.25), lo=-50.0, hi=50.0, help="per sample",
                         typical=(-2.0, -0.01))
    dnu_max: Vec4 = spec((0.5, 0.25, 0.25, 0.25), lo=-50.0, hi=50.0, help="per sample",
                         typical=(0.01, 2.0))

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

    thruster: int = spec(1, lo=1, hi=MAX_THRUSTERS, help="thruster number, 1..N (the FALCON's "
                                                          "T1..T5: docs/paper.md's layout)")
    at: float = spec(0.0, lo=0.0, hi=1e5, unit="s")
    efficiency: float = spec(0.0, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class FaultsConfig(Section):
    """Thruster health, applied by the plant whatever the allocation knows.

    The efficiency of thruster i at time t is ``efficiency[i]`` (the dashboard's sliders) times
    that of its latest event with ``at <= t`` (1 before any; of equal times, the later entry).
    """

    efficiency: tuple[float, ...] = spec((1.0,) * N_THRUSTERS, lo=0.0, hi=1.0,
                                         help="health of each thruster from t = 0 (1: "
                                              "healthy, 0: dead), one per thruster")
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
    controller: str = spec("mpc-smc", choices=CONTROLLER_NAMES)
    plant: PlantConfig = spec(PlantConfig(), omit_default=True)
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
        self._vehicle_consistency()
        if self.controller_overrides:
            for controller in CONTROLLER_NAMES:  # each controller's view must be a valid config
                _overridden(self, controller)

    def _vehicle_consistency(self) -> None:
        """The vehicle as a whole (mass matrix, thrusters' rank), the thruster count of the
        faults, and the state's length under the plant model."""
        vehicle = self.vehicle_data
        n = vehicle.n_thrusters
        if len(self.faults.efficiency) != n:
            raise ConfigError("faults.efficiency", f"expected {n} values (one per thruster), "
                                                   f"got {len(self.faults.efficiency)}")
        for i, ev in enumerate(self.faults.events):
            if ev.thruster > n:
                raise ConfigError(f"faults.events[{i}].thruster", f"must be <= {n} (the "
                                  f"vehicle's thrusters), got {ev.thruster}")
        if self.plant.model == "6dof" and self.thrusters.allocation == "qp" \
                and self.thrusters.saturate:
            raise ConfigError("thrusters.allocation", "qp runs only on the 4dof plant "
                                                      "(6dof: pinv or scaled)")
        if any(self.plant.attitude):
            if self.plant.model != "6dof":
                raise ConfigError("plant.attitude_kp", "a roll and pitch hold needs "
                                                       "plant.model \"6dof\"")
            if not {3, 4} <= set(control_rows(thrust_matrix6(vehicle.units))):
                raise ConfigError("plant.attitude_kp", "the thrusters cannot make roll and "
                                                       "pitch moments to hold them")
        if self.plant.model == "4dof":
            for name in ("eta", "nu"):
                if len(getattr(self.initial_state, name)) == 6:
                    raise ConfigError(f"initial_state.{name}", "6 values need plant.model "
                                                               "\"6dof\" (4dof: 4 values)")

    @property
    def units(self) -> tuple[ThrusterUnit, ...]:
        """The thrusters (``thrusters.units`` or the FALCON layout its generator gives)."""
        t = self.thrusters
        return thruster_units(t.units, t.alpha_deg, t.lx, t.ly, t.f_max)

    @property
    def vehicle_data(self) -> Vehicle:
        """The whole checked vehicle (``uuv_dash.vehicles``) the 6-DOF plant uses."""
        return vehicle_of(self.vehicle, self.units)

    @property
    def inner_steps(self) -> int:
        """Inner steps per control period."""
        return round(self.mpc.sample_time / self.sim.inner_dt)


def parse_override(text: str, path: str = "controller_overrides") -> tuple[str, str, Any]:
    """(controller, dotted field path, value) of one ``CONTROLLER:SECTION.FIELD=JSON`` string."""
    controller, sep, assignment = text.partition(":")
    if not sep or controller not in CONTROLLER_NAMES:
        raise ConfigError(path, f"expected CONTROLLER:SECTION.FIELD=JSON with CONTROLLER one of "
                                f"{', '.join(CONTROLLER_NAMES)}; got {_fmt(text)}")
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
# JSON documents
# ---------------------------------------------------------------------------------------------


def loads(text: str | bytes) -> RunConfig:
    """Parse and validate a JSON config document."""
    return from_dict(RunConfig, upgrade(parse_json(text)))


def dumps(cfg: RunConfig) -> str:
    """Serialise a config as indented JSON; ``loads(dumps(cfg)) == cfg`` exactly."""
    return _write(to_dict(cfg), 0) + "\n"


def load(path: str) -> RunConfig:
    """Read a config file; errors name the file and the field."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_DOCUMENT_BYTES + 1)
    except OSError as err:
        raise ConfigError("", f"cannot read {path}: {err.strerror}") from None
    return loads(data)


def path_meta(dotted: str, cfg: Any = None) -> dict[str, Any]:
    """The field metadata of a dotted path (lo, hi, open_lo, choices, length, unit, help and
    any key a ``spec`` adds), plus its Python type under ``"type"`` (``float`` for an element
    ``[i]`` of a float vector, the tuple type for the whole vector), ``vector`` (a whole vector
    field), ``item`` (the name of one value's type: "float", "int", "bool", "str", "list"),
    ``length`` (a whole vector's, None for variable length or a scalar) and ``default`` (the
    schema's value; None for an element beyond a variable-length default). A field of the
    reference union resolves in ``cfg``'s reference kind when ``cfg`` is given, else in the
    first kind that has it."""
    return field_info(RunConfig, dotted, cfg)
