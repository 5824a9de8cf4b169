"""Thruster faults and the disturbance schedule: config sections, validation, evaluation at t."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uuv_dash import config as conf
from uuv_dash.config import ConfigError, DisturbanceConfig, DisturbanceStep, FaultEvent
from uuv_dash.config import FaultsConfig as Faults
from uuv_dash.events import disturbance, disturbance_at, efficiencies

# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------

FULL = {
    "thrusters": {"allocation": "qp", "allocation_weights": [1.0, 2.0, 0.5, 10.0]},
    "faults": {"efficiency": [1.0, 0.8, 1.0, 1.0, 1.0], "aware": False,
               "events": [{"thruster": 1, "at": 10.0, "efficiency": 0.0},
                          {"thruster": 3, "at": 4.5, "efficiency": 0.5}]},
    "disturbance": {"schedule": [{"at": 12.0, "current": [0.0, 0.3, 0.0]},
                                 {"at": 20.0, "tau": [1.0, 2.0, 3.0, 4.0], "ramp_s": 2.5}]},
}


def test_new_sections_round_trip_exactly() -> None:
    cfg = conf.loads(json.dumps(FULL))
    assert cfg.thrusters.allocation == "qp"
    assert cfg.faults.events[1] == FaultEvent(thruster=3, at=4.5, efficiency=0.5)
    assert cfg.disturbance.schedule[0] == DisturbanceStep(at=12.0, current=(0.0, 0.3, 0.0))
    assert cfg.disturbance.schedule[1].ramp_s == 2.5
    text = conf.dumps(cfg)
    assert conf.loads(text) == cfg and conf.dumps(conf.loads(text)) == text
    assert json.loads(text)["faults"]["events"][0] == {"thruster": 1, "at": 10.0,
                                                       "efficiency": 0.0}


def test_defaults_change_nothing() -> None:
    cfg = conf.RunConfig()
    assert cfg.thrusters.allocation == "pinv" and cfg.faults.events == ()
    assert cfg.faults.efficiency == (1.0,) * 5 and cfg.disturbance.schedule == ()


def bad(path: list, value: object) -> dict:
    doc = json.loads(json.dumps(FULL))
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return doc


@pytest.mark.parametrize(("path", "value", "field", "text"), [
    (["faults", "events", 0, "thruster"], 6, "faults.events[0].thruster", "must be <= 5"),
    (["faults", "events", 1, "thruster"], 0, "faults.events[1].thruster", "must be >= 1"),
    (["faults", "events", 1, "thruster"], 1.5, "faults.events[1].thruster", "integer"),
    (["faults", "events", 0, "efficiency"], 1.2, "faults.events[0].efficiency", "<= 1"),
    (["faults", "events", 0, "efficiency"], -0.1, "faults.events[0].efficiency", ">= 0"),
    (["faults", "events", 0, "at"], -1.0, "faults.events[0].at", ">= 0"),
    (["faults", "events", 0, "when"], 1.0, "faults.events[0].when", "unknown key"),
    (["faults", "events", 0], 3, "faults.events[0]", "expected an object"),
    (["faults", "events"], {"thruster": 1}, "faults.events", "expected a list"),
    (["faults", "efficiency"], [1.0] * 4, "faults.efficiency", "expected 5 values"),
    (["faults", "aware"], "yes", "faults.aware", "true or false"),
    (["thrusters", "allocation"], "lsq", "thrusters.allocation", "one of pinv, scaled, qp"),
    (["thrusters", "allocation_weights"], [1.0, 0.0, 1.0, 1.0],
     "thrusters.allocation_weights[1]", ">= 0.01"),
    (["disturbance", "schedule", 1, "at"], 12.0, "disturbance.schedule[1].at",
     "must be > schedule[0].at"),
    (["disturbance", "schedule", 0, "current"], [0.0, 9.0, 0.0],
     "disturbance.schedule[0].current[1]", "<= 5"),
    (["disturbance", "schedule", 1, "ramp_s"], -2.0, "disturbance.schedule[1].ramp_s", ">= 0"),
    (["disturbance", "schedule", 0, "tau"], [1.0], "disturbance.schedule[0].tau",
     "expected 4 values"),
])
def test_bad_values_name_the_field(path: list, value: object, field: str, text: str) -> None:
    with pytest.raises(ConfigError) as info:
        conf.loads(json.dumps(bad(path, value)))
    assert info.value.path == field
    assert text in info.value.message
    assert str(info.value).startswith(field + ": ")


def test_too_many_events_are_refused_by_length() -> None:
    doc = {"faults": {"events": [{"thruster": 1}] * (conf.MAX_LIST_LENGTH + 1)}}
    with pytest.raises(ConfigError) as info:
        conf.loads(json.dumps(doc))
    assert info.value.path == "faults.events" and "too long" in info.value.message


def test_with_values_reaches_the_new_fields() -> None:
    cfg = conf.with_values(conf.RunConfig(), {"faults.efficiency[0]": 0.0,
                                              "thrusters.allocation": "scaled",
                                              "faults.events": [{"thruster": 2, "at": 1.0}]})
    assert cfg.faults.efficiency[0] == 0.0 and cfg.thrusters.allocation == "scaled"
    assert cfg.faults.events == (FaultEvent(thruster=2, at=1.0, efficiency=0.0),)
    with pytest.raises(ConfigError) as info:
        conf.with_values(cfg, {"faults.efficiency[5]": 0.5})
    assert info.value.path == "faults.efficiency[5]"


# ---------------------------------------------------------------------------------------------
# Evaluation at time t
# ---------------------------------------------------------------------------------------------


def test_efficiency_follows_the_events() -> None:
    f = Faults(efficiency=(1.0, 1.0, 1.0, 1.0, 0.5),
               events=(FaultEvent(thruster=1, at=10.0, efficiency=0.0),
                       FaultEvent(thruster=5, at=5.0, efficiency=0.5),
                       FaultEvent(thruster=1, at=12.0, efficiency=0.7),
                       FaultEvent(thruster=2, at=3.0, efficiency=0.2),
                       FaultEvent(thruster=2, at=3.0, efficiency=0.4)))
    got = efficiencies(f, np.array([0.0, 4.99, 5.0, 9.999, 10.0, 11.0, 12.0, 100.0]))
    np.testing.assert_array_equal(got, [
        [1.0, 1.0, 1.0, 1.0, 0.5],
        [1.0, 0.4, 1.0, 1.0, 0.5],  # equal times: the later entry
        [1.0, 0.4, 1.0, 1.0, 0.25],  # the event multiplies the base health
        [1.0, 0.4, 1.0, 1.0, 0.25],
        [0.0, 0.4, 1.0, 1.0, 0.25],  # from `at` on, inclusive
        [0.0, 0.4, 1.0, 1.0, 0.25],
        [0.7, 0.4, 1.0, 1.0, 0.25],  # the latest event replaces the earlier one
        [0.7, 0.4, 1.0, 1.0, 0.25],
    ])


def test_schedule_steps_and_ramps() -> None:
    d = DisturbanceConfig(current=(0.1, 0.0, 0.0), tau=(1.0, 0.0, 0.0, 0.0), schedule=(
        DisturbanceStep(at=2.0, current=(0.0, 0.3, 0.0)),
        DisturbanceStep(at=5.0, current=(0.0, 0.0, 0.4), tau=(0.0, 0.0, 0.0, 8.0), ramp_s=4.0),
        DisturbanceStep(at=7.0, current=(1.0, 0.0, 0.0), ramp_s=2.0)))
    t = np.array([0.0, 1.999, 2.0, 5.0, 6.0, 7.0, 8.0, 9.0, 50.0])
    current, tau = disturbance(d, t)
    np.testing.assert_allclose(current, [
        [0.1, 0.0, 0.0], [0.1, 0.0, 0.0],
        [0.0, 0.3, 0.0],  # a step, from its time on
        [0.0, 0.3, 0.0],  # a ramp starts from the values in force
        [0.0, 0.225, 0.1],  # a quarter of the way
        [0.0, 0.15, 0.2],  # half way, when the next step starts ramping from here
        [0.5, 0.075, 0.1],
        [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], atol=1e-15)
    np.testing.assert_allclose(tau[:, 3], [0, 0, 0, 0, 2.0, 4.0, 2.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(tau[:3, 0], [1.0, 1.0, 0.0])  # a step replaces tau too
    c, tq = disturbance_at(d, 6.0)
    np.testing.assert_array_equal(c, current[4])
    np.testing.assert_array_equal(tq, tau[4])


def test_no_schedule_is_the_constant_disturbance() -> None:
    d = DisturbanceConfig(current=(0.2, -0.1, 0.0), tau=(1.0, 2.0, 3.0, 4.0))
    current, tau = disturbance(d, np.linspace(0.0, 30.0, 7))
    assert (current == [0.2, -0.1, 0.0]).all() and (tau == [1.0, 2.0, 3.0, 4.0]).all()


def test_long_schedules_evaluate_without_recursion() -> None:
    steps = tuple(DisturbanceStep(at=float(i), current=(0.0, i % 2 * 0.1, 0.0), ramp_s=0.5)
                  for i in range(conf.MAX_LIST_LENGTH))
    current, _ = disturbance(DisturbanceConfig(schedule=steps), np.array([1999.5, 2500.0]))
    np.testing.assert_allclose(current[:, 1], [0.1, 0.1])
