"""The change classification: every config field has its class (a table written out here, so a
new field fails until it is classified), ``Simulation.set_config`` does what each class says
for every field, and the dashboard's runner obeys it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from support import poll

from uuv_dash import config
from uuv_dash.changes import Change, changed_fields, classify, field_change
from uuv_dash.config import (
    ConfigError,
    LawnmowerReference,
    RunConfig,
    WaypointsReference,
    get_path,
    leaf_paths,
    path_meta,
    with_values,
)
from uuv_dash.dashboard.runner import SimRunner, Snapshot
from uuv_dash.sim import Simulation

H, B, R = Change.HOT, Change.REBUILD, Change.RESTART
# Every field of the schema, by section; the reference's per kind.
EXPECTED: dict[str, Change] = {
    "schema_version": R, "name": H, "description": H, "controller": R,
    **{f"vehicle.{f}": H for f in (
        "mass", "iz", "added_mass", "linear_damping", "quadratic_damping", "name", "ix", "iy",
        "inertia_products", "added_mass_pq", "damping_pq",
        "quadratic_damping_pq", "cg", "cb", "buoyancy", "gravity")},
    "plant.model": R, "plant.attitude_kp": R, "plant.attitude_kd": R, "thrusters.units": R,
    **{f"thrusters.{f}": H for f in ("alpha_deg", "lx", "ly", "f_max", "saturate",
                                     "allocation_weights")},
    "thrusters.allocation": B,
    **{f"reference.{f}": H for f in (
        "kind", "center", "radius", "omega", "climb_rate",
        "points", "speeds", "heading_mode", "heading",
        "origin", "lane_length", "lane_spacing", "lanes", "speed")},
    "initial_state.eta": R, "initial_state.nu": R,
    "mpc.np": B, "mpc.nc": B, "mpc.q": H, "mpc.r": H, "mpc.sample_time": B,
    **{f"smc.{f}": H for f in ("lam", "k", "gamma", "feedforward", "command_hold")},
    **{f"limits.{f}": H for f in ("nu_min", "nu_max", "dnu_min", "dnu_max")},
    "backstepping.k": H, "pid.kp": H, "pid.ki": H, "pid.kd": H,
    **{f"disturbance.{f}": H for f in (
        "current", "tau", "mass_mismatch", "damping_mismatch", "noise_eta_std",
        "noise_nu_std", "schedule")},
    "faults.efficiency": H, "faults.events": H, "faults.aware": H,
    "sim.duration": H, "sim.inner_dt": B, "sim.seed": R,
    "meta.preset": H, "meta.exported_at": H, "meta.versions": H,
    **{f"meta.calibration.{f}": H for f in (
        "fit", "objective", "value", "trials", "seed", "date")},
}
SPECIAL: dict[str, Any] = {  # values that keep the config consistent
    "mpc.np": 12, "mpc.nc": 4, "mpc.sample_time": 0.2, "sim.inner_dt": 0.005,
    "controller": "backstepping", "meta.versions": {"numpy": "0"},
    "faults.events": [{"thruster": 2, "at": 0.2, "efficiency": 0.5}],
    "disturbance.schedule": [{"at": 0.2, "current": [0.1, 0.0, 0.0]}],
    "thrusters.units": [u.to_dict() for u in RunConfig().units],
}
BASES = {
    "spiral": RunConfig(),
    "waypoints": with_values(RunConfig(), {"reference": config.to_dict(WaypointsReference(
        points=((0.0, 0.0, 0.0), (5.0, 0.0, 1.0), (5.0, 5.0, 1.0)), speeds=(0.5, 0.4)))}),
    "lawnmower": dataclasses.replace(RunConfig(), reference=LawnmowerReference()),
    # the roll and pitch hold needs the 6-DOF plant and thrusters that make K and M
    "bluerov2-6dof": with_values(RunConfig(), {"vehicle": {"name": "bluerov2-heavy"},
                                               "plant.model": "6dof"}),
}


def field_of(path: str) -> str:
    """``"limits.nu_max[0]"`` -> ``"limits.nu_max"``."""
    return ".".join(config.split_path(path)[0])


def schema_fields() -> set[str]:
    return {field_of(p) for cfg in BASES.values() for p in leaf_paths(cfg)}


def other_value(cfg: RunConfig, path: str) -> RunConfig:
    """``cfg`` with the field at ``path`` changed to another valid value."""
    if field_of(path) in SPECIAL:
        return with_values(cfg, {field_of(path): SPECIAL[field_of(path)]})
    current, tp = get_path(cfg, path), path_meta(path, cfg)["type"]
    meta = path_meta(path, cfg)
    if tp is bool:
        candidates: list[Any] = [not current]
    elif tp is str:
        candidates = [c for c in meta["choices"] if c != current] if meta["choices"] else ["x"]
    elif tp is int:
        candidates = [current + 1, current - 1]
    elif tp is float:
        candidates = [current * 1.1, current * 0.9, current + 0.1, current - 0.1]
    else:  # a point of a path
        candidates = [[v + 0.5 for v in current]]
    for value in candidates:
        if value == current:
            continue
        try:
            return with_values(cfg, {path: value})
        except ConfigError:
            continue
    raise AssertionError(f"no other valid value for {path}")


# schema_version has one valid value; a new reference kind replaces the whole section
# (test_classify_takes_the_strongest_change); the other kinds' bases add only their reference.
CASES = [(kind, path) for kind, cfg in BASES.items() for path in leaf_paths(cfg)
         if path not in ("schema_version", "reference.kind")
         and ((kind == "spiral" and not path.startswith("plant.attitude"))
              or (kind == "bluerov2-6dof" and path.startswith("plant.attitude"))
              or (kind in ("waypoints", "lawnmower") and path.startswith("reference.")))]


def test_the_table_covers_every_field_of_the_schema() -> None:
    assert schema_fields() == set(EXPECTED)


@pytest.mark.parametrize(("kind", "path"), CASES)
def test_every_field_is_classified_and_set_config_obeys(kind: str, path: str) -> None:
    old = BASES[kind]
    new = other_value(old, path)
    assert changed_fields(old, new) == [field_of(path)]
    expected = EXPECTED[field_of(path)]
    assert field_change(path) is expected
    assert classify(old, new) is expected and classify(new, old) is expected
    sim = Simulation(old)
    for _ in range(3):
        sim.step()
    t, eta, nu, sigma = sim.t, sim.eta.copy(), sim.nu.copy(), sim.smc_state.sigma1.copy()
    outer = sim.outer
    assert sim.set_config(new) is expected and sim.cfg is new
    if expected is Change.RESTART:
        assert sim.t == 0.0 and sim.k == 0
        np.testing.assert_array_equal(sim.eta, new.initial_state.eta)
        assert sim.controller == new.controller
    else:
        assert sim.t == t and sim.outer is outer
        np.testing.assert_array_equal(sim.eta, eta)
        np.testing.assert_array_equal(sim.nu, nu)
        np.testing.assert_array_equal(sim.smc_state.sigma1, sigma)
    rec = sim.step()  # and the new config runs
    period = new.inner_steps * new.sim.inner_dt
    assert rec.t == pytest.approx((0.0 if expected is Change.RESTART else t) + period)


def test_classify_takes_the_strongest_change() -> None:
    cfg = RunConfig()
    assert classify(cfg, cfg) is Change.NONE
    assert classify(cfg, with_values(cfg, {"mpc.q[0]": 2.0, "mpc.np": 20})) is Change.REBUILD
    assert classify(cfg, with_values(cfg, {"mpc.np": 20, "sim.seed": 3})) is Change.RESTART
    swapped = with_values(cfg, {"reference": config.to_dict(LawnmowerReference())})
    assert changed_fields(cfg, swapped) == ["reference"] and classify(cfg, swapped) is H
    assert field_change("reference.kind") is EXPECTED["reference.kind"]
    assert field_change("schema_version") is EXPECTED["schema_version"]
    assert [c.value for c in Change] == ["none", "hot", "rebuild", "restart"]


def test_a_rebuilt_period_keeps_t_on_its_new_grid() -> None:
    sim = Simulation(RunConfig())
    for _ in range(3):
        sim.step()
    assert sim.set_config(with_values(sim.cfg, {"mpc.sample_time": 0.25})) is Change.REBUILD
    times = [sim.step().t for _ in range(4)]
    np.testing.assert_allclose(times, [0.3 + 0.25 * k for k in range(1, 5)], rtol=0, atol=1e-12)


# --- the dashboard's runner obeys the class --------------------------------------------------


def wait_for(runner: SimRunner, pred: Callable[[Snapshot], bool]) -> Snapshot:
    """The first published snapshot that satisfies ``pred`` (support.poll's patience)."""
    return poll("the runner's snapshot", lambda: pred(s := runner.snapshot()) and s)


@pytest.mark.parametrize(("change", "values"), [
    (Change.HOT, {"mpc.q[0]": 3.0, "smc.k[0]": 50.0}),
    (Change.REBUILD, {"mpc.np": 15, "mpc.nc": 6}),
    (Change.RESTART, {"sim.seed": 7}),
])
def test_the_runner_applies_each_class_as_classified(change: Change,
                                                     values: dict[str, Any]) -> None:
    cfg = with_values(RunConfig(), {"initial_state.eta": [1.0, 0.0, 0.0, 0.0]})
    assert classify(cfg, with_values(cfg, values)) is change
    runner = SimRunner(cfg, playing=False)
    runner.start()
    try:
        runner.step(5)
        before = wait_for(runner, lambda s: s.main.steps == 5)
        eta = runner._sim.eta.copy()  # read while the thread is paused and idle
        runner.propose(values)
        after = wait_for(runner, lambda s: s.cfg_version > before.cfg_version)
        if change is Change.RESTART:
            assert after.t == 0.0 and after.run_id > before.run_id
            np.testing.assert_array_equal(runner._sim.eta, cfg.initial_state.eta)
        else:
            assert after.t == before.t == pytest.approx(0.5) and after.run_id == before.run_id
            if change is Change.HOT:
                np.testing.assert_array_equal(runner._sim.eta, eta)
    finally:
        runner.stop()
