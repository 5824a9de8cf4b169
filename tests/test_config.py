"""Config: exact JSON round-trip of every preset, and every class of bad input names its field.

Each bad-input case starts from the paper's spiral preset (a valid document), changes one thing,
and asserts the ``ConfigError.path`` and that the message shows the offending value, so a user
reading one line knows what to fix.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from uuv_dash import config
from uuv_dash.config import ConfigError

PRESET_PATHS = sorted((Path(__file__).resolve().parents[1] / "presets").glob("*.json"))

# ---------------------------------------------------------------------------------------------
# Round trip
# ---------------------------------------------------------------------------------------------


def test_presets_include_the_papers_scenarios() -> None:
    names = {p.stem for p in PRESET_PATHS}
    assert {"spiral", "polyline"} <= names


@pytest.mark.parametrize("path", PRESET_PATHS, ids=lambda p: p.stem)
def test_preset_round_trips_exactly(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    cfg = config.loads(text)
    out = config.dumps(cfg)
    assert config.loads(out) == cfg
    # dumps is a fixed point of the preset text: presets are stored in canonical form, so an
    # export of an unchanged preset diffs clean against the file.
    assert out == text
    assert config.dumps(config.loads(out)) == out
    assert config.load(str(path)) == cfg


def test_spiral_preset_holds_the_papers_numbers(spiral_cfg: config.RunConfig) -> None:
    # Sec. IV.1 and Table 1 (paper-notes §2, §5), independently of the preset text.
    ref = spiral_cfg.reference
    assert isinstance(ref, config.SpiralReference)
    assert (ref.radius, ref.omega, ref.climb_rate, ref.center) == (1.0, 0.5, 0.1, (0, 0, 0))
    assert spiral_cfg.initial_state.eta == (1.0, 0.0, 0.0, 0.0)
    assert spiral_cfg.limits.nu_max == (3.0, 2.0, 2.0, 2.0)
    assert spiral_cfg.limits.dnu_min == (-0.5, -0.25, -0.25, -0.25)
    assert spiral_cfg.mpc.sample_time == 0.1
    assert spiral_cfg.backstepping.k == (12.0, 12.0, 12.0)
    assert spiral_cfg.pid.kp == (100.0,) * 4 and spiral_cfg.pid.ki == (5.0,) * 4


def test_non_default_config_round_trips() -> None:
    cfg = config.with_values(config.RunConfig(), {
        "name": "x \u00e9\u00e8 \"quoted\"",
        "controller": "pid",
        "reference": {"kind": "waypoints", "points": [[0, 0, 0], [1, 2, 3], [-1e-7, 1e3, 2]],
                      "speeds": [0.1, 1.0 / 3.0], "heading_mode": "fixed", "heading": -0.3},
        "limits.nu_max[2]": 1.0 / 7.0,
        "sim.seed": 2**32 - 1,
        "meta.versions": {"numpy": "2.0", "b": "1", "a": "3"},
    })
    assert config.loads(config.dumps(cfg)) == cfg
    assert config.dumps(config.loads(config.dumps(cfg))) == config.dumps(cfg)
    # ints become floats in float fields (exact comparison of the dataclasses relies on it)
    assert cfg.reference.points[0] == (0.0, 0.0, 0.0)
    assert all(isinstance(v, float) for v in cfg.reference.points[0])
    assert cfg.meta.versions == (("a", "3"), ("b", "1"), ("numpy", "2.0"))


def test_missing_keys_take_defaults() -> None:
    assert config.loads("{}") == config.RunConfig()
    cfg = config.loads('{"mpc": {"np": 20}, "reference": {"kind": "lawnmower", "lanes": 2}}')
    assert cfg.mpc == config.MpcConfig(np=20)
    assert cfg.reference == config.LawnmowerReference(lanes=2)
    assert cfg.vehicle == config.VehicleConfig()
    # a reference without "kind" is the spiral
    spiral = config.loads('{"reference": {"radius": 2.0}}').reference
    assert spiral == config.SpiralReference(radius=2.0)


def test_integral_float_is_accepted_for_an_integer_field() -> None:
    cfg = config.loads('{"mpc": {"np": 12.0}}')
    assert cfg.mpc.np == 12 and isinstance(cfg.mpc.np, int)


def test_configs_are_frozen() -> None:
    cfg = config.RunConfig()
    with pytest.raises(AttributeError):
        cfg.mpc.np = 3  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------
# Bad input: one table, one class of error per row
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def spiral_doc(spiral_path: Path) -> dict[str, Any]:
    return json.loads(spiral_path.read_text(encoding="utf-8"))


def _set(*keys: Any, value: Any) -> Callable[[dict[str, Any]], None]:
    def mutate(doc: dict[str, Any]) -> None:
        node = doc
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    return mutate


def _del(*keys: Any) -> Callable[[dict[str, Any]], None]:
    def mutate(doc: dict[str, Any]) -> None:
        node = doc
        for k in keys[:-1]:
            node = node[k]
        del node[keys[-1]]
    return mutate


def _waypoints(points: list[Any], speeds: list[float]) -> Callable[[dict[str, Any]], None]:
    return _set("reference", value={"kind": "waypoints", "points": points, "speeds": speeds})


BAD_FIELDS = [
    # (id, mutation, expected path, substring of the message showing the offending value)
    ("unknown-top-level", _set("colour", value="red"), "colour", "unknown key"),
    ("unknown-nested", _set("vehicle", "colour", value=1), "vehicle.colour", "unknown key"),
    ("unknown-in-reference", _set("reference", "phase", value=0.0), "reference.phase",
     "unknown key"),
    ("string-for-number", _set("vehicle", "mass", value="60"), "vehicle.mass", "'60'"),
    ("bool-for-int", _set("mpc", "np", value=True), "mpc.np", "True"),
    ("bool-for-float", _set("vehicle", "iz", value=False), "vehicle.iz", "False"),
    ("fraction-for-int", _set("mpc", "np", value=10.5), "mpc.np", "10.5"),
    ("object-for-list", _set("vehicle", "added_mass", value={}), "vehicle.added_mass",
     "expected a list"),
    ("number-for-list", _set("smc", "k", value=400.0), "smc.k", "400.0"),
    ("string-in-vector", _set("limits", "nu_max", 2, value="2"), "limits.nu_max[2]", "'2'"),
    ("list-for-bool", _set("thrusters", "saturate", value=[1]), "thrusters.saturate", "[1]"),
    ("number-for-string", _set("name", value=3), "name", "3"),
    ("number-for-section", _set("vehicle", value=5), "vehicle", "5"),
    ("list-for-reference", _set("reference", value=[1]), "reference", "[1]"),
    ("nan", _set("vehicle", "mass", value=float("nan")), "vehicle.mass", "nan"),
    ("infinity-in-vector", _set("smc", "k", 1, value=float("inf")), "smc.k[1]", "inf"),
    ("minus-infinity", _set("sim", "duration", value=float("-inf")), "sim.duration", "-inf"),
    ("below-lo", _set("mpc", "np", value=0), "mpc.np", "got 0"),
    ("above-hi", _set("thrusters", "alpha_deg", value=90.0), "thrusters.alpha_deg", "90"),
    ("vector-element-above-hi", _set("vehicle", "added_mass", 0, value=5.0),
     "vehicle.added_mass[0]", "5.0"),
    ("negative-seed", _set("sim", "seed", value=-1), "sim.seed", "-1"),
    ("schema-version", _set("schema_version", value=3), "schema_version", "3"),
    ("controller-choice", _set("controller", value="lqr"), "controller", "'lqr'"),
    ("hold-choice", _set("smc", "command_hold", value="zoh"), "smc.command_hold", "'zoh'"),
    ("short-vector", _set("vehicle", "added_mass", value=[-30.0, -50.0, -70.0]),
     "vehicle.added_mass", "got 3"),
    ("long-vector", _set("disturbance", "current", value=[0.0] * 4), "disturbance.current",
     "got 4"),
    ("nu_min-equals-nu_max", _set("limits", "nu_min", 1, value=2.0), "limits.nu_min[1]",
     "got 2"),
    ("nu_min-above-nu_max", _set("limits", "nu_min", 0, value=4.0), "limits.nu_min[0]",
     "got 4"),
    ("dnu_min-zero", _set("limits", "dnu_min", 3, value=0.0), "limits.dnu_min[3]", "got 0"),
    ("dnu_min-positive", _set("limits", "dnu_min", 0, value=0.1), "limits.dnu_min[0]",
     "got 0.1"),
    ("dnu_max-negative", _set("limits", "dnu_max", 2, value=-0.1), "limits.dnu_max[2]",
     "got -0.1"),
    ("nc-above-np", _set("mpc", "nc", value=11), "mpc.nc", "got 11"),
    ("inner_dt-not-dividing", _set("sim", "inner_dt", value=0.03), "sim.inner_dt", "0.03"),
    ("inner_dt-above-period", _set("sim", "inner_dt", value=0.2), "sim.inner_dt", "0.2"),
    ("spiral-omega-zero", _set("reference", "omega", value=0.0), "reference.omega", "non-zero"),
    ("unknown-reference-kind", _set("reference", "kind", value="circle"), "reference.kind",
     "'circle'"),
    ("spiral-field-in-waypoints", _set("reference", "kind", value="waypoints"),
     "reference.center", "unknown key"),
    ("one-waypoint", _waypoints([[3.0, 0.0, 0.0]], [0.5]), "reference.points", "got 1"),
    ("no-waypoints", _waypoints([], [0.5]), "reference.points", "got 0"),
    ("repeated-waypoint", _waypoints([[0, 0, 0], [1, 0, 0], [1, 0, 0]], [0.5]),
     "reference.points[2]", "repeats"),
    ("waypoint-short", _waypoints([[0, 0, 0], [1, 0]], [0.5]), "reference.points[1]", "got 2"),
    ("speeds-count", _waypoints([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [0.5, 0.5, 0.5]),
     "reference.speeds", "got 3"),
    ("zero-speed", _waypoints([[0, 0, 0], [1, 0, 0]], [0.0]), "reference.speeds[0]", "> 0"),
    ("bad-versions", _set("meta", "versions", value={"numpy": 2}), "meta.versions",
     "string versions"),
    ("missing-is-fine-but-null-is-not", _set("sim", "seed", value=None), "sim.seed", "None"),
]


@pytest.mark.parametrize(("mutate", "path", "shows"), [c[1:] for c in BAD_FIELDS],
                         ids=[c[0] for c in BAD_FIELDS])
def test_bad_field_is_named(spiral_doc: dict[str, Any], mutate: Callable[[dict[str, Any]], None],
                            path: str, shows: str) -> None:
    doc = copy.deepcopy(spiral_doc)
    mutate(doc)
    text = json.dumps(doc)  # NaN/Infinity are written as the JSON extensions they are
    with pytest.raises(ConfigError) as info:
        config.loads(text)
    assert info.value.path == path
    assert shows in info.value.message
    assert str(info.value) == f"{path}: {info.value.message}"


def test_deleting_a_key_is_not_an_error(spiral_doc: dict[str, Any]) -> None:
    doc = copy.deepcopy(spiral_doc)
    _del("smc", "gamma")(doc)
    assert config.loads(json.dumps(doc)).smc.gamma == config.SmcConfig().gamma


@pytest.mark.parametrize("text", [
    '{"mpc": {"np": 10,}}',  # trailing comma
    '{"mpc": {"np": 10}',  # truncated
    "",  # empty file
    "{'mpc': 1}",  # single quotes
    '{"mpc": {"np": 1O}}',  # letter O for zero
])
def test_malformed_json(text: str) -> None:
    with pytest.raises(ConfigError) as info:
        config.loads(text)
    assert info.value.path == ""
    assert "malformed JSON" in info.value.message
    assert "line 1" in info.value.message


def test_malformed_json_reports_line_and_column(spiral_path: Path) -> None:
    lines = spiral_path.read_text(encoding="utf-8").splitlines()
    at = next(i for i, line in enumerate(lines) if '"np"' in line)
    lines[at] = lines[at].replace("10", "")  # "np": ,
    with pytest.raises(ConfigError) as info:
        config.loads("\n".join(lines))
    assert f"line {at + 1} column" in info.value.message


def test_document_must_be_an_object() -> None:
    with pytest.raises(ConfigError) as info:
        config.loads("[1, 2]")
    assert info.value.path == "" and "[1, 2]" in info.value.message


def test_bare_nan_document_is_rejected() -> None:
    # parse_json lets NaN through to the field check; a whole document of NaN is no object
    with pytest.raises(ConfigError) as info:
        config.loads("NaN")
    assert info.value.path == "" and "nan" in info.value.message


def test_duplicate_key() -> None:
    with pytest.raises(ConfigError) as info:
        config.loads('{"vehicle": {"mass": 60.0, "iz": 5.0, "mass": 61.0}}')
    # The repeated key is named with its section's path.
    assert info.value.path == "vehicle.mass"
    assert "duplicate key" in info.value.message
    with pytest.raises(ConfigError, match="duplicate key"):
        config.loads('{"name": "a", "name": "a"}')


def test_oversize_document(tmp_path: Path) -> None:
    big = '{"description": "' + "x" * config.MAX_DOCUMENT_BYTES + '"}'
    for text in (big, big.encode()):
        with pytest.raises(ConfigError) as info:
            config.loads(text)
        assert info.value.path == "" and "too large" in info.value.message
        assert str(len(big)) in info.value.message
    file = tmp_path / "big.json"
    file.write_text(big, encoding="utf-8")
    with pytest.raises(ConfigError, match="too large"):
        config.load(str(file))
    # just under the limit is fine as a document (the description itself is then too long)
    ok = '{"name": "x"}' + " " * (config.MAX_DOCUMENT_BYTES - 13)
    assert len(ok) == config.MAX_DOCUMENT_BYTES
    assert config.loads(ok).name == "x"


def test_overlong_string_and_list() -> None:
    with pytest.raises(ConfigError) as info:
        config.loads(json.dumps({"description": "x" * 10_001}))
    assert info.value.path == "description" and "10000" in info.value.message
    points = [[float(i), 0.0, 0.0] for i in range(config.MAX_LIST_LENGTH + 1)]
    with pytest.raises(ConfigError) as info:
        config.loads(json.dumps({"reference": {"kind": "waypoints", "points": points}}))
    assert info.value.path == "reference.points"
    assert str(config.MAX_LIST_LENGTH + 1) in info.value.message


def test_not_utf8_and_deep_nesting() -> None:
    with pytest.raises(ConfigError, match="UTF-8"):
        config.loads(b'{"name": "\xff"}')
    with pytest.raises(ConfigError, match="nested too deeply"):
        config.loads("[" * 100_000 + "]" * 100_000)


def test_unreadable_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.json"
    with pytest.raises(ConfigError) as info:
        config.load(str(missing))
    assert info.value.path == "" and str(missing) in info.value.message


def test_construction_validates_like_loading() -> None:
    with pytest.raises(ConfigError) as info:
        config.VehicleConfig(mass="60")  # type: ignore[arg-type]
    assert info.value.path == "mass"
    with pytest.raises(ConfigError) as info:
        config.MpcConfig(np=4, nc=5)
    assert info.value.path == "nc"
    with pytest.raises(ConfigError) as info:
        config.RunConfig(sim=config.SimConfig(inner_dt=0.03))
    assert info.value.path == "sim.inner_dt"
    # lists are normalised to tuples of floats
    assert config.LimitsConfig(nu_max=[1, 2, 3, 4]).nu_max == (1.0, 2.0, 3.0, 4.0)  # type: ignore


def test_huge_integer_literal_is_a_config_error() -> None:
    with pytest.raises(ConfigError) as info:
        config.loads('{"vehicle": {"mass": 1' + "0" * 400 + "}}")
    assert info.value.path == "vehicle.mass"


def test_integer_beyond_the_digit_limit_is_a_config_error() -> None:
    with pytest.raises(ConfigError):
        config.loads('{"mpc": {"np": ' + "1" * 5000 + "}}")


def test_waypoint_coordinates_are_range_checked() -> None:
    doc = {"reference": {"kind": "waypoints", "points": [[0, 0, 0], [1e9, 0, 0]]}}
    with pytest.raises(ConfigError) as info:
        config.loads(json.dumps(doc))
    assert info.value.path == "reference.points[1][0]"


# ---------------------------------------------------------------------------------------------
# with_values and parse_assignment (the CLI's --set and the dashboard's edits)
# ---------------------------------------------------------------------------------------------


def test_with_values_sets_fields_and_elements(spiral_cfg: config.RunConfig) -> None:
    new = config.with_values(spiral_cfg, {"mpc.np": 20, "limits.nu_max[0]": 2.5,
                                     "controller": "pid", "thrusters.saturate": False})
    assert new.mpc.np == 20
    assert new.limits.nu_max == (2.5, 2.0, 2.0, 2.0)
    assert new.controller == "pid" and new.thrusters.saturate is False
    # everything else is untouched, and the original is not modified
    assert new.vehicle == spiral_cfg.vehicle and new.reference == spiral_cfg.reference
    assert spiral_cfg.mpc.np == 10 and spiral_cfg.limits.nu_max[0] == 3.0
    assert config.with_values(spiral_cfg, {}) == spiral_cfg


def test_with_values_whole_section_and_nested_element(polyline_cfg: config.RunConfig) -> None:
    new = config.with_values(polyline_cfg, {"reference.points[1]": [6.0, 3.0, 2.0]})
    assert new.reference.points[1] == (6.0, 3.0, 2.0)
    assert new.reference.points[0] == polyline_cfg.reference.points[0]
    spiral = config.with_values(polyline_cfg, {"reference": {"kind": "spiral", "radius": 2.0}})
    assert spiral.reference == config.SpiralReference(radius=2.0)


@pytest.mark.parametrize(("values", "path", "shows"), [
    ({"mpc.foo": 1}, "mpc.foo", "unknown key"),
    ({"nosuch": 1}, "nosuch", "unknown key"),
    ({"nosuch.field": 1}, "nosuch", "unknown section"),
    ({"mpc.np.deeper": 1}, "mpc.np.deeper", "unknown key"),
    ({"limits.nu_max[4]": 1.0}, "limits.nu_max[4]", "out of range"),
    ({"limits.nu_max[x]": 1.0}, "limits.nu_max[x]", "whole number"),
    ({"limits.nu_max[-1]": 1.0}, "limits.nu_max[-1]", "whole number"),
    ({"mpc.np[0]": 1}, "mpc.np[0]", "out of range"),
    # values are validated as a whole, with the field's own path
    ({"mpc.np": "20"}, "mpc.np", "'20'"),
    ({"limits.nu_max[1]": float("nan")}, "limits.nu_max[1]", "nan"),
    ({"mpc.nc": 11}, "mpc.nc", "got 11"),
    ({"limits.nu_max[0]": -3.0}, "limits.nu_min[0]", "-3"),
    ({"mpc.sample_time": 0.15, "sim.inner_dt": 0.02}, "sim.inner_dt", "0.02"),
])
def test_with_values_errors(spiral_cfg: config.RunConfig, values: dict[str, Any], path: str,
                            shows: str) -> None:
    with pytest.raises(ConfigError) as info:
        config.with_values(spiral_cfg, values)
    assert info.value.path == path
    assert shows in info.value.message


@pytest.mark.parametrize(("text", "expected"), [
    ("mpc.np=20", ("mpc.np", 20)),
    ("limits.nu_max=[1, 2, 3, 4.5]", ("limits.nu_max", [1, 2, 3, 4.5])),
    ("thrusters.saturate=false", ("thrusters.saturate", False)),
    ("controller=pid", ("controller", "pid")),  # a bare word is a string
    ('name="true"', ("name", "true")),  # a quoted JSON string stays a string
    ("name=a=b", ("name", "a=b")),  # only the first '=' separates
    ("  mpc.np = 20", ("mpc.np", 20)),
    ("description=", ("description", "")),
    ("limits.nu_max[0]=2.5", ("limits.nu_max[0]", 2.5)),
])
def test_parse_assignment(text: str, expected: tuple[str, Any]) -> None:
    path, value = config.parse_assignment(text)
    assert (path, value) == expected
    assert type(value) is type(expected[1])


def test_parse_assignment_non_finite_is_rejected_by_the_field(spiral_cfg: config.RunConfig) -> None:
    path, value = config.parse_assignment("sim.duration=NaN")
    assert path == "sim.duration" and math.isnan(value)
    with pytest.raises(ConfigError) as info:
        config.with_values(spiral_cfg, {path: value})
    assert info.value.path == "sim.duration" and "finite" in info.value.message
    _, value = config.parse_assignment("sim.duration=-Infinity")
    assert value == float("-inf")


@pytest.mark.parametrize("text", ["mpc.np", "=3", "  =3", ""])
def test_parse_assignment_errors(text: str) -> None:
    with pytest.raises(ConfigError) as info:
        config.parse_assignment(text)
    assert info.value.path == "" and "SECTION.FIELD=VALUE" in info.value.message


def test_config_error_under() -> None:
    assert config.ConfigError("[2]", "m").under("limits.nu_max").path == "limits.nu_max[2]"
    assert config.ConfigError("np", "m").under("mpc").path == "mpc.np"
    assert config.ConfigError("", "m").under("mpc").path == "mpc"
    assert config.ConfigError("np", "m").under("").path == "np"


# ---------------------------------------------------------------------------------------------
# Per-controller overrides (calibrated presets) and fields left out at their default
# ---------------------------------------------------------------------------------------------


def test_controller_overrides_apply_to_their_controller_only() -> None:
    cfg = config.with_values(config.RunConfig(), {"controller_overrides": [
        "backstepping:smc.k=[1, 2, 3, 4]", 'backstepping:smc.command_hold="step"',
        "pid:pid.kp[0]=50"]})
    bs = config.for_controller(cfg, "backstepping")
    assert bs.controller == "backstepping" and bs.smc.k == (1.0, 2.0, 3.0, 4.0)
    assert bs.smc.command_hold == "step" and bs.pid.kp[0] == 100.0
    assert not bs.controller_overrides  # applied: the run's own config carries none
    mpc = config.for_controller(cfg, "mpc-smc")
    assert mpc.smc == config.SmcConfig() and mpc.controller == "mpc-smc"
    assert config.for_controller(cfg, "pid").pid.kp[0] == 50.0
    assert config.loads(config.dumps(cfg)) == cfg
    plain = config.RunConfig()
    assert config.for_controller(plain) is plain


@pytest.mark.parametrize(("overrides", "path", "words"), [
    (["backstepping:smc.k=[1, 2]"], "controller_overrides", "expected 4 values"),
    (["lqr:smc.k=1"], "controller_overrides[0]", "CONTROLLER one of"),
    (["backstepping smc.k=1"], "controller_overrides[0]", "CONTROLLER:SECTION.FIELD=JSON"),
    (["pid:ok", "backstepping:smc.kk=1"], "controller_overrides[0]", "SECTION.FIELD=VALUE"),
    (["backstepping:smc.kk=1"], "controller_overrides[0]", "smc.kk: unknown key"),
    (["pid:meta.preset=1"], "controller_overrides[0]", "cannot override"),
    (["pid:controller=mpc-smc"], "controller_overrides[0]", "cannot override"),
    (["backstepping:smc.lam[7]=1"], "controller_overrides[0]", "index out of range"),
    (["backstepping:sim.inner_dt=0.03"], "controller_overrides", "must divide"),
])
def test_bad_controller_overrides_name_the_field(overrides: list[str], path: str,
                                                 words: str) -> None:
    with pytest.raises(ConfigError) as err:
        config.with_values(config.RunConfig(), {"controller_overrides": overrides})
    assert err.value.path == path and words in str(err.value)


def test_fields_at_their_default_are_left_out_of_documents() -> None:
    doc = config.to_dict(config.RunConfig())
    assert "controller_overrides" not in doc and "calibration" not in doc["meta"]
    full = config.to_dict(config.RunConfig(), complete=True)
    assert full["controller_overrides"] == [] and full["meta"]["calibration"]["fit"] == ""
    cfg = config.with_values(config.RunConfig(), {"meta.calibration.fit": "spiral",
                                                  "meta.calibration.unknowns": ["bs_k"]})
    assert config.to_dict(cfg)["meta"]["calibration"]["unknowns"] == ["bs_k"]
    assert config.loads(config.dumps(cfg)) == cfg
