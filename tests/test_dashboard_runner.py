"""The dashboard's simulation thread, without viser: commands, hot config changes, pacing."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest
from support import PATIENCE, holds, poll

from uuv_dash.config import ConfigError, RunConfig, with_values
from uuv_dash.dashboard.runner import SimRunner, Snapshot
from uuv_dash.sim import Simulation


def wait_for(runner: SimRunner, pred: Callable[[Snapshot], bool],
             timeout: float = PATIENCE) -> Snapshot:
    """Poll the runner's snapshot until ``pred`` holds (fails the test after ``timeout`` s)."""
    return poll(f"a snapshot matching the condition (t = {runner.snapshot().t})",
                lambda: s if pred(s := runner.snapshot()) else None, timeout)


@pytest.fixture
def cfg() -> RunConfig:
    return with_values(RunConfig(), {"initial_state.eta": [1.0, 0.0, 0.0, 0.0],
                                     "sim.duration": 20.0})


@pytest.fixture
def paused(cfg: RunConfig):
    runner = SimRunner(cfg, preset="test", playing=False)
    runner.start()
    yield runner
    runner.stop()


def test_changed_weight_is_active_at_the_next_step(paused: SimRunner, cfg: RunConfig) -> None:
    paused.step(5)
    wait_for(paused, lambda s: s.main.steps == 5)
    new = paused.propose({"mpc.q[0]": 500.0, "mpc.r[1]": 0.01})
    assert new.mpc.q[0] == 500.0
    paused.step()
    snap = wait_for(paused, lambda s: s.main.steps == 6)
    assert snap.cfg.mpc.q[0] == 500.0 and snap.cfg.mpc.r[1] == 0.01
    # The same run offline, the change applied between step 5 and 6: identical command.
    sim = Simulation(cfg)
    for _ in range(5):
        sim.step()
    sim.set_config(new)
    expected = sim.step()
    np.testing.assert_allclose(snap.main.nu_cmd[-1], expected.nu_cmd, rtol=0, atol=1e-12)
    # ...and different from not changing it (so the test can tell).
    unchanged = Simulation(cfg)
    for _ in range(5):
        unchanged.step()
    assert np.max(np.abs(unchanged.step().nu_cmd - expected.nu_cmd)) > 1e-6


def test_horizon_change_rebuilds_the_qp(paused: SimRunner) -> None:
    paused.step()
    snap = wait_for(paused, lambda s: s.main.steps == 1)
    assert snap.main.predicted is not None and snap.main.predicted.shape == (10 + 1, 4)
    mpc = paused._sim.outer  # read while the thread is paused and idle
    assert mpc.rebuilds == 0
    paused.propose({"mpc.q[0]": 20.0})  # a weight: updated in place, no rebuild
    paused.step()
    wait_for(paused, lambda s: s.main.steps == 2)
    assert mpc.rebuilds == 0
    paused.propose({"mpc.np": 20, "mpc.nc": 8})
    paused.step()
    snap = wait_for(paused, lambda s: s.main.steps == 3)
    assert (snap.cfg.mpc.np, snap.cfg.mpc.nc) == (20, 8)
    assert paused._sim.outer is mpc and mpc.rebuilds == 1  # same controller, new QP
    sim = paused._sim
    qp = mpc.build_qp(sim.t, sim.eta, sim.nu_cmd, sim.reference)
    assert qp.P.shape == (4 * 8, 4 * 8) and qp.Theta.shape == (4 * 20, 4 * 8)
    assert snap.main.predicted.shape == (20 + 1, 4)
    assert snap.main.status == "solved"
    assert snap.t == pytest.approx(0.3)  # the state was kept: no restart


def test_pause_freezes_sim_time(cfg: RunConfig) -> None:
    runner = SimRunner(cfg, speed=5.0)
    runner.start()
    try:
        wait_for(runner, lambda s: s.t > 0.5)
        runner.pause()
        frozen = wait_for(runner, lambda s: not s.playing).t
        holds("sim time frozen while paused", lambda: runner.snapshot().t == frozen, 0.3)
        assert runner.snapshot().rtf == 0.0
        runner.play()
        wait_for(runner, lambda s: s.t > frozen)
    finally:
        runner.stop()


def test_pacing_follows_the_speed(cfg: RunConfig) -> None:
    # 600 s: at x2 the run cannot end (and pause) while a starved machine catches up.
    runner = SimRunner(with_values(cfg, {"sim.duration": 600.0}), speed=2.0)
    start = time.monotonic()
    runner.start()
    try:
        snap = wait_for(runner, lambda s: s.t >= 3.0)
        wall = time.monotonic() - start
        # Not slower than asked either: the spiral steps hundreds of times faster than real
        # time, so the loop keeps x2 whenever the machine gives it the CPU. A starved moment
        # lowers the measured rate (the runner drops a debt of more than 0.25 s), so this
        # waits until the rate over the runner's 2 s window is back near x2, with the
        # usual hang guard, instead of judging one moment (1.6: within a fifth of x2).
        paced = wait_for(runner, lambda s: s.playing and s.t >= 4.0 and s.rtf > 1.6)
    finally:
        runner.stop(timeout=PATIENCE)
    # Never faster than asked, at any machine speed (one control period of slack).
    assert snap.t <= 2.0 * wall + 0.1
    # Nor in the window: at most the 0.25 s of debt the runner makes up and one period more.
    assert paced.rtf <= 2.0 + (2.0 * 0.25 + 0.1) / 2.0, paced.rtf


def test_the_pace_clock_starts_with_the_thread(cfg: RunConfig) -> None:
    # A runner built a moment before start() (the dashboard builds it, then serves the page)
    # must not step through that moment at once: 0.2 s of waiting would otherwise be 0.4 s of
    # sim time at x2 (under the 0.25 s of debt the runner keeps), run in a burst.
    runner = SimRunner(with_values(cfg, {"sim.duration": 600.0}), speed=2.0)
    time.sleep(0.2)  # the gap between construction and start() this test is about
    start = time.monotonic()
    runner.start()
    try:
        snap = wait_for(runner, lambda s: s.t >= 1.0)
        wall = time.monotonic() - start
    finally:
        runner.stop(timeout=PATIENCE)
    assert snap.t <= 2.0 * wall + 0.1, (snap.t, wall)


def test_reset_restores_the_initial_state(paused: SimRunner, cfg: RunConfig) -> None:
    paused.step(20)
    wait_for(paused, lambda s: s.main.steps == 20)
    paused.reset()
    snap = wait_for(paused, lambda s: s.main.steps == 0)
    assert snap.t == 0.0
    np.testing.assert_array_equal(snap.main.trail, [cfg.initial_state.eta[:3]])
    paused.step()
    after = wait_for(paused, lambda s: s.main.steps == 1)
    first = Simulation(cfg).step()
    np.testing.assert_allclose(after.main.eta[-1], first.eta, atol=1e-12)


def test_stop_ends_a_loop_that_plays_at_full_speed(cfg: RunConfig) -> None:
    # Looping at maximum speed, the loop never ends by itself: only stop() ends it.
    runner = SimRunner(cfg, speed=None, loop=True)
    runner.start()
    first = wait_for(runner, lambda s: s.main.steps > 3)
    wait_for(runner, lambda s: s.run_id > first.run_id)  # it has looped at least once
    # stop() raises if the thread has not joined within its timeout: here a hang guard far
    # above the milliseconds one step takes, not a bound on how fast a machine is.
    runner.stop(timeout=PATIENCE)
    assert not runner.alive


def test_invalid_proposal_is_rejected_and_changes_nothing(paused: SimRunner) -> None:
    before = paused.latest_config()
    with pytest.raises(ConfigError) as err:
        paused.propose({"mpc.nc": 12})  # Np is 10
    assert err.value.path == "mpc.nc" and "np" in err.value.message
    with pytest.raises(ConfigError, match=r"limits\.nu_max"):
        paused.propose({"limits.nu_max[0]": 99.0})
    assert paused.latest_config() is before
    paused.step()
    assert wait_for(paused, lambda s: s.main.steps == 1).cfg == before


def test_end_of_run_pauses_and_play_restarts(cfg: RunConfig) -> None:
    runner = SimRunner(with_values(cfg, {"sim.duration": 0.5}), speed=None)
    runner.start()
    try:
        snap = wait_for(runner, lambda s: s.done and not s.playing)
        assert snap.t == pytest.approx(0.5)
        assert any(n.title == "End of run" for n in runner.drain_notices())
        runner.play()  # from the end: starts again at t = 0
        wait_for(runner, lambda s: s.run_id > snap.run_id)
    finally:
        runner.stop()


def test_comparison_runs_in_lock_step(paused: SimRunner) -> None:
    paused.set_comparison("backstepping")
    paused.step(10)
    snap = wait_for(paused, lambda s: s.ghost is not None and s.main.steps == 10)
    assert snap.ghost.controller == "backstepping" and snap.ghost.steps == 10
    np.testing.assert_array_equal(snap.ghost.t, snap.main.t)
    assert snap.ghost.violations > 0  # backstepping has no limits: its first jump is huge
    assert snap.main.violations == 0
    paused.set_comparison(None)
    assert wait_for(paused, lambda s: s.ghost is None).main.steps == 0


def test_load_config_restarts_with_it(paused: SimRunner, cfg: RunConfig) -> None:
    paused.step(3)
    wait_for(paused, lambda s: s.main.steps == 3)
    other = with_values(cfg, {"mpc.np": 15, "initial_state.eta": [0.0, 2.0, 0.0, 0.0]})
    paused.load_config(other, preset="other")
    snap = wait_for(paused, lambda s: s.preset == "other")
    assert snap.t == 0.0 and snap.cfg == other
    np.testing.assert_array_equal(snap.main.trail[0], [0.0, 2.0, 0.0])


def test_cold_change_restarts(paused: SimRunner) -> None:
    paused.step(3)
    wait_for(paused, lambda s: s.main.steps == 3)
    paused.propose({"controller": "pid"})
    paused.step()
    snap = wait_for(paused, lambda s: s.main.controller == "pid")
    assert snap.main.steps == 1 and snap.main.predicted is None


def test_blown_up_state_pauses_with_a_notice(cfg: RunConfig) -> None:
    # An SMC gain far beyond what the inner step can integrate, with saturation off, blows up.
    bad = with_values(cfg, {"smc.k": [1e7] * 4, "thrusters.saturate": False})
    runner = SimRunner(bad, speed=None)
    runner.start()
    try:
        snap = wait_for(runner, lambda s: bool(s.halted))
        assert not snap.playing and "blew up" in snap.halted
        assert any(n.level == "error" for n in runner.drain_notices())
        runner.play()  # refused until a reset, with a reason
        refusal = poll("the refusal", lambda: [n for n in runner.drain_notices()
                                               if n.title == "Cannot play"])
        assert "Reset" in refusal[0].body and not runner.snapshot().playing
        runner.reset()
        snap = wait_for(runner, lambda s: not s.halted)
        assert snap.t == 0.0
    finally:
        runner.stop()


def test_memory_stays_bounded(cfg: RunConfig) -> None:
    runner = SimRunner(with_values(cfg, {"sim.duration": 100.0}), speed=None, window=50,
                       trail=80)
    runner.start()
    try:
        snap = wait_for(runner, lambda s: s.main.steps >= 300)
        assert len(snap.main.t) == 50 and len(snap.main.trail) == 80
        assert np.all(np.diff(snap.main.t) > 0)  # oldest first, contiguous
    finally:
        runner.stop()


def test_loop_replays_from_the_start_and_keeps_the_last_rate(cfg: RunConfig) -> None:
    runner = SimRunner(with_values(cfg, {"sim.duration": 0.5}), speed=5.0, loop=True)
    runner.start()
    try:
        first = wait_for(runner, lambda s: s.t > 0.0)
        replayed = wait_for(runner, lambda s: s.run_id > first.run_id and s.playing)
        assert replayed.loop and replayed.t < 0.5 and np.isfinite(replayed.last_rtf)
        assert not any(n.title == "End of run" for n in runner.drain_notices())
        runner.set_loop(False)  # the next end pauses there
        end = wait_for(runner, lambda s: s.done and not s.playing and not s.loop)
        # paced at x5: never faster than that (a slow machine can make it any slower; a fresh
        # clone's CI once measured 0.91 for this 0.5 s run), and the last run's rate is kept
        assert end.rtf == 0.0 and 0.0 < end.last_rtf < 8.0
    finally:
        runner.stop()


def test_compile_first_publishes_compiling_then_steps(cfg: RunConfig) -> None:
    runner = SimRunner(cfg, speed=None, compile_first=True)
    assert runner.snapshot().compiling and runner.snapshot().t == 0.0
    runner.start()
    try:
        snap = wait_for(runner, lambda s: s.main.steps > 0, timeout=120.0)
        assert not snap.compiling
    finally:
        runner.stop()
