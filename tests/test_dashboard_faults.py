"""The dashboard's Faults folder and the scene's fault colours, without a browser.

The folder is built on a real (local, unconnected) viser server; its callbacks are driven the
way viser would call them, and the effect is read where the promise lives: in the runner's
pending config, then in the simulation once the runner's thread has applied it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import viser
from support import PATIENCE, poll

from uuv_dash import config as conf
from uuv_dash.dashboard import plots
from uuv_dash.dashboard.history import RunHistory
from uuv_dash.dashboard.panels import CUSTOM_VEHICLE, Panels
from uuv_dash.dashboard.runner import SimRunner
from uuv_dash.dashboard.scene import DEAD_GREY, fault_colors, thrust_colors
from uuv_dash.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]
CLIENT = object()  # stands for the browser that clicked (None means our own write)


def test_fault_colours_grey_out_dead_and_fade_weak_thrusters() -> None:
    thrust = np.array([0.2, 0.9, 1.2, 0.5, 0.0])
    base = thrust_colors(thrust)
    e = np.array([1.0, 0.0, 0.5, 1.0, 0.0])
    got = fault_colors(base, e)
    np.testing.assert_array_equal(got[[0, 3]], base[[0, 3]])  # healthy: unchanged
    np.testing.assert_array_equal(got[[1, 4]], [DEAD_GREY, DEAD_GREY])  # dead: grey always
    np.testing.assert_array_equal(got[2], np.round((base[2] + DEAD_GREY) / 2.0))  # half way
    assert got.dtype == np.uint8


@pytest.fixture
def panel() -> Iterator[tuple[Panels, SimRunner]]:
    cfg = conf.with_values(conf.load(str(ROOT / "presets" / "spiral.json")),
                           {"sim.duration": 1e4})
    runner = SimRunner(cfg, preset="spiral", speed=None, playing=False)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield Panels(server, runner, ROOT / "presets"), runner
    finally:
        if runner.alive:
            runner.stop(PATIENCE)
        server.stop()


def test_fail_button_kills_the_chosen_thruster_through_the_runner(
        panel: tuple[Panels, SimRunner]) -> None:
    panels, runner = panel
    panels.fail_choice.value = "T3"
    panels._fail_thruster(None)  # a programmatic event changes nothing
    assert runner.latest_config().faults.efficiency == (1.0,) * 5
    panels._fail_thruster(CLIENT)  # type: ignore[arg-type]
    assert runner.latest_config().faults.efficiency == (1.0, 1.0, 0.0, 1.0, 1.0)
    # applied by the simulation thread at its next step, not by the callback
    assert runner.snapshot().cfg.faults.efficiency == (1.0,) * 5
    runner.start()
    runner.step()
    snap = poll("the fault to reach the simulation and a step to run with it",
                lambda: (s := runner.snapshot()).cfg.faults.efficiency[2] == 0.0
                and s.main.steps == 1 and s)
    assert snap.t > 0.0


def test_efficiency_slider_commits_like_every_edit(panel: tuple[Panels, SimRunner]) -> None:
    panels, runner = panel
    binding = next(b for b in panels.bindings if b.key == "faults.efficiency[1]")
    assert binding.handle.label == "T2 efficiency"
    binding.handle.value = 0.4
    panels._record(binding, CLIENT, 0.4)  # type: ignore[arg-type]
    panels.tick(runner.snapshot(), now=1e12)  # long settled
    assert runner.latest_config().faults.efficiency[1] == pytest.approx(0.4)


def test_folder_has_every_thruster_and_the_allocation_choices(
        panel: tuple[Panels, SimRunner]) -> None:
    panels, _ = panel
    keys = {b.key for b in panels.bindings}
    assert {f"faults.efficiency[{i}]" for i in range(5)} <= keys
    assert {"faults.aware", "thrusters.allocation"} <= keys
    allocation = next(b for b in panels.bindings if b.key == "thrusters.allocation")
    assert tuple(allocation.handle.options) == conf.ALLOCATIONS
    assert tuple(panels.fail_choice.options) == ("T1", "T2", "T3", "T4", "T5")
    assert panels.vehicle.value == "falcon"


def test_another_vehicle_gets_a_fault_control_per_thruster(
        panel: tuple[Panels, SimRunner]) -> None:
    """Choosing the BlueROV2 Heavy (a restart) rebuilds the Faults folder for its eight
    thrusters; the quick fault and a slider then act on T8, and the choice shows what runs."""
    panels, runner = panel
    panels.vehicle.value = "bluerov2-heavy"
    panels._on_vehicle(panels.vehicle.value, CLIENT)  # type: ignore[arg-type]
    cfg = runner.latest_config()
    assert cfg.vehicle.name == "bluerov2-heavy" and len(cfg.units) == 8
    panels.tick(runner.snapshot(), now=1e12)
    keys = [b.key for b in panels.bindings]
    assert [k for k in keys if k.startswith("faults.efficiency")] == [
        f"faults.efficiency[{i}]" for i in range(8)]  # each once: the old five are gone
    assert tuple(panels.fail_choice.options) == tuple(f"T{i}" for i in range(1, 9))
    panels.fail_choice.value = "T8"
    panels._fail_thruster(CLIENT)  # type: ignore[arg-type]
    assert runner.latest_config().faults.efficiency == (1.0,) * 7 + (0.0,)
    slider = next(b for b in panels.bindings if b.key == "faults.efficiency[6]")
    assert slider.handle.label == "T7 efficiency"
    slider.handle.value = 0.5
    panels._record(slider, CLIENT, 0.5)  # type: ignore[arg-type]
    panels.tick(runner.snapshot(), now=2e12)
    assert runner.latest_config().faults.efficiency[6] == pytest.approx(0.5)
    assert panels.vehicle.value == "bluerov2-heavy"
    # edited vehicle data is no longer the shipped vehicle's
    runner.propose({"vehicle.mass": 14.0})
    panels.tick(runner.snapshot(), now=3e12)
    assert panels.vehicle.value == CUSTOM_VEHICLE
    # back to the FALCON: five again
    panels.vehicle.value = "falcon"
    panels._on_vehicle(panels.vehicle.value, CLIENT)  # type: ignore[arg-type]
    panels.tick(runner.snapshot(), now=4e12)
    assert tuple(panels.fail_choice.options) == ("T1", "T2", "T3", "T4", "T5")
    assert runner.latest_config().vehicle.name == ""


def test_a_hold_the_new_vehicle_cannot_make_is_switched_off(tmp_path: Path) -> None:
    cfg = conf.load(str(ROOT / "presets" / "bluerov2-heavy-spiral.json"))
    runner = SimRunner(cfg, preset="bluerov2-heavy-spiral", speed=None, playing=False)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        panels = Panels(server, runner, ROOT / "presets")
        assert panels.vehicle.value == "bluerov2-heavy"
        assert len([b for b in panels.bindings if b.key.startswith("faults.eff")]) == 8
        panels.vehicle.value = "falcon"
        panels._on_vehicle(panels.vehicle.value, CLIENT)  # type: ignore[arg-type]
        new = runner.latest_config()
        assert len(new.units) == 5 and new.plant.attitude_kp == (0.0, 0.0)
        assert new.plant.model == "6dof"  # the plant is kept
    finally:
        server.stop()


def test_force_plot_shows_delivered_against_demanded() -> None:
    """Unaware of a dead T1, the delivered force falls short of the demand from 10 s on; the
    plot's traces are the history's columns, which are the records' own values."""
    cfg = conf.with_values(conf.load(str(ROOT / "presets" / "spiral-thruster-fault.json")),
                           {"faults.aware": False, "sim.duration": 12.0})
    history = RunHistory("mpc-smc", window=400)
    records = Simulation(cfg).run()
    for rec in records:
        history.add(rec, cfg, 0)
    view = history.view()
    np.testing.assert_array_equal(view.tau, np.array([r.tau for r in records]))
    np.testing.assert_array_equal(view.tau_delivered,
                                  np.array([r.tau_delivered for r in records]))
    frame = plots.force_frame(SimpleNamespace(main=view))  # type: ignore[arg-type]
    fig = plots.fill(plots.new_force(), frame)
    assert {tr.uid for tr in fig.data} == set(frame.traces)
    t = np.asarray(fig.data[0].x)
    gap = np.abs(np.asarray(frame.traces["X delivered"]["y"])
                 - np.asarray(frame.traces["X demanded"]["y"]))
    assert gap[t <= 10.0].max() < 1e-3  # healthy and unsaturated: delivered = demanded
    assert gap[t > 10.5].max() > 5.0  # T1 dead, still asked: the force falls short
