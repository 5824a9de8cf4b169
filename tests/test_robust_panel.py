"""Robustness in the dashboard without a browser: the check of the live config (rate, interval,
a loadable worst case) and robust tuning from the Tune folder."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from support import poll

from uuv_dash import config
from uuv_dash.dashboard.robust_check import FINISHED, RobustCheck
from uuv_dash.dashboard.tuning import Trial, TuneRequest, optuna_tuner
from uuv_dash.studies import robust
from uuv_dash.studies.batch import evaluate
from uuv_dash.studies.trials import objective

PRESETS = Path(__file__).resolve().parents[1] / "presets"
PERTURB = "disturbance.mass_mismatch=-0.3:0.3 current=0.45"


@pytest.fixture
def short() -> config.RunConfig:
    return config.with_values(config.load(str(PRESETS / "spiral.json")), {"sim.duration": 8.0})


def test_the_check_counts_successes_with_their_interval_and_keeps_the_worst(
        short: config.RunConfig) -> None:
    check = RobustCheck()
    assert check.start(short, PERTURB, 6, 1) == ""
    assert "running" in check.start(short, PERTURB, 6, 1)  # one at a time
    st = poll("the check to finish", lambda: (s := check.state()).state == FINISHED and s)
    assert st.done == st.total == 6
    assert st.interval == robust.wilson(st.successes, 6)
    assert st.successes < 6, "a 0.45 m/s current saturates some runs"
    # the worst case is a config that fails again the same way
    again = evaluate(config.dumps(st.worst))
    assert robust.verdict(again, robust.Criteria()) == list(st.worst_reasons)
    assert f"{st.successes}/6" in st.markdown() and "worst case" in st.markdown()


@pytest.mark.parametrize(("perturbation", "named"), [
    ("disturbance.mass_mismatch=0.3:-0.3", "disturbance.mass_mismatch"),
    ("disturbance.nope=0:1", "disturbance.nope"),
    ("current=fast", "current"),
    ("", "nothing to perturb"),
])
def test_a_bad_perturbation_is_refused_naming_it(short: config.RunConfig, perturbation: str,
                                                  named: str) -> None:
    check = RobustCheck()
    reason = check.start(short, perturbation, 4, 1)
    assert named in reason
    assert check.state().state == "idle"


def test_a_robust_request_is_checked_when_made(short: config.RunConfig) -> None:
    with pytest.raises(ValueError, match="aggregate"):
        TuneRequest(short, ("SMC gains",), 2, 1, ("RMS error after 5 s",), 2, "median",
                    PERTURB)
    with pytest.raises(ValueError, match=r"disturbance\.nope"):
        TuneRequest(short, ("SMC gains",), 2, 1, ("RMS error after 5 s",), 2, "worst",
                    "disturbance.nope=0:1")


def test_robust_tuning_scores_trials_over_their_scenarios(short: config.RunConfig) -> None:
    request = TuneRequest(short, ("SMC gains",), 3, 1, ("RMS error after 5 s", "peak thrust"),
                          2, "worst", PERTURB)
    got: list[Trial] = []
    optuna_tuner(request, got.append, threading.Event())
    assert len(got) == 3
    for trial in got:  # the worst of nominal and scenarios: never better than the nominal run
        nominal = evaluate(config.dumps(trial.cfg))["metrics"]
        assert trial.values[0] >= objective("rms_position_error_after_5s_m", nominal)
        assert trial.values[1] >= objective("peak_thrust_norm", nominal)
    assert any(t.values[1] > objective("peak_thrust_norm", evaluate(config.dumps(t.cfg))
                                       ["metrics"]) for t in got)


@pytest.fixture
def dash() -> Iterator[Any]:
    from uuv_dash.dashboard.server import Dashboard

    cfg = config.load(str(PRESETS / "spiral.json"))
    d = Dashboard(cfg, preset="spiral", presets_dir=PRESETS, port=0, playing=False)
    d.runner.start()
    yield d
    d.stop()


def test_the_tune_folder_checks_the_live_config_and_loads_its_worst_case(dash: Any) -> None:
    ui = dash.tune
    dash.runner.propose({"sim.duration": 8.0})
    poll("the short config", lambda: dash.runner.latest_config().sim.duration == 8.0)
    ui.perturbation.value = PERTURB
    ui.samples.value = 4
    ui._on_check(None)

    def shown() -> bool:
        ui.tick(dash.runner.snapshot(), 0.0)
        return ui.check.state().state == FINISHED and "/4** succeeded" in ui.check_line.content

    poll("the check's line", shown)
    worst = ui.check.state().worst
    assert worst is not None and "worst case" in ui.check_line.content
    ui._on_load_worst(None)
    poll("the worst case running", lambda: dash.runner.latest_config() == worst)


def test_the_tune_folder_names_the_parameters_that_matter(short: config.RunConfig) -> None:
    import numpy as np

    from uuv_dash.dashboard.tuning import importance_markdown

    request = TuneRequest(short, ("SMC gains",), 40, 1, ("RMS error after 5 s", "peak thrust"))
    rng = np.random.default_rng(0)
    trials = []
    for i in range(40):  # the error follows k[0] only, the thrust lam[3] only
        k0, lam3 = float(rng.uniform(20, 500)), float(rng.uniform(0.2, 5.0))
        cfg = config.with_values(short, {"smc.k[0]": k0, "smc.lam[3]": lam3,
                                         "smc.gamma[1]": float(rng.uniform(5, 100))})
        trials.append(Trial(i, cfg, (abs(k0 - 100.0), abs(lam3 - 1.0)), True))
    text = importance_markdown(request, trials)
    rms_line, thrust_line = text.split("  \n")[1:]
    assert rms_line.startswith("RMS error after 5 s: smc.k[0] ")
    assert thrust_line.startswith("peak thrust: smc.lam[3] ")
    assert importance_markdown(request, trials[:3]) == ""
