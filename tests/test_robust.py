"""The robustness check: Wilson interval, scenarios (common random numbers, derived fields),
the verdict, worst cases that re-run to their metrics, sensitivity, and bad input."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from uuv_dash import config as cfgmod
from uuv_dash.cli import main
from uuv_dash.studies import robust
from uuv_dash.studies.batch import LocalEngine, evaluate
from uuv_dash.studies.command import BadInputError
from uuv_dash.studies.scenarios import draw, parse_sample
from uuv_dash.studies.space import parse_range

SHORT = ["--set", "sim.duration=8"]


def wilson_by_roots(k: int, n: int, z: float) -> tuple[float, float]:
    """The Wilson interval as the two roots in p of (k/n - p)^2 = z^2 p (1 - p) / n."""
    ph = k / n
    # (1 + z^2/n) p^2 - (2 ph + z^2/n) p + ph^2 = 0
    roots = np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph])
    lo, hi = sorted(float(r.real) for r in roots)
    return lo, hi


@pytest.mark.parametrize(("k", "n"), [(0, 10), (10, 10), (3, 10), (187, 200), (1, 1), (50, 100)])
def test_wilson_interval_equals_the_roots_of_its_quadratic(k: int, n: int) -> None:
    lo, hi = robust.wilson(k, n)
    elo, ehi = wilson_by_roots(k, n, robust.Z95)
    assert lo == pytest.approx(max(elo, 0.0), abs=1e-12)
    assert hi == pytest.approx(min(ehi, 1.0), abs=1e-12)
    assert lo <= k / n <= hi


def test_wilson_known_values() -> None:
    # 0 of n: the upper end is z^2 / (n + z^2); n of n: the lower end is n / (n + z^2)
    z = robust.Z95
    assert robust.wilson(0, 10) == (0.0, pytest.approx(z * z / (10 + z * z), abs=1e-15))
    assert robust.wilson(200, 200) == (pytest.approx(200 / (200 + z * z), abs=1e-15), 1.0)
    with pytest.raises(ValueError):
        robust.wilson(3, 0)


def test_same_seed_same_scenarios_other_seed_others(spiral_cfg: cfgmod.RunConfig) -> None:
    sample = parse_sample("disturbance.mass_mismatch=-0.2:0.2") + parse_sample(
        "current.speed=0:0.3")
    a = draw(spiral_cfg, sample, 8, seed=3)
    b = draw(spiral_cfg, sample, 8, seed=3)
    c = draw(spiral_cfg, sample, 8, seed=4)
    assert [s.config_json for s in a] == [s.config_json for s in b]
    assert [s.config_json for s in a] != [s.config_json for s in c]
    seeds = [cfgmod.loads(s.config_json).sim.seed for s in a]
    assert len(set(seeds)) == len(seeds)  # a noise realisation of its own per scenario
    # Latin hypercube: one draw in each eighth of the mass range
    mm = sorted(s.values["disturbance.mass_mismatch"] for s in a)
    assert [int((v + 0.2) / 0.05) for v in mm] == list(range(8))


def test_current_of_fixed_speed_points_every_way(spiral_cfg: cfgmod.RunConfig) -> None:
    scenarios = draw(spiral_cfg, [], 16, seed=0, current=0.3)
    currents = np.array([cfgmod.loads(s.config_json).disturbance.current for s in scenarios])
    assert np.allclose(np.hypot(currents[:, 0], currents[:, 1]), 0.3, atol=1e-12)
    assert np.all(currents[:, 2] == 0.0)
    heading = np.mod(np.arctan2(currents[:, 1], currents[:, 0]), 2 * math.pi)
    assert np.histogram(heading, bins=4, range=(0, 2 * math.pi))[0].tolist() == [4, 4, 4, 4]


def test_a_sampled_fault_is_a_scripted_event(spiral_cfg: cfgmod.RunConfig) -> None:
    sample = parse_sample("fault.at=5:10") + parse_sample("fault.efficiency=0:0.5")
    for s in draw(spiral_cfg, sample, 5, seed=1):
        (event,) = cfgmod.loads(s.config_json).faults.events
        assert 1 <= event.thruster <= 5
        assert event.at == s.values["fault.at"] and 5 <= event.at <= 10
        assert event.efficiency == s.values["fault.efficiency"]
    with pytest.raises(BadInputError, match=r"fault\.thruster"):
        draw(spiral_cfg, parse_sample("fault.thruster=6:9"), 3)


def test_verdict_names_every_broken_criterion() -> None:
    c = robust.Criteria(rms_after_5s_m=0.1)
    good = {"status": "ok", "error": None, "metrics": {
        "solver_failures": 0, "cmd_limit_violations": 0, "peak_thrust_norm": [0.5, -0.9],
        "rms_position_error_after_5s_m": 0.05}}
    assert robust.verdict(good, c) == []
    bad = {"status": "diverged", "error": None, "metrics": {
        "solver_failures": 2, "cmd_limit_violations": 1, "peak_thrust_norm": [0.5, -1.2],
        "rms_position_error_after_5s_m": 0.3}}
    causes = [robust.cause(r) for r in robust.verdict(bad, c)]
    assert causes == ["diverged", "solver failures", "command-limit violations", "|thrust|",
                      "RMS error after 5 s"]
    err = {"status": "error", "error": "ConfigError: x", "metrics": None}
    assert robust.verdict(err, c) == ["error: ConfigError: x"]


def test_check_writes_rate_interval_and_worst_cases_that_rerun(tmp_path: Path) -> None:
    out = tmp_path / "r"
    code = main(["robust", "spiral", *SHORT, "--sample", "disturbance.mass_mismatch=-0.5:0.5",
                 "--current", "0.4", "--samples", "6", "--workers", "1", "--worst", "2",
                 "--criteria", "peak_thrust_norm=0.9", "--out", str(out)])
    assert code == 0
    info = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "runs.csv").open()))
    assert info["runs"] == len(rows) == 6
    k = sum(r["success"] == "True" for r in rows)
    assert info["successes"] == k
    assert info["wilson_95"] == list(robust.wilson(k, 6))
    assert info["criteria"]["peak_thrust_norm"] == 0.9
    failed = [int(r["run"]) for r in rows if r["success"] == "False"]
    assert len(info["worst"]) == min(2, len(failed)) and set(info["worst"]) <= set(failed)
    assert failed, "a 0.4 m/s current with a 0.9 thrust limit fails some runs"
    by_run = {int(r["run"]): r for r in rows}
    for rank, i in enumerate(info["worst"], start=1):
        again = evaluate((out / f"worst-{rank}.json").read_text())
        rms = again["metrics"]["rms_position_error_after_5s_m"]
        assert repr(rms) == by_run[i]["rms_position_error_after_5s_m"]
        assert robust.verdict(again, robust.Criteria(peak_thrust_norm=0.9)) != []
    page = (out / "report.html").read_text()
    assert "Wilson interval" in page and "current.direction" in page


def test_sensitivity_rows_equal_runs_of_the_moved_configs(spiral_cfg: cfgmod.RunConfig) -> None:
    base = cfgmod.with_values(spiral_cfg, {"sim.duration": 8.0})
    with LocalEngine(1) as engine:
        table = robust.sensitivity(base, ["smc.k[0]", "mpc.np"], 0.2, engine)
    assert [r["field"] for r in table] == ["smc.k[0]", "mpc.np"]
    k0 = base.smc.k[0]
    assert (table[0]["down"], table[0]["up"]) == (pytest.approx(0.8 * k0), pytest.approx(1.2 * k0))
    assert (table[1]["down"], table[1]["up"]) == (8, 12)
    up = evaluate(cfgmod.dumps(cfgmod.with_values(base, {"mpc.np": 12})))["metrics"]
    rms = "rms_position_error_after_5s_m"
    assert table[1][f"{rms}.up"] == up[rms]
    e = table[1][f"{rms}.elasticity"]
    assert e == pytest.approx((table[1][f"{rms}.up"] - table[1][f"{rms}.down"])
                              / (2 * 0.2 * table[1][f"{rms}.base"]))


@pytest.mark.parametrize(("args", "named"), [
    (["--sample", "disturbance.nope=0:1"], "disturbance.nope"),
    (["--sample", "disturbance.mass_mismatch=0.2:-0.2"], "disturbance.mass_mismatch"),
    (["--sample", "current.speed=0.3:0.3"], "current.speed"),
    (["--sample", "disturbance.mass_mismatch=0:0.2", "--samples", "0"], "--samples"),
    (["--current", "0.3", "--criteria", "speed=1"], "--criteria"),
    (["--current", "0.3", "--criteria", "rms_after_5s_m=nan"], "rms_after_5s_m"),
    (["--current", "9"], "--current"),
    ([], "nothing to perturb"),
    (["--current", "0.3", "--sensitivity", "--params", "mpc.solver"], "mpc.solver"),
])
def test_bad_input_exits_2_naming_it(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     args: list[str], named: str) -> None:
    code = main(["robust", "spiral", "--out", str(tmp_path / "x"), *args])
    assert code == 2
    assert named in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_no_option_abbreviation_reads_sample_as_sampler(capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["tune", "spiral", "--samp", "random", "--trials", "1"])
    assert exc.value.code == 2
    assert "--samp" in capsys.readouterr().err


def test_parse_range_is_the_one_used_for_config_fields() -> None:
    assert parse_sample("smc.k=1:2") == parse_range("smc.k=1:2")
