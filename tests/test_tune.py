"""``python -m uuv_dash tune``: a real 12-trial study whose Pareto trials are feasible and re-run
to the same metrics; continuing a study; seeded determinism; a driver killed mid-study; bad
input; ``run_study`` in a background thread with a stop event."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any

import optuna
import pytest
from support import foreground_sigint, poll, run_cli

from uuv_dash import config
from uuv_dash.studies import batch, command, space, trials, tune

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}
SHORT = ["--set", "sim.duration=7"]
"""For properties that do not need the full 30 s (determinism, restarts)."""


def cli(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "uuv_dash", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout, check=False)


def trials_of(out: Path, name: str = "tune") -> list[Any]:
    study = optuna.load_study(study_name=name, storage=f"sqlite:///{out / 'study.db'}")
    return study.get_trials(deepcopy=False)


def completed(out: Path, log: Path) -> int:
    """Complete trials in the study under ``out``; 0 until the driver's log shows a finished
    trial (opening the database while the driver creates it would race its schema setup)."""
    if "tune tune: " not in log.read_text():
        return 0
    return sum(t.state == optuna.trial.TrialState.COMPLETE for t in trials_of(out))


def short_spec(spiral_cfg: config.RunConfig, seed: int) -> trials.TuneSpec:
    """An in-memory study of the spiral's SMC gains on 6 s runs."""
    return trials.TuneSpec(
        presets=(("spiral", config.dumps(config.with_values(spiral_cfg,
                                                            {"sim.duration": 6.0}))),),
        params=tuple(space.search_ranges(["smc.k"])), seed=seed)


@pytest.fixture(scope="module")
def study12(tmp_path_factory: pytest.TempPathFactory
            ) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """A real study: 12 trials on the paper's spiral at full length, two workers."""
    out = tmp_path_factory.mktemp("tune12")
    proc = cli("tune", "spiral", "--trials", "12", "--workers", "2", "--seed", "1",
               "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_twelve_trials_pareto_feasible_and_rerunnable(
        study12: tuple[Path, subprocess.CompletedProcess[str]], tmp_path: Path) -> None:
    out, proc = study12
    finished = trials_of(out)
    assert len(finished) == 12
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in finished)
    assert finished[0].params == {f"{f}[{i}]": v for f, vals in (
        ("mpc.q", (1.0,) * 4), ("mpc.r", (20.0, 20.0, 10.0, 5.0)), ("smc.lam", (1.0,) * 4),
        ("smc.k", (90.0, 110.0, 130.0, 9.0))) for i, v in enumerate(vals)}  # today's first
    doc = json.loads((out / "pareto.json").read_text())
    assert doc["objectives"] == list(trials.DEFAULT_OBJECTIVES) and doc["pareto"]
    assert len(doc["params"]) == 16  # four vectors of four, per element
    for entry in doc["pareto"]:
        path = out / entry["configs"]["spiral"]
        rerun = tmp_path / f"{entry['trial']}.json"
        proc_run = cli("run", str(path), "--json", str(rerun))
        assert proc_run.returncode == 0, proc_run.stderr
        m = json.loads(rerun.read_text())["metrics"]
        # the constraints, on the re-run itself
        assert m["cmd_limit_violations"] == 0 and m["diverged"] is False
        assert m["solver_failures"] == 0
        assert max(abs(v) for v in m["peak_thrust_norm"]) <= 1.0
        # identical metrics (the solver's wall-clock times aside)
        m.pop("solve_time_ms")
        assert m == entry["metrics"]["spiral"]
        assert entry["values"] == [m["rms_position_error_after_5s_m"],
                                   max(abs(v) for v in m["peak_thrust_norm"])]
        assert f"trial {entry['trial']:>4}:" in proc.stdout
    # the front: no listed trial dominates another
    values = [e["values"] for e in doc["pareto"]]
    for a in values:
        assert not any(b != a and all(x <= y for x, y in zip(b, a, strict=True))
                       for b in values)
    csv_lines = (out / "pareto.csv").read_text().splitlines()
    assert len(csv_lines) == 1 + len(doc["pareto"])
    assert (out / "report.html").read_text().startswith("<!doctype html>")
    assert "defaults" in proc.stdout


def test_rerunning_the_command_continues_the_study(
        study12: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    out, _ = study12
    before = [(t.number, t.params, t.values) for t in trials_of(out)]
    proc = cli("tune", "spiral", "--trials", "2", "--workers", "2", "--seed", "1",
               "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    after = trials_of(out)
    assert len(after) == len(before) + 2
    assert [(t.number, t.params, t.values) for t in after[: len(before)]] == before
    assert {tuple(t.params.values()) for t in after[len(before):]}.isdisjoint(
        tuple(p.values()) for _, p, _ in before)  # new draws, not a replay
    assert "14 complete trials" in proc.stdout


def test_a_study_tuning_something_else_is_refused(
        study12: tuple[Path, subprocess.CompletedProcess[str]]) -> None:
    out, _ = study12
    code, _, err = run_cli(["tune", "spiral", "--params", "mpc.q", "--trials", "1",
                            "--out", str(out)])
    assert code == 2 and "--study tune" in err


def test_seeded_study_with_one_worker_is_reproducible(tmp_path: Path) -> None:
    def trials(out: Path) -> list[tuple[Any, ...]]:
        proc = cli("tune", "spiral", "--trials", "5", "--workers", "1", "--seed", "7",
                   *SHORT, "--out", str(out))
        assert proc.returncode == 0, proc.stderr
        return [(t.number, t.params, t.values, t.system_attrs) for t in trials_of(out)]

    first, second = trials(tmp_path / "a"), trials(tmp_path / "b")
    assert len(first) == 5 and first == second
    assert len({tuple(p.values()) for _, p, _, _ in first}) == 5


def test_a_driver_killed_mid_study_continues_from_its_storage(tmp_path: Path) -> None:
    out, log = tmp_path / "k", tmp_path / "err.txt"
    n = 2000  # far more than can finish before the kill, however slow the test process
    args = [sys.executable, "-m", "uuv_dash", "tune", "spiral", "--trials", str(n),
            "--workers", "1", *SHORT, "--out", str(out)]
    with log.open("w") as err:
        proc = subprocess.Popen(args, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)
        try:
            poll("three finished trials", lambda: completed(out, log) >= 3, timeout=300,
                 every=0.2)
        finally:
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, as in a crash
            proc.wait(timeout=30)
    before = trials_of(out)
    done = [(t.number, t.params, t.values) for t in before
            if t.state == optuna.trial.TrialState.COMPLETE]
    assert 3 <= len(done) < n
    proc2 = cli("tune", "spiral", "--trials", "2", "--workers", "1", *SHORT, "--out", str(out))
    assert proc2.returncode == 0, proc2.stderr
    after = trials_of(out)
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in after)  # none left running
    assert len(after) >= len(done) + 2
    kept = {t.number: (t.number, t.params, t.values) for t in after}
    assert [kept[n] for n, _, _ in done] == done


def test_a_trial_killed_between_two_suggestions_resumes_with_all_its_fields(
        spiral_cfg: config.RunConfig, tmp_path: Path) -> None:
    """SIGKILL can land after the first of a trial's suggestions is stored and before the
    rest are: the resumed trial keeps the stored value and samples the missing ones."""
    spec = short_spec(spiral_cfg, seed=5)
    study = tune.open_study(spec)
    start, partial = study.ask(), study.ask()  # the enqueued start values, then a sampled one
    first = spec.params[0]
    kept = partial.suggest_float(first.field, first.lo, first.hi, log=first.log)
    with batch.LocalEngine(1) as engine:
        done = tune.run_study(spec, engine, 0, study=study)
    names = [r.field for r in spec.params]
    assert [r.number for r in done] == [start.number, partial.number]
    assert all(sorted(r.params) == sorted(names) for r in done)
    assert done[1].params[first.field] == kept
    assert done[0].params == {n: config.get_path(config.loads(spec.presets[0][1]), n)
                              for n in names}
    for r in done:  # the config run is the trial's values, field by field
        cfg = config.loads(r.configs["spiral"])
        assert [config.get_path(cfg, n) for n in names] == [r.params[n] for n in names]
    tune.write_outputs(tmp_path, spec, done, trials.pareto_front(done), None)
    assert (tmp_path / "pareto.csv").read_text().splitlines()[0].split(",")[-len(names):] == names
    # a complete trial without all the fields (what the old resume could store) is left out
    old = study.ask()
    old.suggest_float(first.field, first.lo, first.hi, log=first.log)
    study.tell(old, list(done[0].values))
    assert [r.number for r in tune.study_results(spec, study)] == [start.number, partial.number]


def test_ctrl_c_inside_ask_leaves_no_trial_running(spiral_cfg: config.RunConfig) -> None:
    """The interrupt can land after ``study.ask()`` has stored a trial and before it returns
    (the sampler runs in between): that trial is failed too, not left for a resume."""
    spec = short_spec(spiral_cfg, seed=2)
    study = tune.open_study(spec)
    calls = {"n": 0}
    before_trial = study.sampler.before_trial

    def interrupted(st: Any, trial: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 2:  # the second trial is in storage, RUNNING, when the signal lands
            raise KeyboardInterrupt
        before_trial(st, trial)

    study.sampler.before_trial = interrupted  # type: ignore[method-assign]
    with batch.LocalEngine(1) as engine, pytest.raises(KeyboardInterrupt):
        tune.run_study(spec, engine, 5, study=study)
    states = [t.state for t in study.get_trials(deepcopy=False)]
    assert states == [optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.FAIL]


def test_ctrl_c_inside_the_first_ask_fails_the_queued_trial_it_started(
        spiral_cfg: config.RunConfig) -> None:
    """A new study queues the preset's values as trial 0 (WAITING) before ``run_study`` counts
    the trials; the first ``ask()`` starts that one. Interrupted there, it is failed too."""
    spec = short_spec(spiral_cfg, seed=3)
    study = tune.open_study(spec)
    assert [t.state for t in study.get_trials()] == [optuna.trial.TrialState.WAITING]

    def interrupted(st: Any, trial: Any) -> None:
        raise KeyboardInterrupt

    study.sampler.before_trial = interrupted  # type: ignore[method-assign]
    with batch.LocalEngine(1) as engine, pytest.raises(KeyboardInterrupt):
        tune.run_study(spec, engine, 5, study=study)
    assert [t.state for t in study.get_trials()] == [optuna.trial.TrialState.FAIL]


@pytest.mark.parametrize("stored", [True, False])
def test_a_trial_this_session_cannot_tell_is_failed_through_a_new_connection(
        spiral_cfg: config.RunConfig, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        stored: bool) -> None:
    """An interrupt inside a storage write can leave the study's session unusable: the clean-up
    then tells the trial through a new connection to the same storage; with no storage to
    reconnect to, it names the trial on stderr."""
    storage = f"sqlite:///{tmp_path / 'study.db'}" if stored else None
    spec = replace(short_spec(spiral_cfg, seed=4), storage=storage)
    study = tune.open_study(spec)
    tell, before_trial, calls = study.tell, study.sampler.before_trial, {"n": 0}

    def broken(*args: Any, **kwargs: Any) -> Any:
        if kwargs.get("state") == optuna.trial.TrialState.FAIL:
            raise optuna.exceptions.StorageInternalError("the session is gone")
        return tell(*args, **kwargs)

    def interrupted(st: Any, trial: Any) -> None:
        calls["n"] += 1
        if calls["n"] == 2:  # trial 1 is RUNNING when the signal lands
            raise KeyboardInterrupt
        before_trial(st, trial)

    study.tell = broken  # type: ignore[method-assign]
    study.sampler.before_trial = interrupted  # type: ignore[method-assign]
    with batch.LocalEngine(1) as engine, pytest.raises(KeyboardInterrupt):
        tune.run_study(spec, engine, 5, study=study)
    err = capsys.readouterr().err
    if stored:
        again = optuna.load_study(study_name=spec.study_name, storage=storage)
        assert [t.state for t in again.get_trials()] == [optuna.trial.TrialState.COMPLETE,
                                                        optuna.trial.TrialState.FAIL]
        assert "warning" not in err
    else:
        assert [t.state for t in study.get_trials()] == [optuna.trial.TrialState.COMPLETE,
                                                        optuna.trial.TrialState.RUNNING]
        assert "could not mark trial(s) 1 as failed" in err and "runs them again" in err


@pytest.mark.parametrize(("args", "names"), [
    (["--params", "mpc.zz"], "mpc.zz"),
    (["--params", "smc.command_hold"], "smc.command_hold"),
    (["--params", "mpc.q", "--range", "mpc.q=5:1"], "mpc.q"),
    (["--params", "mpc.q", "--range", "mpc.r=1:5"], "mpc.r"),
    (["--params", "smc.lam", "--range", "smc.lam=0.001:1"], "smc.lam[0]"),
    (["--objectives", "speed_of_light"], "speed_of_light"),
    (["--trials", "0"], "--trials"),
    (["--thrust-limit", "-1"], "--thrust-limit"),
    (["--set", "mpc.np=500"], "mpc.np"),
    (["--params", "sim.seed"], "sim.seed"),  # no finite, narrow default range
])
def test_bad_input_exits_2_naming_the_field_and_writes_nothing(
        tmp_path: Path, args: list[str], names: str) -> None:
    out = tmp_path / "never"
    code, stdout, err = run_cli(["tune", "spiral", *args, "--out", str(out)])
    assert code == 2, (stdout, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and names in lines[0], err
    assert not out.exists()


def test_search_ranges_from_the_schema() -> None:
    ranges = {r.field: r for r in space.search_ranges(["mpc.r", "mpc.np", "smc.lam"])}
    assert (ranges["mpc.r[0]"].lo, ranges["mpc.r[0]"].hi, ranges["mpc.r[0]"].log) == (
        2.0, 200.0, True)  # a decade each side of the default 20, log scale
    assert ranges["smc.lam[3]"].lo == 0.1 and ranges["smc.lam[3]"].log
    assert (ranges["mpc.np"].lo, ranges["mpc.np"].hi, ranges["mpc.np"].integer) == (1, 100, True)
    narrowed = space.search_ranges(["mpc.r"], [*space.parse_range("mpc.r[1]=5:50", "--range")])
    assert [(r.lo, r.hi) for r in narrowed][:2] == [(2.0, 200.0), (5.0, 50.0)]
    assert narrowed[1].log  # a log field stays log when narrowed
    # a field without a default range (bounds 0..1e6) is tunable once --range gives it
    with pytest.raises(command.BadInputError, match=r"plant.attitude_kp\[1\]"):
        space.search_ranges(["plant.attitude_kp"],
                            space.parse_range("plant.attitude_kp[0]=1:40:log", "--range"))
    given = space.search_ranges(["smc.k", "plant.attitude_kp"], [
        *space.parse_range("plant.attitude_kp=1:40:log", "--range"),
        *space.parse_range("smc.k[3]=0.2:20:log", "--range")])
    assert [(r.field, r.lo, r.hi, r.log) for r in given[3:]] == [
        ("smc.k[3]", 0.2, 20.0, True), ("plant.attitude_kp[0]", 1.0, 40.0, True),
        ("plant.attitude_kp[1]", 1.0, 40.0, True)]
    assert (given[0].lo, given[0].hi) == pytest.approx((9.0, 900.0))  # the default's decade


def test_objective_metrics_are_the_runs_numeric_metrics(spiral_cfg: config.RunConfig) -> None:
    m = batch.evaluate(config.dumps(config.with_values(spiral_cfg, {"sim.duration": 6.0})))
    numeric = {k for k, v in m["metrics"].items()
               if not isinstance(v, bool | str) and v is not None}
    assert set(trials.OBJECTIVE_METRICS) == numeric - {"duration_s"}
    assert trials.objective("peak_thrust_norm", {"peak_thrust_norm": [0.2, -0.9, 0.5]}) == 0.9
    assert trials.objective("rms_position_error_m", {"rms_position_error_m": None}) == trials.FAILED
    cons = trials.constraint_values(m["metrics"], 1.0)
    assert cons[:3] == [0.0, 0.0, 0.0] and cons[3] < 0  # the spiral's start is within limits


def test_run_study_in_a_thread_reports_trials_and_stops(spiral_cfg: config.RunConfig) -> None:
    spec = short_spec(spiral_cfg, seed=3)
    stop = threading.Event()
    seen: list[trials.TrialResult] = []

    def on_trial(result: trials.TrialResult) -> None:
        seen.append(result)
        if len(seen) == 2:
            stop.set()

    box: dict[str, Any] = {}
    with batch.LocalEngine(1) as engine:
        thread = threading.Thread(target=lambda: box.update(
            out=tune.run_study(spec, engine, 50, on_trial=on_trial, stop=stop)))
        thread.start()
        thread.join(timeout=300)
        assert not thread.is_alive()
    assert [r.number for r in box["out"]] == [0, 1] and box["out"] == seen
    for r in seen:
        again = batch.evaluate(r.configs["spiral"])
        assert again["metrics"] == r.metrics["spiral"]
        assert r.values[0] == again["metrics"]["rms_position_error_after_5s_m"]
        assert r.feasible == all(c <= 0 for c in r.constraints)
        assert config.loads(r.configs["spiral"]).smc.k[2] == r.params["smc.k[2]"]


def test_ctrl_c_writes_the_front_of_the_finished_trials(tmp_path: Path) -> None:
    out, log = tmp_path / "c", tmp_path / "err.txt"
    n = 2000  # far more trials than can finish before the signal, on any machine
    with log.open("w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "uuv_dash", "tune", "spiral", "--trials",
                                 str(n), "--workers", "1", *SHORT, "--out", str(out)], cwd=ROOT,
                                env=ENV, stdout=subprocess.PIPE, stderr=err, text=True,
                                preexec_fn=foreground_sigint)
        try:
            poll("two finished trials", lambda: completed(out, log) >= 2, timeout=300,
                 every=0.2)
            proc.send_signal(signal.SIGINT)
            stdout, _ = proc.communicate(timeout=600)  # a hang guard
        finally:
            proc.kill()
    assert proc.returncode == 130, log.read_text()
    assert "Traceback" not in log.read_text() and "(interrupted)" in stdout
    doc = json.loads((out / "pareto.json").read_text())
    trials = trials_of(out)
    complete = [t for t in trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert 2 <= doc["trials_complete"] == len(complete) < n
    assert all(t.state != optuna.trial.TrialState.RUNNING for t in trials), (  # none open
        [(t.number, t.state.name) for t in trials], log.read_text())
    assert doc["pareto"] and all((out / f).exists() for e in doc["pareto"]
                                 for f in e["configs"].values())
