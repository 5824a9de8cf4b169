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

One job a module, from the bottom up: ``fields`` (``spec``, ``ConfigError``, the field checks),
``codec`` (dicts and strict JSON), ``paths`` (dotted paths, ``--set`` assignments) and
``schema`` (the sections, ``RunConfig``, the per-controller overrides, JSON documents). Every
public name is importable from ``uuv_dash.config``.
"""

from __future__ import annotations

from uuv_dash.config.codec import (
    from_dict,
    parse_json,
    to_dict,
)
from uuv_dash.config.fields import (
    ALLOCATIONS,
    DOF_NAMES,
    MAX_DOCUMENT_BYTES,
    MAX_LIST_LENGTH,
    N_THRUSTERS,
    SCHEMA_VERSION,
    ConfigError,
    Section,
    Vec3,
    Vec4,
    Vec5,
    field_meta,
    spec,
)
from uuv_dash.config.paths import (
    get_path,
    leaf_paths,
    parse_assignment,
    split_path,
    with_values,
)
from uuv_dash.config.schema import (
    CONTROLLER_NAMES,
    REFERENCE_KINDS,
    BacksteppingConfig,
    CalibrationMeta,
    DisturbanceConfig,
    DisturbanceStep,
    FaultEvent,
    FaultsConfig,
    InitialState,
    LawnmowerReference,
    LimitsConfig,
    MetaConfig,
    MpcConfig,
    PidConfig,
    RecordedReference,
    ReferenceConfig,
    RunConfig,
    SimConfig,
    SmcConfig,
    SpiralReference,
    ThrusterConfig,
    VehicleConfig,
    WaypointsReference,
    dumps,
    for_controller,
    load,
    loads,
    parse_override,
    path_meta,
)
from uuv_dash.config.vehicle import PlantConfig, ThrusterUnitConfig

__all__ = [
    "ALLOCATIONS",
    "CONTROLLER_NAMES",
    "DOF_NAMES",
    "MAX_DOCUMENT_BYTES",
    "MAX_LIST_LENGTH",
    "N_THRUSTERS",
    "REFERENCE_KINDS",
    "SCHEMA_VERSION",
    "BacksteppingConfig",
    "CalibrationMeta",
    "ConfigError",
    "DisturbanceConfig",
    "DisturbanceStep",
    "FaultEvent",
    "FaultsConfig",
    "InitialState",
    "LawnmowerReference",
    "LimitsConfig",
    "MetaConfig",
    "MpcConfig",
    "PidConfig",
    "PlantConfig",
    "RecordedReference",
    "ReferenceConfig",
    "RunConfig",
    "Section",
    "SimConfig",
    "SmcConfig",
    "SpiralReference",
    "ThrusterConfig",
    "ThrusterUnitConfig",
    "Vec3",
    "Vec4",
    "Vec5",
    "VehicleConfig",
    "WaypointsReference",
    "dumps",
    "field_meta",
    "for_controller",
    "from_dict",
    "get_path",
    "leaf_paths",
    "load",
    "loads",
    "parse_assignment",
    "parse_json",
    "parse_override",
    "path_meta",
    "spec",
    "split_path",
    "to_dict",
    "with_values",
]
