"""The dashboard runs any vehicle: the preset list offers every shipped preset, a switch from
the FALCON's five thrusters to the BlueROV2 Heavy's eight (and back) restarts the run with
history rows, thrust and status sized for the new vehicle, and the scene redraws the craft from
its data with each thruster at its pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import viser
from support import PATIENCE, poll

from uuv_dash.dashboard.history import RunHistory
from uuv_dash.dashboard.panels import Panels
from uuv_dash.dashboard.runner import SimRunner
from uuv_dash.dashboard.scene import SceneView
from uuv_dash.dashboard.status import status_markdown
from uuv_dash.presets import load_preset, preset_names
from uuv_dash.sim import Simulation
from uuv_dash.vehicles import hull_box

PRESETS = Path(__file__).resolve().parents[1] / "presets"


def test_the_page_offers_every_shipped_preset() -> None:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    runner = SimRunner(load_preset("spiral", PRESETS), preset="spiral", speed=None,
                       playing=False)
    try:
        panels = Panels(server, runner, PRESETS)
        offered = set(panels.preset.options)
        assert set(preset_names(PRESETS)) <= offered
        assert {"bluerov2-heavy-spiral", "rexrov-polyline", "spiral"} <= offered
    finally:
        server.stop()


def test_history_rows_hold_every_thruster_and_the_attitude() -> None:
    cfg = load_preset("bluerov2-heavy-spiral", PRESETS)
    history = RunHistory("mpc-smc", window=50, n_thrusters=8)
    sim = Simulation(cfg)
    records = [sim.step() for _ in range(20)]
    for rec in records:
        history.add(rec, cfg, 0)
    view = history.view()
    assert view.thrust.shape == (20, 8) and view.attitude.shape == (20, 2)
    np.testing.assert_array_equal(view.thrust, [r.thrust for r in records])
    np.testing.assert_array_equal(view.attitude, [r.eta6[3:5] for r in records])
    np.testing.assert_array_equal(view.tau_delivered, [r.tau_delivered for r in records])
    peak = np.max([r.roll_pitch for r in records], axis=0)
    np.testing.assert_array_equal(view.peak_attitude, peak)
    assert view.peak_thrust == max(float(np.max(np.abs(r.thrust))) for r in records)


def test_switching_to_eight_thrusters_and_back_runs_each(tmp_path: Path) -> None:
    spiral = load_preset("spiral", PRESETS)
    rov = load_preset("bluerov2-heavy-spiral", PRESETS)
    r = SimRunner(spiral, preset="spiral", speed=None, playing=True)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    scene = SceneView(server, spiral)
    r.start()
    try:
        snap = poll("the spiral running", lambda: (s := r.snapshot()).main.t.size > 5 and s)
        scene.update(snap)
        assert scene.vehicle.thrusters is not None
        assert np.asarray(scene.vehicle.thrusters.points).shape == (5, 2, 3)
        r.load_config(rov, preset="bluerov2-heavy-spiral")
        snap = poll("the ROV running", lambda: (s := r.snapshot()).preset ==
                    "bluerov2-heavy-spiral" and s.main.t.size > 5 and s)
        assert snap.main.thrust.shape[1] == 8 and snap.main.thrust_now.shape == (8,)
        assert np.any(snap.main.attitude != 0.0)  # the 6-DOF plant rolls and pitches
        scene.update(snap)
        points = np.asarray(scene.vehicle.thrusters.points)
        assert points.shape == (8, 2, 3)
        np.testing.assert_allclose(points[:, 0], [u.position for u in rov.units], atol=1e-6)
        assert tuple(scene.vehicle.size) == tuple(hull_box(rov.vehicle_data)[1])
        text = status_markdown(snap)
        for name in ("T1", "T8"):
            assert f"| {name} | " in text
        assert "-30.4 .. 30.4" in text and "roll / pitch now (deg)" in text
        r.load_config(spiral, preset="spiral")
        snap = poll("the spiral again", lambda: (s := r.snapshot()).preset == "spiral"
                    and s.main.t.size > 5 and s)
        assert snap.main.thrust.shape[1] == 5
        scene.update(snap)
        assert np.asarray(scene.vehicle.thrusters.points).shape == (5, 2, 3)
        assert "| T5 | " in status_markdown(snap) and "| T6 | " not in status_markdown(snap)
    finally:
        r.stop(PATIENCE)
        server.stop()
