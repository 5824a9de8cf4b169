"""The engines' start and their tasks. The local pool's workers start warm: forked from a fork
server that has imported the simulator and loaded the compiled kernels once
(``batch.prestart``, ``studies/warm.py``), without the driver's own imports, for the first pool
of a process and for every later one. Dask gets its runs in guided chunks (``batch.chunks``)."""

from __future__ import annotations

import sys

import pytest

from uuv_dash.studies import batch


@pytest.fixture(autouse=True)
def _forkserver() -> None:
    if batch._mp_context().get_start_method() != "forkserver":
        pytest.skip("no fork server on this platform: each worker loads its own kernels")


def _infos(engine: batch.LocalEngine, n: int) -> list[dict]:
    pool = engine.start()._executor()
    return [f.result() for f in [pool.submit(batch.worker_info) for _ in range(n)]]


def test_workers_are_forked_warm_without_the_drivers_modules() -> None:
    import optuna  # noqa: F401  (the driver of a study has it; its workers must not)

    assert "optuna" in sys.modules
    with batch.LocalEngine(2) as engine:
        infos = _infos(engine, 4)
        pids = set(engine.worker_pids())
    assert {i["pid"] for i in infos} <= pids and len(pids) == 2
    assert all(i["warm"] for i in infos), infos  # the kernels were there before worker_init
    assert all(i["driver_modules"] == [] for i in infos), infos
    # a later pool of the same process (the next study, the dashboard's next job): new
    # processes, warm from the same server
    with batch.LocalEngine(1) as again:
        (info,) = _infos(again, 1)
    assert info["warm"] and info["pid"] not in pids


def test_a_warm_worker_gives_the_same_metrics_as_this_process(spiral_cfg) -> None:
    from uuv_dash import config

    job = config.dumps(config.with_values(spiral_cfg, {"sim.duration": 2.0}))
    with batch.LocalEngine(1) as engine:
        ((_, result),) = list(engine.imap([batch.Job(job)]))
    assert result["metrics"] == batch.evaluate(job)["metrics"]


@pytest.mark.parametrize(("n", "workers"), [(0, 2), (1, 2), (3, 2), (96, 2), (97, 3), (10, 1)])
def test_dask_chunks_cover_every_run_once_and_end_with_single_runs(n: int, workers: int) -> None:
    chunks = batch.chunks(n, workers)
    assert [i for a, b in chunks for i in range(a, b)] == list(range(n))
    sizes = [b - a for a, b in chunks]
    assert sizes == sorted(sizes, reverse=True) and all(s >= 1 for s in sizes)
    if n >= 4 * workers:
        assert sizes[-workers:] == [1] * workers  # no worker waits on a long last task
        assert len(chunks) < n  # and fewer tasks than runs
