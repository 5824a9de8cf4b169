"""Numeric faults, forced: a plant state gone non-finite and every way the QP solver can fail.

Each fault is injected on purpose, in the closed loop, and the test checks what a user sees:

* plant blow-up: ``Simulation`` -> status ``"diverged"``, ``DivergedError`` on the next step,
  ``reset`` recovers; CLI -> exit code 3 and one message; dashboard runner -> paused with an
  error notice, Play refused, Reset recovers;
* solver failure (each PIQP status, an exception, a NaN or wrongly shaped solution, a real
  infeasible or iteration-limited PIQP): counted in ``failures``, visible as the record status
  (``fallback-hold`` / ``fallback-shift``) and in the dashboard's status panel, and handled by
  the fallback: the run goes on and no command leaves the limits.
"""

from __future__ import annotations

import contextlib
import io
import json
import types
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import piqp
import pytest
from support import PlantFault, poll, run_cli

from uuv_dash import cli
from uuv_dash import config as conf
from uuv_dash import mpc as mpc_module
from uuv_dash.dashboard.runner import SimRunner
from uuv_dash.dashboard.status import status_markdown
from uuv_dash.metrics import limit_violations, metrics, stack
from uuv_dash.mpc import KinematicMpc
from uuv_dash.sim import DivergedError, Simulation

ROOT = Path(__file__).resolve().parents[1]
SPIRAL = conf.load(str(ROOT / "presets" / "spiral.json"))
SHORT = conf.with_values(SPIRAL, {"sim.duration": 2.0})
# Legal, but an explicit RK4 step cannot survive it: damping/mass x inner_dt is ~30 (> 2.8).
STIFF = conf.with_values(SHORT, {"vehicle.mass": 1.0, "vehicle.added_mass": [0.0] * 4,
                                 "vehicle.linear_damping": [1e5] * 4,
                                 "sim.inner_dt": 0.05})


def finite(rec: Any, controller: str = "mpc-smc") -> bool:
    """Every signal of a record is finite (the force-level PID has no command: NaN)."""
    names = ["eta", "nu", "tau", "thrust"] + (["nu_cmd", "dnu_cmd"] if controller != "pid" else [])
    return all(np.isfinite(getattr(rec, n)).all() for n in names)


# ---------------------------------------------------------------------------------------------
# Solvers that fail on purpose
# ---------------------------------------------------------------------------------------------


class ForcedSolver:
    """A real ``piqp.DenseSolver`` whose ``solve`` fails on chosen calls (0-based).

    ``mode`` is a PIQP status to report, ``"raise"`` (solve raises), ``"nan"`` (a solved status
    with a NaN solution) or ``"shape"`` (a solved status with a solution of the wrong length).
    """

    calls = 0  # solve() calls across every instance of one test (the MPC may rebuild)

    def __init__(self, fail_on: Callable[[int], bool], mode: Any) -> None:
        self._real = piqp.DenseSolver()
        self._fail_on, self._mode = fail_on, mode
        self.settings = self._real.settings
        self.result: Any = None

    def setup(self, **kw: Any) -> None:
        self._real.setup(**kw)

    def update(self, **kw: Any) -> None:
        self._real.update(**kw)

    def solve(self) -> Any:
        k = type(self).calls
        type(self).calls += 1
        status = self._real.solve()
        self.result = self._real.result
        if not self._fail_on(k):
            return status
        if self._mode == "raise":
            raise RuntimeError("injected solver crash")
        if self._mode in ("nan", "shape"):
            n = len(np.asarray(self._real.result.x))
            x = np.full(n, np.nan) if self._mode == "nan" else np.zeros(n + 4)
            self.result = types.SimpleNamespace(x=x, info=self._real.result.info)
            return piqp.PIQP_SOLVED
        return self._mode


class TamperedSolver:
    """A real ``piqp.DenseSolver`` handed a QP made infeasible (``"primal"``: h_l > h_u) or
    unbounded (``"dual"``: no cost curvature, a downhill cost, no bounds)."""

    def __init__(self, how: str) -> None:
        self._real = piqp.DenseSolver()
        self.settings = self._real.settings
        self.how = how

    @property
    def result(self) -> Any:
        return self._real.result

    def _tamper(self, kw: dict[str, Any]) -> dict[str, Any]:
        n = len(kw["c"])
        if self.how == "primal":
            return {**kw, "h_l": kw["h_u"] + 1.0}
        return {**kw, "P": np.zeros((n, n)), "c": -np.ones(n), "x_l": np.full(n, -np.inf),
                "x_u": np.full(n, np.inf), "h_l": np.full(n, -np.inf), "h_u": np.full(n, np.inf)}

    def setup(self, **kw: Any) -> None:
        self._real.setup(**self._tamper(kw))

    def update(self, **kw: Any) -> None:
        kw = self._tamper({**kw, "c": kw["c"]})
        self._real.update(**{k: v for k, v in kw.items() if k in ("P", "c", "h_l", "h_u",
                                                                  "x_l", "x_u")})

    def solve(self) -> Any:
        return self._real.solve()


@pytest.fixture
def forced(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[..., None]]:
    """``forced(fail_on, mode)`` makes every KinematicMpc built afterwards (by a Simulation, by
    the runner) use a ForcedSolver; the hook is the MPC's own ``solver_factory``."""
    ForcedSolver.calls = 0

    def install(fail_on: Callable[[int], bool], mode: Any, **options: Any) -> None:
        class Forced(KinematicMpc):
            def __init__(self, mpc: Any, limits: Any, **kw: Any) -> None:
                super().__init__(mpc, limits, solver_factory=lambda: ForcedSolver(fail_on, mode),
                                 solver_options=options or None)

        monkeypatch.setattr(mpc_module, "KinematicMpc", Forced)

    yield install


class Spy:
    """Wraps ``sim.outer.step`` to keep every MpcResult."""

    def __init__(self, sim: Simulation) -> None:
        self.results: list[Any] = []
        self._step = sim.outer.step  # type: ignore[union-attr]
        sim.outer.step = self  # type: ignore[union-attr, method-assign]

    def __call__(self, *args: Any) -> Any:
        res = self._step(*args)
        self.results.append(res)
        return res


FAIL_STATUSES = [piqp.PIQP_PRIMAL_INFEASIBLE, piqp.PIQP_DUAL_INFEASIBLE,
                 piqp.PIQP_MAX_ITER_REACHED, piqp.PIQP_NUMERICS, piqp.PIQP_UNSOLVED,
                 piqp.PIQP_INVALID_SETTINGS]
MODES = [*FAIL_STATUSES, "raise", "nan", "shape"]
FAILING = set(range(5, 10)) | {14}  # a burst of five failures, then one alone


@pytest.mark.parametrize("mode", MODES, ids=lambda m: getattr(m, "name", m))
def test_each_solver_failure_is_counted_shown_and_survived(forced: Callable[..., None],
                                                           mode: Any) -> None:
    forced(lambda k: k in FAILING, mode)
    sim = Simulation(SHORT)
    spy = Spy(sim)
    records = sim.run()
    assert len(records) == 20 and not sim.diverged and all(finite(r) for r in records)
    statuses = [r.status for r in records]
    for k, status in enumerate(statuses):
        assert status == ("fallback-shift" if k in FAILING else "solved"), (k, status)
    assert sim.failures == len(FAILING)
    m = metrics(records, SHORT)
    assert m["solver_failures"] == len(FAILING)
    assert m["cmd_limit_violations"] == 0
    # The fallback applies the previous plan shifted by one sample (here inside the bounds, so
    # unchanged by the projection): the first failure of the burst plays the plan's 2nd row.
    planned = spy.results[4].plan_dnu
    np.testing.assert_allclose(records[5].dnu_cmd, planned[1], atol=1e-8)
    np.testing.assert_allclose(records[6].dnu_cmd, planned[2], atol=1e-8)
    assert spy.results[5].solver_status != "PIQP_SOLVED"


@pytest.mark.parametrize("mode", MODES, ids=lambda m: getattr(m, "name", m))
def test_failure_without_a_plan_holds_the_command(forced: Callable[..., None], mode: Any) -> None:
    forced(lambda k: k < 3, mode)
    sim = Simulation(SHORT)
    records = sim.run()
    assert [r.status for r in records[:4]] == ["fallback-hold", "fallback-shift",
                                                "fallback-shift", "solved"]
    for r in records[:3]:  # hold: no change, the vehicle starts at rest
        np.testing.assert_array_equal(r.dnu_cmd, np.zeros(4))
    assert sim.failures == 3
    assert metrics(records, SHORT)["cmd_limit_violations"] == 0


def test_solver_that_crashes_is_rebuilt(forced: Callable[..., None],
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    built: list[int] = []
    original = ForcedSolver.__init__

    def counting(self: ForcedSolver, *a: Any) -> None:
        built.append(1)
        original(self, *a)

    monkeypatch.setattr(ForcedSolver, "__init__", counting)
    forced(lambda k: k in (3, 7), "raise")
    sim = Simulation(SHORT)
    records = sim.run()
    assert len(built) == 3  # the first build and one after each crash
    assert sum(r.status.startswith("fallback") for r in records) == 2
    assert records[-1].status == "solved"


def test_real_piqp_with_max_iter_1_falls_back_every_step(forced: Callable[..., None]) -> None:
    forced(lambda k: False, None, max_iter=1)
    sim = Simulation(SHORT)
    spy = Spy(sim)
    records = sim.run()
    assert {res.solver_status for res in spy.results} == {"PIQP_MAX_ITER_REACHED"}
    assert records[0].status == "fallback-hold"
    assert {r.status for r in records[1:]} == {"fallback-shift"}
    assert sim.failures == len(records) == 20
    assert all(finite(r) for r in records)
    assert metrics(records, SHORT)["cmd_limit_violations"] == 0


@pytest.mark.parametrize(("how", "expected"), [("primal", "PIQP_PRIMAL_INFEASIBLE"),
                                               ("dual", "PIQP_DUAL_INFEASIBLE")])
def test_real_piqp_infeasible_qp_falls_back(how: str, expected: str,
                                            capfd: pytest.CaptureFixture[str]) -> None:
    sim = Simulation(SHORT)
    sim.outer = KinematicMpc(SHORT.mpc, SHORT.limits, solver_factory=lambda: TamperedSolver(how))
    spy = Spy(sim)
    records = sim.run(1.0)
    capfd.readouterr()  # PIQP prints a note about the infinite rows of the unbounded QP
    assert {res.solver_status for res in spy.results} == {expected}
    assert sim.failures == len(records) == 10
    assert all(r.status.startswith("fallback") for r in records)
    assert metrics(records, SHORT)["cmd_limit_violations"] == 0


def test_non_finite_measurement_reaches_the_mpc_as_a_fallback() -> None:
    ctl = KinematicMpc(SHORT.mpc, SHORT.limits)
    sim = Simulation(SHORT)
    good = ctl.step(0.0, np.zeros(4), np.zeros(4), sim.reference)
    assert good.status == "solved"
    bad = ctl.step(0.1, np.array([np.nan, 0.0, 0.0, 0.0]), good.nu_cmd, sim.reference)
    assert bad.status == "fallback-shift" and bad.solver_status == "non-finite-data"
    assert np.isfinite(bad.nu_cmd).all() and ctl.failures == 1


def test_failures_keep_commands_inside_tightened_limits(forced: Callable[..., None]) -> None:
    """Failing while the limits are tightened mid-run: the fallback still ramps back at the
    allowed rate and ends inside the new band."""
    forced(lambda k: k >= 10, piqp.PIQP_NUMERICS)
    sim = Simulation(SHORT)
    records = sim.run(1.0)
    tight = conf.with_values(SHORT, {"limits.nu_max": [0.05] * 4, "limits.nu_min": [-0.05] * 4})
    sim.set_config(tight)
    records += sim.run(2.0)
    assert all(r.status == "fallback-shift" for r in records[10:])
    dnu = stack(records, "dnu_cmd")
    lim = tight.limits
    assert (dnu >= np.array(lim.dnu_min) - 1e-9).all()
    assert (dnu <= np.array(lim.dnu_max) + 1e-9).all()
    assert not limit_violations(stack(records, "nu_cmd")[-3:], dnu[-3:], lim).any()


# ---------------------------------------------------------------------------------------------
# Plant blow-up
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("controller", ["mpc-smc", "backstepping", "pid"])
def test_injected_nan_stops_the_run_and_reset_recovers(controller: str,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    sim = Simulation(SHORT, controller)
    fault = PlantFault(monkeypatch, first=10, dof=0)  # a NaN surge velocity in period 11
    records = sim.run()
    assert len(records) == 11 and sim.diverged
    assert records[-1].status == "diverged"
    assert all(finite(r, controller) for r in records[:-1])
    assert metrics(records, SHORT, controller)["diverged"] is True
    with pytest.raises(DivergedError, match="not finite"):
        sim.step()
    assert sim.run() == []
    fault.repair()
    sim.reset()
    again = sim.run()
    assert len(again) == 20 and not sim.diverged and all(finite(r, controller) for r in again)


def test_legal_but_stiff_plant_diverges_cleanly() -> None:
    sim = Simulation(STIFF)
    records = sim.run()
    assert sim.diverged and records[-1].status == "diverged"
    assert len(records) < 20
    with pytest.raises(DivergedError):
        sim.step()


def test_divergence_is_silent_and_never_raises() -> None:
    """Regression: numpy's overflow warnings used to escape the step on the way to inf (and
    raise under ``-W error`` instead of giving the status "diverged")."""
    sim = Simulation(STIFF)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        records = sim.run()
    assert records[-1].status == "diverged"


def test_cli_exits_3_with_a_message_when_the_plant_diverges(tmp_path: Path) -> None:
    f = tmp_path / "stiff.json"
    f.write_text(conf.dumps(STIFF), encoding="utf-8")
    code, stdout, stderr = run_cli(["run", str(f), "--csv", str(tmp_path / "r.csv"),
                                    "--json", str(tmp_path / "m.json")])
    assert code == cli.EXIT_DIVERGED
    assert "Traceback" not in stderr
    assert stderr.strip().splitlines() == [stderr.strip().splitlines()[-1]]
    assert stderr.startswith("error: the simulation diverged at t = ")
    assert "diverged" in stdout  # the metrics table is still printed
    rows = (tmp_path / "r.csv").read_text(encoding="utf-8").splitlines()
    assert rows[-1].endswith(",diverged")
    assert json.loads((tmp_path / "m.json").read_text(encoding="utf-8"))["metrics"]["diverged"]


# ---------------------------------------------------------------------------------------------
# The dashboard runner
# ---------------------------------------------------------------------------------------------


@pytest.fixture
def runner() -> Iterator[SimRunner]:
    r = SimRunner(conf.with_values(SPIRAL, {"sim.duration": 1e4}), speed=None, playing=False)
    yield r
    if r.alive:
        r.stop(2.0)


def test_runner_pauses_on_blow_up_and_reset_recovers(runner: SimRunner,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    fault = PlantFault(monkeypatch, first=24, dof=0)  # the 25th period ends non-finite
    runner.start()
    runner.play()
    snap = poll("the halt", lambda: (s := runner.snapshot()).halted and s)
    assert runner.alive and not snap.playing
    assert abs(snap.t - 2.5) < 1e-9 and snap.main.status == "diverged"
    notices = runner.drain_notices()
    assert any(n.level == "error" and "Reset" in n.body for n in notices)
    assert "**Paused:" in status_markdown(snap)
    # Play is refused with a reason, Step does nothing, the thread lives on.
    runner.play()
    runner.step()
    poll("the refusal", lambda: any(n.title == "Cannot play" for n in runner.drain_notices()))
    assert runner.snapshot().t == snap.t and runner.alive
    # Reset recovers (the plant is repaired first: the injected fault is not in the config).
    fault.repair()
    runner.reset()
    runner.play()
    poll("time to advance after reset", lambda: runner.snapshot().t > 3.0)
    now = runner.snapshot()
    assert not now.halted and now.main.status == "solved" and runner.alive


def test_runner_survives_an_exception_in_a_step(runner: SimRunner) -> None:
    real_step = runner._sim.step
    calls = {"n": 0}

    def flaky() -> Any:
        calls["n"] += 1
        if calls["n"] == 5:
            raise ValueError("injected fault in the step")
        return real_step()

    runner._sim.step = flaky  # type: ignore[method-assign]
    runner.start()
    with contextlib.redirect_stderr(io.StringIO()):  # the runner logs the traceback
        runner.play()
        snap = poll("the halt", lambda: (s := runner.snapshot()).halted and s)
    assert "injected fault" in snap.halted and runner.alive and not snap.playing
    runner.reset()
    runner.play()
    poll("time to advance", lambda: runner.snapshot().t > 1.0)
    assert not runner.snapshot().halted


def test_runner_loads_a_diverging_config_then_recovers_with_a_preset(runner: SimRunner) -> None:
    runner.start()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        runner.load_config(STIFF, preset="stiff")
        runner.play()
        poll("the halt", lambda: runner.snapshot().halted)
    runner.load_config(SHORT, preset="spiral")
    runner.play()
    poll("time to advance", lambda: runner.snapshot().t > 0.5)
    snap = runner.snapshot()
    assert not snap.halted and snap.preset == "spiral" and runner.alive


def test_runner_shows_solver_failures(forced: Callable[..., None]) -> None:
    forced(lambda k: k % 4 == 3, piqp.PIQP_NUMERICS)
    r = SimRunner(conf.with_values(SPIRAL, {"sim.duration": 1e4}), speed=None, playing=False)
    r.start()
    try:
        r.step(40)
        snap = poll("40 steps", lambda: (s := r.snapshot()).main.steps == 40 and s)
    finally:
        r.stop(2.0)
    assert snap.main.failures == 10 and snap.main.not_solved == 10
    assert snap.main.status == "fallback-shift"  # the 40th step (k = 39) failed
    assert snap.main.violations == 0
    assert "10 failures" in status_markdown(snap)


# ---------------------------------------------------------------------------------------------
# Ramp-back from outside the velocity band (a legal start, see docs/reliability.md)
# ---------------------------------------------------------------------------------------------

OUTSIDE = conf.with_values(SHORT, {"initial_state.nu": [1.5, 0.0, 0.0, 0.0],
                                   "limits.nu_max": [0.5, 2.0, 2.0, 2.0]})


def test_start_outside_the_band_ramps_back_at_the_full_rate() -> None:
    records = Simulation(OUTSIDE).run()
    u = stack(records, "nu_cmd")[:, 0]
    du = stack(records, "dnu_cmd")
    lim = OUTSIDE.limits
    assert (du >= np.array(lim.dnu_min) - 1e-9).all() and (du <= np.array(lim.dnu_max) + 1e-9).all()
    # 1.5 -> 0.5 m/s at dnu_min = -0.5 per sample: 1.0, then 0.5, then inside for good.
    np.testing.assert_allclose(u[:2], [1.0, 0.5], atol=1e-8)
    assert (u[1:] <= 0.5 + 1e-9).all()


def test_legal_start_outside_the_band_has_no_violations() -> None:
    """Regression: the unavoidable ramp-back samples used to count as limit violations."""
    records = Simulation(OUTSIDE).run()
    assert metrics(records, OUTSIDE)["cmd_limit_violations"] == 0
