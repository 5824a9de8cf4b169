"""The dashboard runs the vehicles it can show and refuses the others by name, keeping its run:
the page is laid out for the FALCON's five thrusters; an eight-thruster BlueROV2 runs headless."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest
from support import poll

from uuv_dash import config
from uuv_dash.dashboard.files import page_presets, page_refusal
from uuv_dash.dashboard.runner import SimRunner
from uuv_dash.presets import load_preset, preset_names

PRESETS = Path(__file__).resolve().parents[1] / "presets"


def test_the_page_offers_every_five_thruster_preset_and_no_other() -> None:
    offered = set(page_presets(PRESETS))
    for name in preset_names(PRESETS):
        n = len(load_preset(name, PRESETS).units)
        assert (name in offered) == (n == 5), (name, n)
    assert "spiral" in offered and "falcon-6dof-spiral" in offered
    assert "bluerov2-heavy-spiral" not in offered


def test_loading_an_eight_thruster_config_is_refused_and_the_run_goes_on() -> None:
    spiral = load_preset("spiral", PRESETS)
    rov = load_preset("bluerov2-heavy-spiral", PRESETS)
    assert "thrusters.units" in page_refusal(rov) and page_refusal(spiral) == ""
    r = SimRunner(spiral, preset="spiral", speed=None, playing=True)
    r.start()
    try:
        poll("the spiral running", lambda: r.snapshot().main.t.size > 5)
        before = r.snapshot().run_id
        r.load_config(rov, preset="bluerov2-heavy-spiral")
        notices = poll("the refusal", lambda: [n for n in r.drain_notices()
                                              if n.title == "Config not loaded"])
        assert "thrusters.units" in notices[0].body and "8" in notices[0].body
        t0 = r.snapshot().main.t[-1]
        poll("the spiral still running", lambda: r.snapshot().main.t[-1] > t0)
        snap = r.snapshot()
        assert snap.preset == "spiral" and snap.run_id == before
        assert r.latest_config() == spiral
    finally:
        r.stop()


def test_dash_with_an_eight_thruster_preset_exits_2_naming_the_field(
        capsys: pytest.CaptureFixture[str]) -> None:
    from uuv_dash.dashboard.app import run

    args = argparse.Namespace(preset="bluerov2-heavy-spiral", replay=None, presets_dir=None,
                              host="127.0.0.1", port=0, compare=None, speed="1", paused=True)
    assert run(args) == 2
    assert "thrusters.units" in capsys.readouterr().err
    assert config.SCHEMA_VERSION >= 2
