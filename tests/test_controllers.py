"""The controller registry: a controller registered by a test alone runs through the simulator,
the CLI (a subprocess, through the plugin variable), reproduce's machinery and the dashboard's
runner, with no edit to any of them."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from support import poll

from uuv_dash import config, controllers
from uuv_dash.controllers import CONTROLLERS, PLUGINS_ENV, OuterResult, make_controller
from uuv_dash.dashboard.runner import SimRunner
from uuv_dash.metrics import metrics
from uuv_dash.paper.reproduce import run_all
from uuv_dash.sim import Simulation

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "plugins"


@pytest.fixture
def hold() -> Iterator[str]:
    """The test controller registered for one test, then removed again."""
    sys.path.insert(0, str(PLUGINS))
    try:
        import hold_velocity
    finally:
        sys.path.remove(str(PLUGINS))
    controllers.register(hold_velocity.NAME, hold_velocity.HoldReference)
    yield hold_velocity.NAME
    controllers.unregister(hold_velocity.NAME)
    assert hold_velocity.NAME not in config.CONTROLLER_NAMES


def short(cfg: config.RunConfig, controller: str, duration: float = 3.0) -> config.RunConfig:
    return config.with_values(cfg, {"controller": controller, "sim.duration": duration})


def test_builtins_are_registered_and_selectable() -> None:
    assert tuple(config.CONTROLLER_NAMES) == ("mpc-smc", "backstepping", "pid")
    assert config.path_meta("controller")["choices"] == ("mpc-smc", "backstepping", "pid")
    assert CONTROLLERS["pid"].make(config.RunConfig()) is None
    assert not CONTROLLERS["pid"].has_velocity_command
    assert type(make_controller("backstepping", config.RunConfig())).__name__ == "Backstepping"
    with pytest.raises(config.ConfigError, match="controller: must be one of mpc-smc"):
        config.with_values(config.RunConfig(), {"controller": "hold-reference"})
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        make_controller("nope", config.RunConfig())


def test_registered_controller_runs_through_the_simulator(hold: str,
                                                          spiral_cfg: config.RunConfig) -> None:
    cfg = short(spiral_cfg, hold)  # valid now: the config's choices are the registry's
    assert config.loads(config.dumps(cfg)).controller == hold
    assert hold in config.path_meta("controller")["choices"]
    sim = Simulation(cfg)
    records = sim.run()
    assert len(records) == 30 and sim.outer.steps == 30
    # It commands nu_d(t) of each period's start, which the record's nu_d of the period before
    # is: the command of period k is the reference velocity at t_{k-1}.
    for prev, rec in itertools.pairwise(records):
        np.testing.assert_allclose(rec.nu_cmd, prev.nu_d, rtol=0, atol=1e-12)
    # The SMC tracks it: by the end the velocity follows the command closely.
    assert np.max(np.abs(records[-1].nu - records[-1].nu_cmd)) < 0.05
    m = metrics(records, cfg)
    assert m["controller"] == hold and m["cmd_limit_violations"] is not None
    # Hot change: configure is called, the state is kept.
    sim.set_config(config.with_values(cfg, {"mpc.q[0]": 2.0}))
    assert sim.outer.configured == 1 and sim.t == pytest.approx(3.0)


def test_registered_controller_runs_through_reproduce(hold: str) -> None:
    runs = run_all(duration=2.0, controllers=(hold, "backstepping"), scenarios=("spiral",))
    assert [(r.scenario, r.controller) for r in runs] == [("spiral", hold),
                                                          ("spiral", "backstepping")]
    assert runs[0].cfg.controller == hold and runs[0].metrics["duration_s"] == pytest.approx(2.0)
    assert runs[0].metrics["peak_thrust_norm"] != runs[1].metrics["peak_thrust_norm"]
    with pytest.raises(ValueError, match="unknown controller 'lqr'"):
        run_all(duration=1.0, controllers=("lqr",))


def test_registered_controller_runs_in_the_dashboard_runner(hold: str) -> None:
    cfg = short(config.RunConfig(), "mpc-smc", 10.0)
    runner = SimRunner(cfg, playing=False, comparison=hold)
    runner.start()
    try:
        runner.propose({"controller": hold})  # a restart: the main run is the test's now
        runner.step(4)
        poll("four steps", lambda: runner.snapshot().main.steps >= 4)
        snap = runner.snapshot()
        assert snap.cfg.controller == hold and snap.main.steps == 4
        assert snap.ghost is not None and snap.ghost.steps == 4
        assert snap.t == pytest.approx(0.4)
    finally:
        runner.stop()


def plugin_env() -> dict[str, str]:
    env = dict(os.environ)
    env[PLUGINS_ENV] = "hold_velocity"
    env["PYTHONPATH"] = os.pathsep.join([str(PLUGINS), str(ROOT), env.get("PYTHONPATH", "")])
    return env


def test_cli_sees_a_plugin_controller(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    proc = subprocess.run(
        [sys.executable, "-m", "uuv_dash", "run", "spiral", "--controller", "hold-reference",
         "--set", "sim.duration=2", "--json", str(out)],
        cwd=tmp_path, env=plugin_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["config"]["controller"] == "hold-reference"
    assert doc["metrics"]["controller"] == "hold-reference"
    assert doc["metrics"]["duration_s"] == pytest.approx(2.0)
    # Without the plugin, the name is refused like any unknown choice (exit 2, no traceback).
    env = plugin_env()
    del env[PLUGINS_ENV]
    proc = subprocess.run(
        [sys.executable, "-m", "uuv_dash", "run", "spiral", "--controller", "hold-reference"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "invalid choice: 'hold-reference'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_missing_plugin_module_is_named(tmp_path: Path) -> None:
    env = {**plugin_env(), PLUGINS_ENV: "no_such_plugin_module"}
    proc = subprocess.run([sys.executable, "-m", "uuv_dash", "run", "spiral", "--set",
                           "sim.duration=1"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("error: UUV_DASH_PLUGINS: cannot import plugin module "
                                  "'no_such_plugin_module'")


def test_results_of_every_builtin_are_one_type(spiral_cfg: config.RunConfig) -> None:
    for name in ("mpc-smc", "backstepping"):
        sim = Simulation(short(spiral_cfg, name))
        result = sim.outer.step(0.0, sim.eta, sim.nu_cmd, sim.reference)
        assert type(result) is OuterResult
