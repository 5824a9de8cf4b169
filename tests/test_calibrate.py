"""Calibration of the paper's unknowns: the mapping onto configs, the objective, recovery of
known values, the stored calibrated presets, and ``reproduce --calibrated`` end to end."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from uuv_dash import config as cfgmod
from uuv_dash.cli import main as cli_main
from uuv_dash.paper import calibrate as cal
from uuv_dash.paper import objective, unknowns
from uuv_dash.paper.reproduce import PAPER_TABLES, SCENARIOS

ROOT = Path(__file__).resolve().parent.parent
CALIBRATED = sorted((ROOT / "presets" / "calibrated").rglob("*.json"))
SOME = {"X_udot": -20.0, "N_r": 7.5, "alpha_deg": 33.0, "ly": 0.15, "bs_k": 5.0,
        "bs_lam": 0.4, "bs_k_ratio": 0.3, "bs_kz_ratio": 0.2, "bs_gamma_ratio": 0.1,
        "bs_hold": "step", "mpc_hold": "step"}


@pytest.fixture(scope="module")
def bases() -> dict[str, cfgmod.RunConfig]:
    return {s: cfgmod.load(str(ROOT / "presets" / f"{s}.json")) for s in SCENARIOS}


def test_the_assumed_values_are_todays_presets(bases: dict[str, cfgmod.RunConfig]) -> None:
    for s, base in bases.items():
        for c in cfgmod.CONTROLLER_NAMES:
            assert unknowns.apply(base, {}, c) == cfgmod.for_controller(base, c), (s, c)
            assumed = unknowns.assumed_values()
            assert unknowns.apply(base, assumed, c) == cfgmod.for_controller(base, c)


def test_unknowns_reach_the_config(bases: dict[str, cfgmod.RunConfig]) -> None:
    base = bases["spiral"]
    bs, mpc = unknowns.apply(base, SOME, "backstepping"), unknowns.apply(base, SOME, "mpc-smc")
    assert bs.vehicle.added_mass[0] == -20.0 and bs.vehicle.linear_damping[3] == 7.5
    assert bs.thrusters.alpha_deg == 33.0 and bs.thrusters.ly == 0.15
    assert bs.backstepping.k == (5.0, 5.0, 5.0)
    # backstepping's own inner loop: K = ratio * M per DOF (M = 60 + 20 in surge), heave apart
    assert bs.smc.lam == (0.4,) * 4 and bs.smc.command_hold == "step"
    assert bs.smc.k[0] == pytest.approx(0.3 * 80.0) and bs.smc.k[2] == pytest.approx(0.2 * 130)
    assert bs.smc.gamma[0] == pytest.approx(0.1 * bs.smc.k[0])
    # the MPC-SMC keeps Lambda = 1, K = M, Gamma = M / 4 of the fitted vehicle
    assert mpc.smc.lam == (1.0,) * 4 and mpc.smc.k[0] == 80.0 and mpc.smc.gamma[0] == 20.0
    assert mpc.smc.command_hold == "step"


def test_calibrated_config_holds_each_controllers_values(
        bases: dict[str, cfgmod.RunConfig]) -> None:
    for s, base in bases.items():
        stored = unknowns.calibrated(base, SOME)
        assert stored.controller_overrides
        assert cfgmod.loads(cfgmod.dumps(stored)) == stored
        for c in cfgmod.CONTROLLER_NAMES:
            assert cfgmod.for_controller(stored, c) == unknowns.apply(base, SOME, c), (s, c)
        back = unknowns.values_of(stored)
        for name, value in (unknowns.assumed_values() | SOME).items():
            assert back[name] == (value if isinstance(value, str) else pytest.approx(value)), name


def test_residuals_are_in_goal_units_and_sign_aware() -> None:
    paper = PAPER_TABLES
    assert objective.distance(objective.residuals(paper, paper, SCENARIOS)) == 0.0
    ours = {s: {m: list(v) for m, v in d.items()} for s, d in paper.items()}
    ours["spiral"]["mpc-smc"][0] = -0.809 + 0.1          # 0.1 off: r = 1, the goal's edge
    ours["spiral"]["backstepping"][1] = 0.599 * 1.5      # a factor 1.5: r = 1
    ours["spiral"]["backstepping"][2] = -2.367 / 1.5     # a factor 1.5 below: r = -1
    ours["spiral"]["mpc-smc"][1] = 0.267                 # right size, wrong sign
    res = {(r.method, r.thruster): r for r in objective.residuals(ours, paper, ("spiral",))}
    assert res["mpc-smc", 1].r == pytest.approx(1.0) and res["mpc-smc", 1].within_goal
    assert res["backstepping", 2].r == pytest.approx(1.0)
    assert res["backstepping", 3].r == pytest.approx(-1.0)
    wrong = res["mpc-smc", 2]
    assert not wrong.sign_ok and not wrong.within_goal
    assert wrong.r == pytest.approx(0.534 / 0.1)
    # a wrong sign costs more than the same distance with the right sign
    assert objective.distance([wrong]) == pytest.approx(wrong.r ** 2 + objective.SIGN_PENALTY)
    assert objective.distance(list(res.values())) == pytest.approx(
        (1 + 1 + 1 + wrong.r ** 2 + objective.SIGN_PENALTY) / 10)


def test_recovers_known_unknowns_from_tables_our_model_made() -> None:
    # "Paper" tables from our own model at chosen values; the fit starts from the assumed
    # values (bs_k = 12, alpha = 45 deg) and must come back to them within the tolerance
    # docs/paper.md states: 0.5 in bs_k (4 % of its range), 1 deg in alpha (5 %).
    truth = {"bs_k": 7.0, "alpha_deg": 38.0}
    made = objective.Problem(("spiral",), check_claims=False)
    [target] = objective.evaluate_values(made, [truth], None)
    problem = objective.Problem(("spiral",), targets=target.tables, check_claims=False)
    result = cal.fit(problem, list(truth), trials=60, seed=0, workers=0, batch=1)
    assert result.start.values == {"bs_k": 12.0, "alpha_deg": 45.0}
    assert result.start.objective > 0.3  # backstepping 1.7 times the targets, alpha 7 deg off
    assert abs(result.best.values["bs_k"] - 7.0) <= 0.5
    assert abs(result.best.values["alpha_deg"] - 38.0) <= 1.0
    assert result.best.objective < 0.01


def test_profile_tells_a_determined_unknown_from_an_inert_one() -> None:
    problem = objective.Problem(("spiral",), check_claims=False)
    bs_k, x_u = cal.profiles(problem, unknowns.assumed_values(), ["bs_k", "X_u"], n=5, workers=0)
    assert bs_k.verdict == "determined" and bs_k.spread > 10.0
    # the surge damping barely moves Table 2: the first 5 s are dominated by inertia and gains
    assert x_u.width > bs_k.width and x_u.spread < bs_k.spread / 10


@pytest.mark.parametrize("path", CALIBRATED, ids=lambda p: str(p.relative_to(ROOT)))
def test_calibrated_presets_record_their_fit(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    cfg = cfgmod.loads(text)
    assert cfgmod.dumps(cfg) == text  # canonical, like every preset
    meta = cfg.meta.calibration
    assert meta.fit in ("spiral", "spiral+polyline") and meta.objective == objective.OBJECTIVE
    assert meta.trials > 0 and meta.date.startswith("20") and meta.value > 0.0
    assert set(meta.unknowns) <= set(unknowns.BY_NAME)
    assert cfg.thrusters.f_max == 127.5  # a normalisation, never fitted
    values = unknowns.values_of(cfg)
    for name in meta.unknowns:
        u = unknowns.BY_NAME[name]
        if u.choices:
            assert values[name] in u.choices
        else:
            assert u.lo - 1e-9 <= values[name] <= u.hi + 1e-9, name
    assert path.stem in SCENARIOS


def test_calibrated_presets_exist_for_both_fits() -> None:
    names = {str(p.relative_to(ROOT / "presets" / "calibrated")) for p in CALIBRATED}
    assert {"spiral.json", "polyline.json", "spiral-fit/spiral.json",
            "spiral-fit/polyline.json"} <= names


def test_calibrate_cli_rejects_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["calibrate", "--unknowns", "X_udot,nonsense"]) == 2
    assert "nonsense" in capsys.readouterr().err
    assert cli_main(["calibrate", "--trials", "0"]) == 2
    assert cli_main(["calibrate", "--list"]) == 0
    out = capsys.readouterr().out
    assert all(u.name in out for u in unknowns.UNKNOWNS) and "127.5" not in out


def test_calibrate_takes_the_engine_options_of_sweep_and_tune(
        capsys: pytest.CaptureFixture[str]) -> None:
    from uuv_dash.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    options = {name: {o for a in sub.choices[name]._actions for o in a.option_strings}
               for name in ("sweep", "tune", "calibrate")}
    engine = {"--engine", "--workers", "--scheduler"}
    assert all(engine <= opts for opts in options.values())
    assert cli_main(["calibrate", "--workers", "-1"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert cli_main(["calibrate", "--engine", "dask", "--workers", "0"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert cli_main(["calibrate", "--refine", "1"]) == 2
    assert "--refine" in capsys.readouterr().err


def test_calibrate_writes_into_the_working_directory(tmp_path: Path) -> None:
    """One trial of the spiral fit on a one-process pool: the presets land in ./calibrated/
    spiral-fit of the folder it runs in, never inside the package."""
    shipped = {p: p.stat().st_mtime_ns for p in CALIBRATED}
    proc = subprocess.run([sys.executable, "-m", "uuv_dash", "calibrate", "--fit", "spiral",
                           "--unknowns", "bs_k", "--trials", "1", "--rounds", "0",
                           "--workers", "1"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=1800)  # a hang guard
    assert proc.returncode == 0, proc.stdout + proc.stderr
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.json"))
    assert written == [Path("calibrated/spiral-fit/polyline.json"),
                       Path("calibrated/spiral-fit/spiral.json")]
    cfg = cfgmod.load(str(tmp_path / "calibrated/spiral-fit/spiral.json"))
    assert cfg.meta.calibration.fit == "spiral" and cfg.meta.calibration.trials == 1
    assert {p: p.stat().st_mtime_ns for p in CALIBRATED} == shipped


def test_reproduce_calibrated_end_to_end(tmp_path: Path) -> None:
    out = tmp_path / "rep"
    proc = subprocess.run([sys.executable, "-m", "uuv_dash", "reproduce", "--calibrated",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=3600)  # a hang guard; the run takes about a minute
    assert proc.returncode == 0, proc.stdout + proc.stderr
    text = proc.stdout
    for c in ("backstepping", "mpc-smc"):
        for label in ("paper", "assumed", "calibrated", "calibrated - paper"):
            assert f"{c} ({label})" in text
    assert "Claims of the paper (calibrated presets):" in text and "FAIL" not in text
    doc = json.loads((out / "metrics.json").read_text())
    assert all(c["passed"] for c in doc["claims"] + doc["calibrated"]["claims"])
    # the calibrated backstepping runs used their own inner loop from the preset's overrides
    stored = cfgmod.load(str(ROOT / "presets" / "calibrated" / "spiral.json"))
    ran = doc["calibrated"]["configs"]["spiral/backstepping"]
    assert ran["smc"] == cfgmod.to_dict(cfgmod.for_controller(stored, "backstepping").smc)
    # the printed calibrated row is the run's metric, and its difference to the paper's
    fitted = doc["calibrated"]["metrics"]["spiral/mpc-smc"]["peak_thrust_norm_first_5s"]
    diff = [f - p for f, p in zip(fitted, PAPER_TABLES["spiral"]["mpc-smc"], strict=True)]
    assert "".join(f"{v:>+9.3f}" for v in diff) in text
    html = (out / "report.html").read_text()
    assert 'id="fig-spiral-calibrated-thrust"' in html and 'id="fig-spiral-thrust"' in html
    assert "[calibrated]" in html
    assert (out / "polyline-backstepping-calibrated.csv").exists()


def test_reproduce_calibrated_names_a_missing_folder(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "uuv_dash", "reproduce", "--quick",
                           "--calibrated", str(tmp_path / "none"), "--out",
                           str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 2
    assert "none" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_a_short_fit_to_the_paper_improves_and_keeps_the_claims() -> None:
    result = cal.fit(objective.Problem(("spiral",)), list(unknowns.BY_NAME), trials=150, seed=0)
    assert result.best.feasible and result.best.objective < result.start.objective
    assert math.isfinite(result.best.objective)
