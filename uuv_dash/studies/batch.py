"""Batch evaluation: one pure function from a config to its metrics, and engines that run many.

``evaluate(config_json)`` is the unit of work of sweeps, tuning and the dashboard's previews.
It is a top-level function of JSON in, plain dict out, with no shared state, so any worker
process can import it by name (safe under ``spawn`` and ``forkserver``). A run is a pure
function of its config (the noise is seeded), so ``result["metrics"]`` is bitwise the same in
any process, engine or order; the solver's wall-clock times, which are not, are kept apart in
``result["timing"]``.

Engines share one interface, :class:`Engine`: ``imap(jobs)`` yields ``(index, result)`` as the
runs finish, in any order, and never raises for a run (a run that fails is a result with its
status). Faults of the machinery are absorbed: the local pool is replaced when a worker dies
and the lost runs are run again; Dask re-runs the tasks of a lost worker itself.

This module imports no numerical code at import time: a worker sets its BLAS thread count in
the initializer before numpy loads.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, Protocol

TIMING_KEYS = ("solve_time_ms",)
"""Metrics measured on the wall clock: kept out of ``result["metrics"]`` (not reproducible)."""
MAX_ATTEMPTS = 3
"""Times a run is started before a worker death during it is taken as the run's own fault."""
STATUSES = ("ok", "diverged", "error")


@dataclass(frozen=True)
class Job:
    """One run: a config JSON document and an optional controller override."""

    config_json: str
    controller: str | None = None


BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 in every worker, before numpy loads, unless set already."""


def blas_env() -> None:
    """One BLAS thread (the QPs are small: a threaded BLAS only adds hand-off latency and fights
    the other workers for cores). Only effective before numpy loads."""
    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")


def worker_init() -> None:
    """Prepare a worker process: one BLAS thread (:func:`blas_env`), Ctrl-C left to the driver,
    and the compiled kernels loaded once (not by the first run; a worker forked from the warm
    fork server, :func:`prestart`, has them already and only checks)."""
    blas_env()
    with contextlib.suppress(ValueError):  # not the main thread (a Dask plugin): the nanny's
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _INIT["warm"] = _kernels_loaded()
    start = time.perf_counter()
    from uuv_dash.sim import compile_kernels

    compile_kernels()
    _INIT["init_s"] = time.perf_counter() - start


_INIT: dict[str, Any] = {"warm": False, "init_s": None}
"""This worker's start: were the kernels loaded before :func:`worker_init` (forked warm), and
the seconds it took to import the simulator and load or check them."""
DRIVER_ONLY = ("optuna", "plotly", "viser", "rich", "uuv_dash.dashboard", "uuv_dash.paper")
"""Packages a worker never needs (the driver's: tuning, reports, the dashboard)."""


def _kernels_loaded() -> bool:
    period = sys.modules.get("uuv_dash.period")
    return bool(period is not None and period.period_row.signatures)


def worker_info() -> dict[str, Any]:
    """What a worker's start left it with (run in the worker, e.g. ``pool.submit``): its pid,
    ``warm`` and ``init_s`` (see ``_INIT``), and which of :data:`DRIVER_ONLY` it imported."""
    return {"pid": os.getpid(), **_INIT,
            "driver_modules": sorted(m for m in sys.modules
                                     if m.split(".")[0] in DRIVER_ONLY or m.startswith(
                                         DRIVER_ONLY[-2:]))}


@contextlib.contextmanager
def ctrl_c(graceful: bool = False) -> Iterator[threading.Event]:
    """A Ctrl-C that cannot be lost: the event it yields is set by every SIGINT.

    Python raises KeyboardInterrupt wherever the main thread happens to be; raised inside a
    finaliser or a weakref callback of a garbage-collection pass (SQLAlchemy, under Optuna's
    storage, has such callbacks) it is printed and dropped, and a long sweep or study ran on to
    its end. The handler raises it as before and also sets the event, which the command looks
    at after every result. ``graceful``: the first SIGINT only sets the event (the command ends
    at its next look), a second raises. Outside the main thread, or with SIGINT ignored (a
    background job inherits that, and is not for Ctrl-C), nothing is installed.
    """
    stop = threading.Event()
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield stop
        return

    def handler(signum: int, frame: Any) -> None:
        first = not stop.is_set()
        stop.set()
        if not (graceful and first):
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def evaluate(config_json: str, controller: str | None = None) -> dict[str, Any]:
    """Simulate one config; never raises.

    Returns ``{"status", "error", "metrics", "timing", "wall_s"}``: ``status`` is ``"ok"``,
    ``"diverged"`` (the simulator's ``divergence`` verdict; the metrics describe the run up to
    there) or
    ``"error"`` (the config was refused or the run raised; ``error`` says why, ``metrics`` is
    None); ``metrics`` is ``uuv_dash.metrics.metrics`` with non-finite floats as None and
    without the ``TIMING_KEYS``, which are in ``timing``; ``wall_s`` is the run's wall time.
    """
    from uuv_dash import config as cfgmod
    from uuv_dash.metrics import json_safe, metrics
    from uuv_dash.sim import run_config

    start = time.perf_counter()
    try:
        cfg = cfgmod.loads(config_json)
        records = run_config(cfg, controller)
        m = json_safe(metrics(records, cfg, controller))
    except Exception as err:  # a failed run is a row with its cause
        return {"status": "error", "error": f"{type(err).__name__}: {err}", "metrics": None,
                "timing": {}, "wall_s": time.perf_counter() - start}
    timing = {k: m.pop(k) for k in TIMING_KEYS if k in m}
    return {"status": "diverged" if m.get("diverged") else "ok", "error": None, "metrics": m,
            "timing": timing, "wall_s": time.perf_counter() - start}


def evaluate_many(jobs: list[tuple[str, str | None]]) -> list[dict[str, Any]]:
    """:func:`evaluate` of each (config JSON, controller), in order: one Dask task of several
    runs (:func:`chunks`)."""
    return [evaluate(config_json, controller) for config_json, controller in jobs]


def chunks(n: int, workers: int) -> list[tuple[int, int]]:
    """``n`` runs as consecutive (start, stop) ranges for ``workers`` workers, guided: each
    takes a quarter of the remaining runs' share per worker, at least one, so the first tasks
    are several runs and the last ones single (a worker never idles long at the end).

    Why: every Dask task costs the scheduler, the worker's event loop and the client a few ms
    of CPU (graph update, transitions, messages), on the same cores as the runs; a run now
    costs some 30 ms. 96 runs on 2 workers are 29 tasks instead of 96."""
    out, start = [], 0
    while start < n:
        size = max(1, (n - start) // (4 * max(1, workers)))
        out.append((start, start + size))
        start += size
    return out


DASK_LOCAL_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
}
"""The settings of the LocalCluster the Dask engine starts (not of a cluster it joins): its
periodic work, which shares the cores with the runs. The workers' sampling profiler walks
the running task's stack every 10 ms (it would show our own code, which the benchmarks time
by themselves); the event loops' blocked-loop check ticks every 20 ms and the system and
memory monitors poll psutil every 0.1-0.5 s in every process. Idle, a 2-worker cluster on this
machine used 0.14 of a core with the defaults and 0.04 with these (docs/performance.md)."""


def _lost(error: str) -> dict[str, Any]:
    return {"status": "error", "error": error, "metrics": None, "timing": {}, "wall_s": 0.0}


class Engine(Protocol):
    """Runs jobs on workers. ``imap`` yields ``(index into jobs, evaluate's result)`` as runs
    finish; closing the iterator early (``break``, Ctrl-C) cancels what has not run (the local
    pool also ends its workers; the next ``imap`` starts new ones). One ``imap`` at a time per
    engine, from one thread; ``worker_pids`` and ``close`` from that thread too."""

    workers: int

    def imap(self, jobs: Iterable[Job]) -> Iterator[tuple[int, dict[str, Any]]]: ...

    def worker_pids(self) -> list[int]: ...

    def close(self) -> None: ...

    def __enter__(self) -> Engine: ...

    def __exit__(self, *exc: object) -> None: ...


class _Context:
    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


WARM_MODULE = "uuv_dash.studies.warm"
"""What the fork server imports before it forks a worker: the simulator and its compiled
kernels, loaded once for every worker of every pool of this process."""


def _mp_context() -> multiprocessing.context.BaseContext:
    # forkserver where there is one: a fork of a clean server process, never of a driver that
    # may hold threads and locks (the dashboard); spawn elsewhere. Both import evaluate by name.
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    ctx = multiprocessing.get_context("forkserver")
    # Preloaded instead of the default ("__main__": the driver's own script, which a worker
    # does not need). Takes effect when the server starts: once per driver process.
    ctx.set_forkserver_preload([WARM_MODULE])
    return ctx


def prestart() -> None:
    """Start the local pool's fork server now, in the background: it imports the simulator and
    loads the compiled kernels (about a second of CPU) while the caller does its own start-up,
    and every worker forked from it later starts warm, in milliseconds: the workers of the
    first pool, of a pool replaced after a crash, of every later study or dashboard job of
    this process. Without the fork server (spawn), nothing to do: each worker loads its own."""
    if _mp_context().get_start_method() == "forkserver":
        from multiprocessing import forkserver

        forkserver.ensure_running()


class LocalEngine(_Context):
    """A ``ProcessPoolExecutor`` of ``workers`` processes (default: the cores), started on first
    use and kept across ``imap`` calls. A pool broken by a dead worker is replaced and the runs
    it lost are submitted again, each up to ``MAX_ATTEMPTS`` times in all."""

    def __init__(self, workers: int | None = None) -> None:
        self.workers = default_workers() if workers is None else workers
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        self.restarts = 0
        """Pools replaced after a worker died."""
        self._pool: cf.ProcessPoolExecutor | None = None
        prestart()  # the workers warm before the first run is due

    def _executor(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=_mp_context(),
                                                initializer=worker_init)
        return self._pool

    def start(self) -> LocalEngine:
        """Start the workers now (they also start on first use) and wait until they are ready."""
        pool = self._executor()
        for f in [pool.submit(os.getpid) for _ in range(self.workers)]:
            f.result()
        return self

    def worker_pids(self) -> list[int]:
        procs = getattr(self._pool, "_processes", None) or {}
        return sorted(procs)

    def imap(self, jobs: Iterable[Job]) -> Iterator[tuple[int, dict[str, Any]]]:
        todo = list(jobs)
        attempts = [0] * len(todo)
        queue = list(range(len(todo)))
        finished = False
        try:
            while queue:
                pool = self._executor()
                pending: dict[cf.Future[dict[str, Any]], int] = {}
                for n, i in enumerate(queue):
                    try:
                        pending[pool.submit(evaluate, todo[i].config_json,
                                            todo[i].controller)] = i
                    except cf.process.BrokenProcessPool:  # it broke while we were submitting
                        queue = queue[n:]
                        break
                    attempts[i] += 1
                else:
                    queue = []
                lost = []
                for fut in cf.as_completed(pending):
                    try:
                        result = fut.result()
                    except cf.process.BrokenProcessPool:
                        # A worker died: every run of this pool not yet returned is lost.
                        lost.append(pending[fut])
                        continue
                    yield pending[fut], result
                if lost or queue:
                    self._replace_pool()
                for i in sorted(lost):
                    if attempts[i] >= MAX_ATTEMPTS:
                        yield i, _lost(f"a worker died {attempts[i]} times while it was queued "
                                       "or running")
                    else:
                        queue.append(i)
                queue.sort()
            finished = True
        finally:
            if not finished:
                self._abort()

    def _replace_pool(self) -> None:
        self.restarts += 1
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None

    def _abort(self) -> None:
        """Stop now: cancel the queue and end the workers (they hold only a run each)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        procs = list((getattr(pool, "_processes", None) or {}).values())
        manager = getattr(pool, "_executor_manager_thread", None)
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=5)
        # Wait for the pool's manager thread too: it closes the pool's wake-up pipe as it ends,
        # and CPython 3.11's exit hook writes to that pipe unlocked (a race fixed in 3.12,
        # gh-125451), so an exit while the thread is closing it printed "Bad file descriptor".
        # Once the thread has ended the hook sees the pipe closed and leaves it alone.
        if manager is not None:
            manager.join(timeout=10)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _kernels_plugin() -> Any:
    """A Dask worker plugin running :func:`worker_init` once on every worker, present and
    future (a worker that a nanny restarts after a crash gets it again). Built on call: the
    base class is Dask's, and this module must import without Dask."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class KernelsPlugin(WorkerPlugin):
        name = "uuv-dash-kernels"
        idempotent = True

        def setup(self, worker: Any) -> None:
            worker_init()

    return KernelsPlugin()


class DaskEngine(_Context):
    """A Dask ``distributed.Client``: on an existing cluster (``scheduler="tcp://HOST:PORT"``) or
    on a ``LocalCluster`` of ``workers`` single-threaded processes, each under a nanny that
    restarts it if it dies. Tasks lost with a worker are re-run by the scheduler (up to
    ``distributed.scheduler.allowed-failures`` times); a task also gets ``retries``."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None,
                 retries: int = 2) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as err:  # the extra is not installed
            raise RuntimeError("the dask engine needs the 'dask' extra: "
                               "pip install 'uuv-dash[dask]'") from err
        self.retries = retries
        self._cluster = None
        if scheduler:
            self._client = Client(scheduler, timeout="20s")
        else:
            # Workers inherit the environment: one BLAS thread before their numpy loads.
            os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
            import dask

            with dask.config.set(DASK_LOCAL_CONFIG):  # the nannies pass it to their workers
                self._cluster = LocalCluster(n_workers=workers or default_workers(),
                                             threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=40)
            self._client = Client(self._cluster)
        self._client.register_plugin(_kernels_plugin())
        # nthreads() lists every worker (scheduler_info() may list only a few).
        self.workers = workers or max(1, sum(self._client.nthreads().values()))

    @property
    def client(self) -> Any:
        return self._client

    def worker_pids(self) -> list[int]:
        return sorted(self._client.run(os.getpid).values())

    def imap(self, jobs: Iterable[Job]) -> Iterator[tuple[int, dict[str, Any]]]:
        from distributed import as_completed

        todo = list(jobs)
        futures = {}
        for a, b in chunks(len(todo), self.workers):
            # pure=False: every call is its own task, even for two equal configs.
            fut = self._client.submit(evaluate_many, [(j.config_json, j.controller)
                                                      for j in todo[a:b]], pure=False,
                                      retries=self.retries)
            futures[fut] = (a, b)
        done_ok = False
        try:
            for fut in as_completed(list(futures)):
                a, b = futures[fut]
                try:
                    results = fut.result()
                except Exception as err:  # the task failed past its retries
                    results = [_lost(f"{type(err).__name__}: {err}")] * (b - a)
                yield from zip(range(a, b), results, strict=True)
            done_ok = True
        finally:
            if not done_ok:
                self._client.cancel(list(futures))

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


ENGINES = ("local", "dask")


def make_engine(kind: str = "local", workers: int | None = None,
                scheduler: str | None = None) -> LocalEngine | DaskEngine:
    """The engine ``kind`` (``local`` or ``dask``); ``scheduler`` implies dask."""
    if scheduler or kind == "dask":
        return DaskEngine(workers, scheduler)
    if kind != "local":
        raise ValueError(f"unknown engine {kind!r} (known: {', '.join(ENGINES)})")
    return LocalEngine(workers)
