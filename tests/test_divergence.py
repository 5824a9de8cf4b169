"""One divergence rule (``uuv_dash.divergence``): a finite blow-up gets one verdict from the
simulator, the metrics, the batch engine, tune, calibrate, the dashboard's live run and its
preview. Before the rule lived in the core, the dashboard halted a run beyond 1e5 m or 1e3 m/s
while the rest only caught non-finite values: the same run was "ok" in a tuning trial."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
import pytest
from support import poll

from uuv_dash import config
from uuv_dash.dashboard.preview import whole_run
from uuv_dash.dashboard.runner import SimRunner
from uuv_dash.divergence import BLEW_UP, MAX_DISTANCE, MAX_SPEED, NOT_FINITE, divergence
from uuv_dash.metrics import metrics
from uuv_dash.paper.objective import evaluate_all
from uuv_dash.presets import load_preset
from uuv_dash.sim import DivergedError, Simulation
from uuv_dash.studies import batch, tune
from uuv_dash.studies.space import Range
from uuv_dash.studies.trials import CONSTRAINTS, TuneSpec


@pytest.fixture(scope="module")
def blow_up() -> config.RunConfig:
    """A PID gain the coarse inner step cannot integrate, thrust unsaturated: the speed passes
    1e3 m/s in the 4th period (t = 0.4 s) and stays finite to the end of the 0.5 s run."""
    return config.with_values(load_preset("spiral"), {
        "controller": "pid", "pid.kp": [1e4] * 4, "thrusters.saturate": False,
        "sim.inner_dt": 0.1, "sim.duration": 0.5})


def test_the_rule() -> None:
    eta, nu = np.array([1.0, -2.0, 3.0, 100.0]), np.array([0.5, 0.1, 0.0, 2.0])
    assert divergence(eta, nu) == ""
    assert divergence(eta, np.array([0.0, MAX_SPEED, 0.0, 0.0])) == ""  # the limit itself
    assert divergence(eta, np.array([0.0, 0.0, 0.0, -1.001 * MAX_SPEED])) == BLEW_UP
    assert divergence(np.array([0.0, 0.0, -1.001 * MAX_DISTANCE, 0.0]), nu) == BLEW_UP
    assert divergence(np.array([0.0, 0.0, 0.0, 1e9]), nu) == ""  # a heading may wind up
    for bad in (np.nan, np.inf, -np.inf):
        assert divergence(np.array([0.0, bad, 0.0, 0.0]), nu) == NOT_FINITE
        assert divergence(eta, np.array([0.0, 0.0, 0.0, bad])) == NOT_FINITE
    # 6-DOF states: positions first, every velocity checked
    assert divergence(np.zeros(6), np.array([0, 0, 0, 0, 2e3, 0.0])) == BLEW_UP


class _Here:
    """The batch engine's protocol, every run in this process (no worker start-up)."""

    workers = 1

    def imap(self, jobs: Iterable[batch.Job]) -> Iterator[tuple[int, dict[str, Any]]]:
        for i, job in enumerate(jobs):
            yield i, batch.evaluate(job.config_json, job.controller)

    def close(self) -> None:
        pass

    def __enter__(self) -> _Here:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def test_a_finite_blow_up_has_one_verdict_everywhere(blow_up: config.RunConfig) -> None:
    # the simulator: stopped at the first period beyond the limits, whose state is finite
    sim = Simulation(blow_up)
    records = sim.run()
    last = records[-1]
    assert len(records) == 4 and last.t == pytest.approx(0.4)
    assert np.all(np.isfinite(last.eta)) and np.all(np.isfinite(last.nu))
    assert np.max(np.abs(last.nu)) > MAX_SPEED
    assert sim.diverged and sim.divergence == BLEW_UP and last.status == "diverged"
    assert [r.status for r in records[:-1]] == ["ok"] * 3
    with pytest.raises(DivergedError, match="blew up"):
        sim.step()
    # the metrics and the batch engine (sweep's rows)
    assert metrics(records, blow_up)["diverged"] is True
    js = config.dumps(blow_up)
    result = batch.evaluate(js)
    assert result["status"] == "diverged" and result["metrics"]["diverged"] is True
    # tune: a trial of it is infeasible through the no-divergence constraint
    spec = TuneSpec(presets=(("blow-up", js),), params=(Range("pid.kp[0]", 9e3, 1.1e4),),
                    seed=0)
    [trial] = tune.run_study(spec, _Here(), 1)
    assert trial.params == {"pid.kp[0]": 1e4}  # the preset's own values come first
    assert trial.statuses == {"blow-up": "diverged"} and not trial.feasible
    assert dict(zip(CONSTRAINTS, trial.constraints, strict=False))["diverged"] == 1.0
    # calibrate: a diverged run has no table (and fails the claim that every run completes)
    assert evaluate_all([(js, "pid")], None) == [None]
    assert evaluate_all([(js, "pid")], _Here()) == [None]
    # the dashboard's preview of the config: stops where the live run would
    view, m = whole_run(blow_up)
    assert view.halted == f"{BLEW_UP} at t = 0.40 s" and m["diverged"] is True
    # the dashboard's live run: halts with the same words
    runner = SimRunner(blow_up, speed=None)
    runner.start()
    try:
        snap = poll("the halt", lambda: (s := runner.snapshot()).halted and s)
        assert snap.halted == f"{BLEW_UP} at t = 0.40 s" and not snap.playing
        assert snap.t == pytest.approx(0.4)
    finally:
        runner.stop()
