"""The 6-DOF plant in the closed loop, vehicles in the config, and the checks that name a field."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from uuv_dash import config
from uuv_dash.config import ConfigError, PlantConfig, RunConfig
from uuv_dash.metrics import metrics
from uuv_dash.presets import PRESET_DIR, load_preset
from uuv_dash.records import csv_columns, records_csv
from uuv_dash.sim import Simulation
from uuv_dash.vehicles import load_vehicle


def six(cfg: RunConfig) -> RunConfig:
    return dataclasses.replace(cfg, plant=PlantConfig(model="6dof"))


def named(name: str, **extra: object) -> RunConfig:
    doc = json.loads(config.dumps(load_preset("spiral")))
    doc["vehicle"] = {"name": name}
    doc["faults"].pop("efficiency")
    doc.update(extra)
    return config.loads(json.dumps(doc))


def test_version_1_documents_load_unchanged() -> None:
    text = (PRESET_DIR / "spiral.json").read_text(encoding="utf-8")
    old = text.replace('"schema_version": 2', '"schema_version": 1')
    assert old != text
    assert config.loads(old) == config.loads(text)
    assert config.dumps(config.loads(old)) == text


def test_a_named_vehicle_takes_its_data_and_the_export_carries_it() -> None:
    cfg = named("bluerov2-heavy")
    v = load_vehicle("bluerov2-heavy")
    assert cfg.vehicle_data.units == v.units
    assert np.array_equal(cfg.vehicle_data.m_rb(), v.m_rb())
    assert np.array_equal(cfg.vehicle_data.m_a(), v.m_a())
    assert cfg.vehicle_data.buoyancy == v.buoyancy
    assert cfg.faults.efficiency == (1.0,) * 8
    doc = json.loads(config.dumps(cfg))
    assert len(doc["thrusters"]["units"]) == 8  # full data: no reference to the shipped file
    assert doc["vehicle"]["mass"] == 13.5 and doc["vehicle"]["buoyancy"] == v.buoyancy
    assert config.loads(config.dumps(cfg)) == cfg
    rex = named("rexrov")
    assert np.array_equal(rex.vehicle_data.m_a(), load_vehicle("rexrov").m_a())


@pytest.mark.parametrize("change, field", [
    ({"initial_state": {"eta": [1, 0, 0, 0, 0, 0]}}, "initial_state.eta"),
    ({"initial_state": {"nu": [0, 0, 0]}}, "initial_state.nu"),
    ({"vehicle": {"mass": 0.0}}, "vehicle.mass"),
    ({"vehicle": {"ix": -1.0}}, "vehicle.ix"),
    ({"vehicle": {"name": "nautilus"}}, "vehicle.name"),
    ({"faults": {"efficiency": [1, 1, 1, 1, 1, 1]}}, "faults.efficiency"),
    ({"faults": {"events": [{"thruster": 6, "at": 1.0}]}}, "faults.events[0].thruster"),
    ({"thrusters": {"units": [{"name": "A", "position": [0, 0, 0], "direction": [0, 0, 0],
                               "f_min": -1, "f_max": 1}]}}, "thrusters.units[0].direction"),
    ({"thrusters": {"units": [{"name": "A", "position": [0, 0, 0], "direction": [1, 0, 0],
                               "f_min": 5, "f_max": 1}]}}, "thrusters.units[0].f_min"),
    ({"thrusters": {"units": [{"name": "A", "position": [0, 0, 0], "direction": [1, 0, 0],
                               "f_min": -1, "f_max": 1}]}}, "thrusters.units"),
    ({"plant": {"model": "9dof"}}, "plant.model"),
])
def test_bad_vehicle_input_names_the_field(change: dict, field: str) -> None:
    doc = json.loads(config.dumps(RunConfig()))
    for section, values in change.items():
        doc[section] = {**doc.get(section, {}), **values} if section != "vehicle" \
            or "name" not in values else values
    with pytest.raises(ConfigError) as err:
        config.loads(json.dumps(doc))
    assert err.value.path == field


def test_six_values_of_state_need_the_six_dof_plant() -> None:
    cfg = six(RunConfig())
    ok = dataclasses.replace(cfg, initial_state=config.InitialState(
        eta=(1.0, 0.0, 0.0, 0.1, -0.05, 0.0), nu=(0.0,) * 6))
    sim = Simulation(ok)
    assert sim.x6 is not None and sim.x6[3] == 0.1 and sim.x6[4] == -0.05
    assert sim.eta.tolist() == [1.0, 0.0, 0.0, 0.0]


def test_falcon_on_the_six_dof_plant_tracks_the_spiral_and_records_roll_and_pitch() -> None:
    cfg = dataclasses.replace(six(load_preset("spiral")),
                              sim=dataclasses.replace(load_preset("spiral").sim, duration=12.0))
    records = Simulation(cfg).run()
    m = metrics(records, cfg)
    assert all(r.eta6 is not None and r.roll_pitch is not None for r in records)
    assert m["rms_position_error_after_5s_m"] < 0.1
    assert 1e-3 < m["max_abs_pitch_rad"] < 0.5  # the 6-DOF plant pitches; it stays upright
    assert m["max_abs_roll_rad"] < 0.5
    assert m["cmd_limit_violations"] == 0 and not m["diverged"]
    for r in records:  # what the controllers see is the 6-DOF state's 4-DOF part
        assert r.eta.tolist() == r.eta6[[0, 1, 2, 5]].tolist()
    text = records_csv(records)
    header = text.splitlines()[0].split(",")
    assert header == csv_columns(5, True) and "eta_phi" in header and "nu_q" in header
    row = text.splitlines()[-1].split(",")
    assert float(row[header.index("eta_theta")]) == records[-1].eta6[4]


def test_four_dof_records_have_no_six_dof_part() -> None:
    cfg = dataclasses.replace(RunConfig(), sim=dataclasses.replace(RunConfig().sim,
                                                                   duration=0.5))
    records = Simulation(cfg).run()
    assert all(r.eta6 is None and r.roll_pitch is None for r in records)
    m = metrics(records, cfg)
    assert m["max_abs_roll_rad"] == 0.0 and m["max_abs_pitch_rad"] == 0.0


def test_bluerov2_heavy_runs_with_eight_thrusters_and_a_per_thruster_fault() -> None:
    cfg = named("bluerov2-heavy", plant={"model": "6dof"})
    cfg = config.with_values(cfg, {"sim.duration": 3.0, "faults.events": [
        {"thruster": 8, "at": 1.0, "efficiency": 0.0}]})
    records = Simulation(cfg).run()
    assert records[-1].thrust.shape == (8,) and records[-1].efficiency.shape == (8,)
    assert records[-1].efficiency[7] == 0.0 and records[0].efficiency[7] == 1.0
    late = np.array([r.thrust_delivered for r in records if r.t > 1.0 + 1e-9])
    assert np.all(late[:, 7] == 0.0)  # the dead thruster delivers nothing
    assert np.all(np.abs(np.array([r.thrust_delivered for r in records])) <= 1.0 + 1e-12)
    assert records[-1].status != "diverged"


def test_choosing_a_shipped_vehicle_by_assignment() -> None:
    base = load_preset("spiral")
    rov = config.with_values(base, {"vehicle": {"name": "bluerov2-heavy"}})
    assert rov == named("bluerov2-heavy")  # the same as a document naming it
    assert rov.faults.efficiency == (1.0,) * 8 and rov.vehicle.mass == 13.5
    heavier = config.with_values(rov, {"vehicle.mass": 14.0})  # an edit keeps the thrusters
    assert heavier.vehicle.mass == 14.0 and heavier.units == rov.units
    assert config.with_values(rov, {"vehicle.name": "falcon"}) == base  # back: the generator
    rex = config.with_values(rov, {"vehicle.name": "rexrov"})
    assert rex.vehicle.mass == 1862.87 and rex.vehicle_data.units == load_vehicle("rexrov").units


def test_bluerov2_heavy_needs_its_roll_and_pitch_hold_on_the_spiral() -> None:
    """The Munk moments of the BlueROV2 Heavy's added mass (Z_wdot - X_udot = 12 kg against a
    restoring B BG = 1.3 N m) overturn it on the paper's spiral when the allocation only holds
    K = M = 0; the hold K = -kp phi - kd p, M = -kp theta - kd q keeps it level."""
    cfg = named("bluerov2-heavy", plant={"model": "6dof"})
    cfg = config.with_values(cfg, {
        "sim.duration": 8.0, "limits.nu_min": [-1, -0.6, -0.6, -1],
        "limits.nu_max": [1, 0.6, 0.6, 1], "limits.dnu_min": [-0.1] * 4,
        "limits.dnu_max": [0.1] * 4, "smc.k": [22, 27, 32, 2.2],
        "smc.gamma": [5.6, 6.9, 8.1, 0.56]})
    free = metrics(Simulation(cfg).run(), cfg)
    held_cfg = config.with_values(cfg, {"plant.attitude_kp": [7, 7], "plant.attitude_kd": [3, 3]})
    held = metrics(Simulation(held_cfg).run(), held_cfg)
    assert free["max_abs_roll_rad"] > 1.0 or free["max_abs_pitch_rad"] > 1.0  # overturned
    assert held["max_abs_roll_rad"] < 0.2 and held["max_abs_pitch_rad"] < 0.2
    assert held["rms_position_error_after_5s_m"] < 0.4 < 1.0 < free["rms_position_error_after_5s_m"]


def test_a_roll_and_pitch_hold_needs_thrusters_that_make_them() -> None:
    with pytest.raises(ConfigError) as err:  # the FALCON's five make no K or M
        config.with_values(six(RunConfig()), {"plant.attitude_kp": [5, 5]})
    assert err.value.path == "plant.attitude_kp"
    with pytest.raises(ConfigError) as err:
        config.with_values(named("bluerov2-heavy"), {"plant.attitude_kp": [5, 5]})  # 4dof
    assert err.value.path == "plant.attitude_kp"


# docs/plant.md: re-measured on the gains tune found (RMS after 5 s, peak normalised thrust
# T1..T8, max |roll|, max |pitch|).
ROV_RUNS = {
    "bluerov2-heavy-spiral": (0.0229, (0.773, -0.728, 0.786, -0.795, -0.430, -0.463, 0.401,
                                       -0.369), 0.126, 0.035),
    "bluerov2-heavy-polyline": (0.1691, (0.752, 0.657, -0.655, -0.737, -0.850, -0.865, 0.236,
                                         -0.279), 0.052, 0.169),
    "rexrov-spiral": (0.0593, (-0.382, -0.523, -0.348, -0.605, 0.718, -0.747, -0.813, -0.418),
                      0.042, 0.058),
    "rexrov-polyline": (0.0413, (-0.648, -0.854, -0.572, -0.769, 0.881, 0.612, -0.856, -0.898),
                        0.058, 0.127),
}
MASS = {"bluerov2-heavy": 13.5, "rexrov": 1862.87}


@pytest.mark.parametrize("name", sorted(ROV_RUNS))
def test_eight_thruster_presets_track_inside_their_limits(name: str) -> None:
    cfg = load_preset(name)
    assert cfg.plant.model == "6dof" and len(cfg.units) == 8
    assert cfg.vehicle.mass == MASS[cfg.vehicle.name] and name.startswith(cfg.vehicle.name)
    m = metrics(Simulation(cfg).run(), cfg)
    rms, peaks, roll, pitch = ROV_RUNS[name]
    assert m["rms_position_error_after_5s_m"] == pytest.approx(rms, rel=0.02)
    assert m["peak_thrust_norm"] == pytest.approx(peaks, abs=0.005)
    assert max(abs(v) for v in m["peak_thrust_norm"]) <= 0.9  # the study's 10 % margin
    assert m["max_abs_roll_rad"] == pytest.approx(roll, abs=0.005)
    assert m["max_abs_pitch_rad"] == pytest.approx(pitch, abs=0.005)
    assert m["cmd_limit_violations"] == 0 and not m["diverged"]
