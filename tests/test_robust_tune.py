"""Robust tuning: every trial scored on the presets and on K scenarios drawn once per study
(common random numbers), aggregated per objective; constraints in every scenario."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from uuv_dash import config as cfgmod
from uuv_dash.cli import build_parser, main
from uuv_dash.studies import space, trials
from uuv_dash.studies.batch import LocalEngine
from uuv_dash.studies.command import BadInputError
from uuv_dash.studies.scenarios import parse_sample, preset_scenarios
from uuv_dash.studies.tune import open_study, run_study, spec_from_args


def args_of(*argv: str) -> argparse.Namespace:
    return build_parser().parse_args(["tune", *argv])


def robust_spec(spiral_cfg: cfgmod.RunConfig, k: int = 2, how: str = "worst",
                sample: str = "disturbance.mass_mismatch=-0.3:0.3") -> trials.TuneSpec:
    base = cfgmod.dumps(cfgmod.with_values(spiral_cfg, {"sim.duration": 8.0}))
    presets = (("spiral", base),)
    params = tuple(space.search_ranges(["smc.k"]))
    scen = preset_scenarios(presets, parse_sample(sample), k, seed=7, current=0.2)
    return trials.TuneSpec(presets=presets, params=params, seed=1, scenarios=scen,
                           aggregate=how)


def test_aggregates_against_their_definitions() -> None:
    v = [4.0, 1.0, 3.0, 2.0]
    assert trials.aggregate(v, "worst") == 4.0
    assert trials.aggregate(v, "mean") == 2.5
    assert trials.aggregate(v, "cvar:0.5") == 3.5  # the mean of the worst two
    assert trials.aggregate(v, "cvar:1") == 2.5
    assert trials.aggregate(v, "cvar:0.01") == 4.0  # at least one run
    assert trials.aggregate(v, "cvar:0.75") == 3.0
    for bad in ("median", "cvar", "cvar:0", "cvar:1.5", "cvar:x"):
        with pytest.raises(ValueError, match="--aggregate"):
            trials.parse_aggregate(bad)


def test_every_trial_meets_the_same_scenarios_and_a_resume_draws_them_again(
        tmp_path: Path) -> None:
    argv = ["spiral", "--set", "sim.duration=8", "--params", "smc.k", "--scenarios", "3",
            "--sample", "disturbance.damping_mismatch=-0.3:0.3", "--current", "0.2",
            "--out", str(tmp_path), "--trials", "2"]
    spec = spec_from_args(args_of(*argv))
    again = spec_from_args(args_of(*argv))
    assert spec.scenarios == again.scenarios and len(spec.scenarios) == 3
    assert [n for n, _ in spec.scenarios] == ["spiral~0", "spiral~1", "spiral~2"]
    with LocalEngine(1) as engine:
        done = run_study(spec, engine, 2, study=open_study(spec))
    assert len(done) == 2
    for name, js in spec.scenarios:
        drawn = cfgmod.loads(js)
        for r in done:
            ran = cfgmod.loads(r.configs[name])
            # the perturbation and the noise seed of the scenario, the gains of the trial
            assert ran.disturbance == drawn.disturbance and ran.sim.seed == drawn.sim.seed
            assert list(ran.smc.k) == [r.params[f"smc.k[{i}]"] for i in range(4)]
    # a resumed study must meet the same scenarios: other ones are refused
    other = spec_from_args(args_of(*argv[:-4], "--seed", "5", "--out", str(tmp_path)))
    assert other.scenarios != spec.scenarios
    with pytest.raises(BadInputError, match="tunes other"):
        open_study(other)


def test_worst_of_a_scenario_equal_to_the_nominal_run_is_the_nominal_score(
        spiral_cfg: cfgmod.RunConfig) -> None:
    # The spiral has no noise: a scenario that only draws another noise seed runs the same.
    spec = robust_spec(spiral_cfg, k=1, sample="sim.seed=0:1000")
    spec = trials.TuneSpec(presets=spec.presets, params=spec.params, seed=1,
                           scenarios=preset_scenarios(spec.presets, parse_sample(
                               "sim.seed=0:1000"), 1, seed=3))
    with LocalEngine(1) as engine:
        done = run_study(spec, engine, 3)
    for r in done:
        assert r.values == r.nominal
        assert r.metrics["spiral~0"] == r.metrics["spiral"]


def test_aggregated_objectives_and_constraints_cover_every_scenario(
        spiral_cfg: cfgmod.RunConfig) -> None:
    spec = robust_spec(spiral_cfg, k=3, how="mean")
    with LocalEngine(1) as engine:
        done = run_study(spec, engine, 3)
    runs = [n for n, _ in spec.runs]
    assert runs == ["spiral", "spiral~0", "spiral~1", "spiral~2"]
    for r in done:
        for i, o in enumerate(spec.objectives):
            each = [trials.objective(o, r.metrics[n]) for n in runs]
            assert r.nominal[i] == each[0]
            assert r.values[i] == pytest.approx(sum(each) / 4, rel=1e-15)
        worst = [max(col) for col in zip(*(trials.constraint_values(r.metrics[n],
                                                                    spec.thrust_limit)
                                           for n in runs), strict=True)]
        assert list(r.constraints) == worst
        assert r.feasible == all(c <= 0 for c in worst)


def test_study_outputs_carry_nominal_and_aggregated(tmp_path: Path) -> None:
    code = main(["tune", "spiral", "--set", "sim.duration=8", "--params", "smc.k[0]",
                 "--scenarios", "2", "--sample", "disturbance.mass_mismatch=-0.2:0.2",
                 "--aggregate", "cvar:0.5", "--trials", "4", "--workers", "1",
                 "--thrust-limit", "none", "--out", str(tmp_path)])
    assert code == 0
    doc = json.loads((tmp_path / "pareto.json").read_text())
    assert doc["aggregate"] == "cvar:0.5" and doc["scenarios"] == ["spiral~0", "spiral~1"]
    assert doc["pareto"] and all(len(p["nominal"]) == 2 for p in doc["pareto"])
    header = (tmp_path / "pareto.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["trial", *trials.DEFAULT_OBJECTIVES,
                          *(f"nominal.{o}" for o in trials.DEFAULT_OBJECTIVES)]
    assert not list(tmp_path.glob("*~*.json"))  # only the presets' configs are written
    page = (tmp_path / "report.html").read_text()
    assert "Nominal against cvar:0.5" in page and "Which parameters matter" in page
    assert set(doc["importance"]) == set(trials.DEFAULT_OBJECTIVES)
    assert all(set(v) == {"smc.k[0]"} for v in doc["importance"].values())


@pytest.mark.parametrize(("extra", "named"), [
    (["--scenarios", "0", "--sample", "disturbance.mass_mismatch=0:0.2"], "--scenarios"),
    (["--scenarios", "2"], "--scenarios"),
    (["--scenarios", "2", "--sample", "smc.k=1:2"], "smc.k"),
    (["--scenarios", "2", "--current", "0.3", "--aggregate", "median"], "--aggregate"),
    (["--scenarios", "2", "--sample", "disturbance.mass_mismatch=0.2:0"],
     "disturbance.mass_mismatch"),
])
def test_bad_robust_options_exit_2_naming_them(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str],
                                              extra: list[str], named: str) -> None:
    code = main(["tune", "spiral", "--params", "smc.k", "--out", str(tmp_path / "o"), *extra])
    assert code == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_importance_finds_the_parameter_each_objective_depends_on() -> None:
    import optuna

    from uuv_dash.studies.space import Range
    from uuv_dash.studies.tune_outputs import importances

    spec = trials.TuneSpec(presets=(("p", "{}"),), params=(Range("a", 0, 1), Range("b", 0, 1)),
                           objectives=("o1", "o2"))
    study = optuna.create_study(directions=["minimize", "minimize"],
                                sampler=optuna.samplers.RandomSampler(seed=0))
    study.optimize(lambda t: (t.suggest_float("a", 0, 1) ** 2 + 0.01 * t.suggest_float("b", 0, 1),
                              abs(t.params["b"] - 0.3)), n_trials=40)
    imp = importances(spec, study)
    assert imp["o1"]["a"] > 0.8 and imp["o2"]["b"] > 0.8
    assert all(sum(v.values()) == pytest.approx(1.0) for v in imp.values())
    few = optuna.create_study(directions=["minimize", "minimize"])
    few.optimize(lambda t: (t.suggest_float("a", 0, 1), t.suggest_float("b", 0, 1)), n_trials=3)
    assert importances(spec, few) == {}
