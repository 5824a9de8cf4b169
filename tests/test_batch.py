"""batch.evaluate and its engines: the same config gives bitwise the same metrics in any process,
engine or order; a worker killed mid-batch (SIGKILL) loses no run; a failing run is a result.

The runs are the paper's spiral at full length (about 30-100 ms each): bitwise equality is only
worth proving on real runs, and killing a worker needs a batch that is still running.
"""

from __future__ import annotations

import json
import os
import signal
from collections.abc import Iterator
from typing import Any

import pytest
from support import extra, poll

from uuv_dash import config
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.sim import run_config
from uuv_dash.studies import batch


def _configs(spiral_cfg: config.RunConfig, n: int, duration: float = 30.0) -> list[str]:
    """``n`` different configs: horizons and SMC gains vary, so the metrics differ per run."""
    out = []
    for i in range(n):
        values = {"mpc.np": 6 + i % 8, "smc.k[0]": 60.0 + 10.0 * i, "sim.duration": duration}
        out.append(config.dumps(config.with_values(spiral_cfg, values)))
    return out


def _canon(result: dict[str, Any]) -> str:
    """What must be bitwise equal: status and metrics (timing is the wall clock's)."""
    return json.dumps({"status": result["status"], "metrics": result["metrics"]})


@pytest.fixture(scope="module")
def jobs(spiral_cfg: config.RunConfig) -> list[batch.Job]:
    return [batch.Job(js) for js in _configs(spiral_cfg, 8)]


@pytest.fixture(scope="module")
def reference(jobs: list[batch.Job]) -> list[str]:
    """Every job evaluated here, in this process, in order."""
    return [_canon(batch.evaluate(j.config_json)) for j in jobs]


@pytest.fixture(scope="module")
def dask_engine() -> Iterator[batch.DaskEngine]:
    extra("distributed")  # only the Dask tests need it (the `test` extra installs it)
    engine = batch.DaskEngine(workers=2)
    yield engine
    engine.close()


def test_evaluate_is_the_metrics_of_the_run(spiral_cfg: config.RunConfig) -> None:
    result = batch.evaluate(config.dumps(spiral_cfg))
    direct = json_safe(metrics(run_config(spiral_cfg), spiral_cfg))
    timing = direct.pop("solve_time_ms")
    assert result["status"] == "ok" and result["error"] is None
    assert json.dumps(result["metrics"]) == json.dumps(direct)
    assert set(result["timing"]) == {"solve_time_ms"} and set(timing) == {"p50", "p95", "max"}
    assert result["metrics"]["rms_position_error_after_5s_m"] < 0.05  # a real, tracking run


def test_evaluate_controller_override(spiral_cfg: config.RunConfig) -> None:
    result = batch.evaluate(config.dumps(spiral_cfg), "backstepping")
    assert result["status"] == "ok" and result["metrics"]["controller"] == "backstepping"


def test_a_run_that_raises_or_diverges_is_a_result(spiral_cfg: config.RunConfig) -> None:
    refused = batch.evaluate('{"mpc": {"np": 0}}')
    assert refused["status"] == "error" and "mpc.np" in refused["error"]
    assert refused["metrics"] is None
    assert batch.evaluate("not json")["status"] == "error"
    blowup = config.with_values(spiral_cfg, {
        "controller": "pid", "pid.kp": [1e7] * 4, "thrusters.saturate": False,
        "sim.inner_dt": 0.1})
    diverged = batch.evaluate(config.dumps(blowup))
    assert diverged["status"] == "diverged" and diverged["metrics"]["diverged"] is True
    json.dumps(diverged, allow_nan=False)  # non-finite values became null


@pytest.mark.parametrize("workers", [1, 2])
def test_local_pool_gives_bitwise_the_same_metrics(jobs: list[batch.Job], reference: list[str],
                                                   workers: int) -> None:
    with batch.LocalEngine(workers) as engine:
        out = dict(engine.imap(jobs))
        assert len(engine.worker_pids()) == workers
    assert sorted(out) == list(range(len(jobs)))
    assert [_canon(out[i]) for i in range(len(jobs))] == reference


def test_dask_gives_bitwise_the_same_metrics(dask_engine: batch.DaskEngine,
                                             jobs: list[batch.Job], reference: list[str]) -> None:
    out = dict(dask_engine.imap(jobs))
    assert [_canon(out[i]) for i in range(len(jobs))] == reference
    assert len(dask_engine.worker_pids()) == 2


def test_engines_keep_a_failing_run_as_a_result(dask_engine: batch.DaskEngine) -> None:
    jobs = [batch.Job("{}"), batch.Job("not json"), batch.Job("{}", "pid")]
    with batch.LocalEngine(1) as local:
        for engine in (local, dask_engine):
            out = dict(engine.imap(jobs))
            assert [out[i]["status"] for i in range(3)] == ["ok", "error", "ok"]


def _kill_one_worker_midway(engine: Any, jobs: list[batch.Job]) -> tuple[dict[int, Any], int]:
    """Run ``jobs``, SIGKILL one worker when the first result arrives; (results, killed pid)."""
    out: dict[int, Any] = {}
    victim = 0
    for i, result in engine.imap(jobs):
        out[i] = result
        if not victim:
            victim = engine.worker_pids()[0]
            os.kill(victim, signal.SIGKILL)
    return out, victim


def test_local_pool_replaces_a_killed_worker_and_reruns_its_runs(
        spiral_cfg: config.RunConfig) -> None:
    jobs = [batch.Job(js) for js in _configs(spiral_cfg, 12, duration=60.0)]
    reference = [_canon(batch.evaluate(j.config_json)) for j in jobs]
    with batch.LocalEngine(2).start() as engine:
        out, victim = _kill_one_worker_midway(engine, jobs)
        assert engine.restarts >= 1  # the kill broke the pool, which was replaced
        assert victim not in engine.worker_pids()
    assert [_canon(out[i]) for i in range(len(jobs))] == reference


def test_dask_reruns_the_runs_of_a_killed_worker(dask_engine: batch.DaskEngine,
                                                 spiral_cfg: config.RunConfig) -> None:
    jobs = [batch.Job(js) for js in _configs(spiral_cfg, 12, duration=60.0)]
    reference = [_canon(batch.evaluate(j.config_json)) for j in jobs]
    out, victim = _kill_one_worker_midway(dask_engine, jobs)
    assert [_canon(out[i]) for i in range(len(jobs))] == reference
    assert victim not in dask_engine.worker_pids()  # its nanny started a new process


def test_closing_the_iterator_early_stops_the_local_pool(jobs: list[batch.Job]) -> None:
    engine = batch.LocalEngine(1).start()
    pids = engine.worker_pids()
    it = engine.imap(jobs * 4)
    next(it)
    it.close()  # what Ctrl-C in the driver does
    assert engine.worker_pids() == []
    for pid in pids:  # the worker ended, it was not left running the queue
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    engine.close()


def test_an_aborted_pool_has_ended_its_manager_thread(jobs: list[batch.Job]) -> None:
    """Once the abort returns, the pool's manager thread has ended and closed its wake-up
    pipe, so the interpreter's exit hook cannot race it ("Bad file descriptor" at exit after a
    Ctrl-C). Without the join about 4 aborts in 10 returned with the thread still closing."""
    for _ in range(5):
        engine = batch.LocalEngine(1).start()
        manager = engine._pool._executor_manager_thread  # type: ignore[union-attr]
        it = engine.imap(jobs)
        next(it)
        it.close()
        assert manager is not None and not manager.is_alive()


def test_make_engine_refuses_an_unknown_kind() -> None:
    with pytest.raises(ValueError, match="unknown engine"):
        batch.make_engine("slurm")
    with pytest.raises(ValueError, match="workers"):
        batch.LocalEngine(0)


def test_ctrl_c_is_seen_even_when_python_drops_the_keyboardinterrupt(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGINT handled inside a finaliser raises KeyboardInterrupt there, where Python prints
    and drops it (what let a tune run to its end after the test's Ctrl-C); ``ctrl_c`` still
    records it, and puts the previous handler back."""
    import gc
    import sys

    dropped: list[type] = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: dropped.append(u.exc_type))

    class Finaliser:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs at one of these bytecodes, still in here
                pass

    def lose_one() -> None:
        Finaliser()
        gc.collect()

    # Python's own handler, whatever this process inherited (a suite started in the background
    # ignores SIGINT; a test runner's worker may have its own)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        lose_one()  # the default handler: dropped, and nothing else knows
        assert dropped == [KeyboardInterrupt]
        with batch.ctrl_c() as stop:
            assert not stop.is_set()
            lose_one()
            assert dropped == [KeyboardInterrupt] * 2 and stop.is_set()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)
    with monkeypatch.context() as m:  # an inherited ignore is respected: nothing installed
        m.setattr(signal, "getsignal", lambda s: signal.SIG_IGN)
        with batch.ctrl_c() as stop:
            assert not stop.is_set()


def test_graceful_ctrl_c_only_asks_to_stop_the_first_time() -> None:
    """``ctrl_c(graceful=True)`` (the tuner's): the first SIGINT sets the event and raises
    nothing (the command ends at its next look, and no interrupt lands inside a storage write);
    a second raises KeyboardInterrupt."""
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with batch.ctrl_c(graceful=True) as stop:
            os.kill(os.getpid(), signal.SIGINT)
            poll("the first SIGINT handled", stop.is_set)
            with pytest.raises(KeyboardInterrupt):
                os.kill(os.getpid(), signal.SIGINT)
                for _ in range(10_000_000):  # the handler runs at one of these bytecodes
                    pass
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)
