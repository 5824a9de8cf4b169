"""The whole-run preview: equal to a headless run, supersession, the metrics table, the baseline."""

from __future__ import annotations

import random
import threading
from collections.abc import Callable

import numpy as np
import pytest
from support import poll

from uuv_dash import config
from uuv_dash.dashboard.preview import (
    BaselineStore,
    Preview,
    PreviewWorker,
    SupersededError,
    metric_rows,
    metrics_markdown,
    whole_run,
)
from uuv_dash.metrics import metrics
from uuv_dash.sim import run_config

TIMING_KEYS = ("solve_time_ms",)


def _fake_metrics(tag: float) -> dict:
    return {"peak_thrust_norm": [-tag, 0.5, 0.25, 0.0, 0.1], "cmd_limit_violations": 0,
            "rms_position_error_after_5s_m": tag / 10, "solve_time_ms": {"p95": 0.05}}


def test_whole_run_equals_a_headless_run(spiral_cfg: config.RunConfig) -> None:
    view, values = whole_run(spiral_cfg)
    records = run_config(spiral_cfg)
    expected = metrics(records, spiral_cfg)
    for key, value in expected.items():
        if key not in TIMING_KEYS:  # wall-clock solve times differ run to run
            assert values[key] == value, key
    assert len(view.t) == len(records) == 300
    np.testing.assert_array_equal(view.eta, np.array([r.eta for r in records]))
    np.testing.assert_array_equal(view.thrust, np.array([r.thrust for r in records]))
    # the 3D path starts at the initial pose and follows every period's end pose
    path = Preview(1, spiral_cfg, view, values, 0.0).path
    assert path.shape == (301, 3)
    np.testing.assert_array_equal(path[0], spiral_cfg.initial_state.eta[:3])
    np.testing.assert_array_equal(path[-1], records[-1].eta[:3])


def test_whole_run_stops_where_the_live_run_would_halt(spiral_cfg: config.RunConfig) -> None:
    # gains that blow the loop up: the preview says where the run stops instead of raising
    cfg = config.with_values(spiral_cfg, {"smc.k": [1e7] * 4, "smc.lam": [1e3] * 4,
                                          "thrusters.saturate": False})
    view, values = whole_run(cfg)
    assert view.halted
    assert len(view.t) < 300 and values["duration_s"] == pytest.approx(view.t[-1])


def test_cancelled_run_raises(spiral_cfg: config.RunConfig) -> None:
    calls = []

    def cancelled() -> bool:
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(SupersededError):
        whole_run(spiral_cfg, cancelled=cancelled)
    assert len(calls) == 4  # checked once per control period, before each step


def test_offer_never_replaces_a_newer_result(spiral_cfg: config.RunConfig) -> None:
    worker = PreviewWorker(run=lambda cfg, cancelled: (None, {}))
    try:
        assert worker.offer(Preview(3, spiral_cfg, None, _fake_metrics(3), 0.0))
        assert not worker.offer(Preview(2, spiral_cfg, None, _fake_metrics(2), 0.0))
        assert not worker.offer(Preview(3, spiral_cfg, None, _fake_metrics(9), 0.0))
        assert worker.latest().generation == 3
        assert worker.latest().metrics["rms_position_error_after_5s_m"] == 0.3
        assert worker.offer(Preview(4, spiral_cfg, None, _fake_metrics(4), 0.0))
    finally:
        worker.stop()


def test_offers_in_any_order_from_many_threads_show_only_increasing_generations(
        spiral_cfg: config.RunConfig) -> None:
    worker = PreviewWorker(run=lambda cfg, cancelled: (None, {}))
    seen: list[int] = []
    done = threading.Event()

    def watch() -> None:
        while not done.is_set():
            latest = worker.latest()
            if latest is not None and (not seen or seen[-1] != latest.generation):
                seen.append(latest.generation)

    order = list(range(1, 201))
    random.Random(7).shuffle(order)
    chunks = [order[i::4] for i in range(4)]
    watcher = threading.Thread(target=watch)
    watcher.start()
    threads = [threading.Thread(target=lambda c=c: [worker.offer(
        Preview(g, spiral_cfg, None, {}, 0.0)) for g in c]) for c in chunks]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    done.set()
    watcher.join()
    worker.stop()
    assert worker.latest().generation == 200
    assert seen == sorted(seen)


class _Gated:
    """A stand-in run that waits for the test to release it (or for its cancellation)."""

    def __init__(self, honour_cancel: bool = True) -> None:
        self.started: list[float] = []
        self.release = threading.Event()
        self.honour_cancel = honour_cancel
        self.may_cancel = threading.Event()
        """Cleared, a run does not look at its cancellation until the test sets it: what the
        test submits meanwhile is one batch, however the threads are scheduled."""
        self.may_cancel.set()

    def __call__(self, cfg: config.RunConfig, cancelled: Callable[[], bool]) -> tuple:
        self.started.append(cfg.mpc.r[0])
        while not self.release.wait(0.001):
            if self.honour_cancel and self.may_cancel.is_set() and cancelled():
                raise SupersededError
        return None, _fake_metrics(cfg.mpc.r[0])


def _cfg_r(base: config.RunConfig, r_u: float) -> config.RunConfig:
    return config.with_values(base, {"mpc.r[0]": r_u})


def test_a_newer_change_supersedes_one_still_computing(spiral_cfg: config.RunConfig) -> None:
    run = _Gated()
    worker = PreviewWorker(run=run)
    try:
        worker.submit(_cfg_r(spiral_cfg, 1.0))
        poll("the first run to start", lambda: run.started == [1.0])
        # Both while the first still runs and before it may notice: a starved machine once let
        # the worker take 2.0 between the two submits, when the first gave up in between.
        run.may_cancel.clear()
        gen = worker.submit(_cfg_r(spiral_cfg, 2.0))
        gen = worker.submit(_cfg_r(spiral_cfg, 3.0))  # 2.0 is dropped before it ever starts
        run.may_cancel.set()
        poll("the first run to give up", lambda: worker.cancelled_runs == 1)
        poll("the newest to start", lambda: run.started[-1] == 3.0)
        assert worker.latest() is None and worker.pending
        run.release.set()
        latest = poll("the newest result", worker.latest)
        assert latest.generation == gen and latest.cfg.mpc.r[0] == 3.0
        assert run.started == [1.0, 3.0]
        poll("nothing pending", lambda: not worker.pending)
    finally:
        worker.stop()


def test_a_run_that_ignores_cancellation_is_not_shown_once_superseded(
        spiral_cfg: config.RunConfig) -> None:
    run = _Gated(honour_cancel=False)
    worker = PreviewWorker(run=run)
    shown: list[float] = []
    try:
        worker.submit(_cfg_r(spiral_cfg, 1.0))
        poll("the first run to start", lambda: run.started == [1.0])
        newest = worker.submit(_cfg_r(spiral_cfg, 2.0))
        run.release.set()  # the old run completes after the newer submission

        def newest_shown() -> bool:
            latest = worker.latest()
            if latest is not None:
                shown.append(latest.cfg.mpc.r[0])
            return latest is not None and latest.generation == newest

        poll("the newest result", newest_shown)
        assert set(shown) == {2.0}  # the superseded result was never published
        assert worker.cancelled_runs == 1
    finally:
        worker.stop()


def test_a_failing_run_publishes_its_reason(spiral_cfg: config.RunConfig) -> None:
    def broken(cfg: config.RunConfig, cancelled: Callable[[], bool]) -> tuple:
        raise ValueError("no records: the run did not advance")

    worker = PreviewWorker(run=broken)
    try:
        worker.submit(spiral_cfg)
        latest = poll("the failed result", worker.latest)
        assert latest.run is None and "no records" in latest.error
        assert "preview failed: ValueError: no records" in metrics_markdown(latest)
        with pytest.raises(ValueError, match="cannot pin a failed preview"):
            BaselineStore().pin(latest)
    finally:
        worker.stop()


def test_the_real_worker_previews_the_submitted_config(spiral_cfg: config.RunConfig) -> None:
    worker = PreviewWorker()
    try:
        cfg = _cfg_r(spiral_cfg, 200.0)
        gen = worker.submit(cfg)
        latest = poll("the preview", lambda: (p := worker.latest()) and p.generation == gen and p)
        assert latest.cfg is cfg and latest.error == ""
        assert latest.metrics["rms_position_error_after_5s_m"] == pytest.approx(
            metrics(run_config(cfg), cfg)["rms_position_error_after_5s_m"], rel=0, abs=0)
    finally:
        worker.stop()


def test_metric_rows_and_table(spiral_cfg: config.RunConfig) -> None:
    rows = metric_rows(_fake_metrics(0.8))
    assert rows == [("peak abs thrust T1", 0.8), ("peak abs thrust T2", 0.5),
                    ("peak abs thrust T3", 0.25), ("peak abs thrust T4", 0.0),
                    ("peak abs thrust T5", 0.1), ("limit violations", 0.0),
                    ("RMS error after 5 s (m)", 0.08), ("solve p95 (ms)", 0.05)]
    current = Preview(2, spiral_cfg, None, _fake_metrics(0.8), 0.12)
    alone = metrics_markdown(current)
    assert "| metric | preview |" in alone and "| peak abs thrust T1 | 0.800 |" in alone
    assert "computed in 120 ms" in alone
    baseline = Preview(1, spiral_cfg, None, _fake_metrics(0.6), 0.1)
    table = metrics_markdown(current, baseline)
    assert "| metric | baseline | current | change |" in table
    assert "| peak abs thrust T1 | 0.600 | 0.800 | +0.200 |" in table
    assert "| RMS error after 5 s (m) | 0.0600 | 0.0800 | +0.0200 |" in table
    assert "| limit violations | 0 | 0 | 0 |" in table
    # a force-level PID has no command to limit: a dash, not a number
    pid = Preview(3, spiral_cfg, None, {**_fake_metrics(0.8), "cmd_limit_violations": None}, 0.1)
    assert "| limit violations | – |" in metrics_markdown(pid)


def test_baseline_store_pin_and_clear(spiral_cfg: config.RunConfig) -> None:
    view, values = whole_run(spiral_cfg)
    store = BaselineStore()
    assert store.get() is None and store.version == 0
    preview = Preview(1, spiral_cfg, view, values, 0.0)
    store.pin(preview)
    assert store.get() is preview and store.version == 1
    store.clear()
    assert store.get() is None and store.version == 2
