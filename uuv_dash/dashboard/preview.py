"""Whole-run preview: every accepted config change is simulated to the end in the background.

Threads: callers (the render loop) :meth:`PreviewWorker.submit` a config; one worker thread runs
the latest submitted config headless from t = 0 to ``sim.duration`` and publishes a
:class:`Preview`; readers take the newest with :meth:`PreviewWorker.latest`. The simulation
thread is never involved, so it keeps its pace (the worker's kernels are compiled with
``nogil=True``; measured in ``docs/performance.md``).

Supersession: every submission gets the next *generation* number. A run whose generation is
no longer the newest gives up at its next control period (``cancelled``), and a result is
published only if its generation is newer than the one shown, so an older result can never
replace a newer one, whatever order runs finish in.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from uuv_dash.config import RunConfig
from uuv_dash.dashboard.history import RunHistory, RunView
from uuv_dash.metrics import json_safe, metrics
from uuv_dash.sim import Simulation, StepRecord

Array = np.ndarray


class SupersededError(Exception):
    """A preview run gave up because a newer config superseded it."""


@dataclass(frozen=True)
class Preview:
    """The whole-run result of one config; never mutated."""

    generation: int
    """The submission it answers (increases with every submitted config)."""
    cfg: RunConfig
    run: RunView | None
    """Every control period of the run (windows hold the whole run), None if it failed."""
    metrics: dict[str, Any]
    """``uuv_dash.metrics.metrics`` of the run ({} if it failed)."""
    elapsed_s: float
    """Wall time from submission to result, s (what the user waits)."""
    error: str = ""
    """Why there is no run ("" on success)."""

    @property
    def path(self) -> Array:
        """(n, 3) the predicted earth-frame positions, from the initial pose on."""
        return self.run.trail if self.run is not None else np.zeros((0, 3))


def whole_run(cfg: RunConfig, controller: str | None = None,
              cancelled: Callable[[], bool] = lambda: False) -> tuple[RunView, dict[str, Any]]:
    """Simulate ``cfg`` from its initial state to its duration; (the run's view, its metrics).

    Stops early (with the records so far) where the live run would halt: where the simulator
    finds the state diverged (``divergence``). Raises :class:`SupersededError` once
    ``cancelled()`` is true (checked every control period). The one place a preview is
    computed: a batch engine can replace it.
    """
    sim = Simulation(cfg, controller)
    n = max(1, int(np.ceil(cfg.sim.duration / cfg.mpc.sample_time - 1e-9)))
    history = RunHistory(sim.controller, window=n, trail=n + 1, timing_window=n,
                         n_thrusters=len(cfg.units))
    history.clear(np.asarray(cfg.initial_state.eta))
    records: list[StepRecord] = []
    while not sim.done and not sim.diverged:
        if cancelled():
            raise SupersededError
        rec = sim.step()
        records.append(rec)
        history.add(rec, cfg, sim.failures)
        if sim.divergence:  # the core's one rule, as in the live run
            history.halted = f"{sim.divergence} at t = {rec.t:.2f} s"
    return history.view(), json_safe(metrics(records, cfg, sim.controller))


Runner = Callable[[RunConfig, Callable[[], bool]], tuple[RunView, dict[str, Any]]]


class PreviewWorker:
    """One background thread computing previews of submitted configs, newest first.

    Args:
        run: ``run(cfg, cancelled) -> (view, metrics)``; default :func:`whole_run` of the
            config's own controller. Tests inject slow or gated stand-ins.
        nice: Niceness added to the worker thread (Linux schedules threads one by one); 0
            leaves it alone. Measured no help (``docs/performance.md``): a niced thread
            descheduled while it holds the GIL only delays the simulation thread more.
    """

    def __init__(self, run: Runner | None = None, nice: int = 0) -> None:
        self._run: Runner = run or (lambda cfg, cancelled: whole_run(cfg, None, cancelled))
        self._nice = nice
        self._lock = threading.Lock()  # guards everything below
        self._wake = threading.Condition(self._lock)
        self._generation = 0
        self._request: tuple[int, RunConfig, float] | None = None
        self._latest: Preview | None = None
        self._busy = False
        self._stopping = False
        self.cancelled_runs = 0
        """Runs abandoned because a newer config came in (for tests and the benchmark)."""
        self.on_publish: Callable[[], None] | None = None
        """Called (from the worker thread) after a result is published: the dashboard wakes its
        render loop with it, so a result is drawn at once rather than at the next turn."""
        self._thread = threading.Thread(target=self._loop, name="uuv-preview", daemon=True)
        self._thread.start()

    # --- any thread ----------------------------------------------------------------------------

    def submit(self, cfg: RunConfig) -> int:
        """Ask for the preview of ``cfg``; returns its generation. Supersedes every earlier one."""
        with self._lock:
            self._generation += 1
            self._request = (self._generation, cfg, time.perf_counter())
            self._wake.notify()
            return self._generation

    def latest(self) -> Preview | None:
        """The newest published preview (None before the first)."""
        with self._lock:
            return self._latest

    @property
    def generation(self) -> int:
        """The newest submitted generation."""
        with self._lock:
            return self._generation

    @property
    def pending(self) -> bool:
        """True while a submitted config has no published result yet."""
        with self._lock:
            shown = self._latest.generation if self._latest is not None else 0
            return self._busy or self._request is not None or shown < self._generation

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the worker (a run in progress gives up at its next control period)."""
        with self._lock:
            self._stopping = True
            self._wake.notify()
        self._thread.join(timeout)

    def offer(self, preview: Preview) -> bool:
        """Publish ``preview`` unless a newer one is shown already; True if it was published.

        The one gate every result passes: generations only ever increase in what is shown.
        """
        with self._lock:
            if self._latest is not None and preview.generation <= self._latest.generation:
                return False
            self._latest = preview
            return True

    # --- worker thread ---------------------------------------------------------------------------

    def _superseded(self, generation: int) -> bool:
        with self._lock:
            return self._stopping or self._generation != generation

    def _loop(self) -> None:
        if self._nice and hasattr(os, "setpriority"):
            with contextlib.suppress(OSError):  # not permitted: run at the normal priority
                os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), self._nice)
        while True:
            with self._lock:
                while self._request is None and not self._stopping:
                    self._wake.wait()
                if self._stopping:
                    return
                generation, cfg, submitted = self._request  # type: ignore[misc]
                self._request = None
                self._busy = True
            try:
                self._compute(generation, cfg, submitted)
            finally:
                with self._lock:
                    self._busy = False

    def _compute(self, generation: int, cfg: RunConfig, submitted: float) -> None:
        try:
            view, values = self._run(cfg, lambda: self._superseded(generation))
            result = Preview(generation, cfg, view, values, time.perf_counter() - submitted)
        except SupersededError:
            self.cancelled_runs += 1
            return
        except Exception as err:  # a config the simulation cannot run: say so, keep serving
            traceback.print_exc(file=sys.stderr)
            result = Preview(generation, cfg, None, {}, time.perf_counter() - submitted,
                             f"{type(err).__name__}: {err}")
        if self._superseded(generation):  # finished, but a newer config came in meanwhile
            self.cancelled_runs += 1
            return
        if self.offer(result) and self.on_publish is not None:
            self.on_publish()


# --- the metrics table --------------------------------------------------------------------------


def metric_rows(values: dict[str, Any]) -> list[tuple[str, float | None]]:
    """The preview table's rows of one run's metrics: (label, value), None where undefined.

    Peak |normalised thrust| per thruster, command limit violations, RMS position error after
    5 s (m) and the solver's p95 time (ms).
    """
    if not values:
        return []
    peaks = values.get("peak_thrust_norm") or []
    rows: list[tuple[str, float | None]] = [
        (f"peak abs thrust T{i + 1}", None if p is None else abs(float(p)))
        for i, p in enumerate(peaks)]
    violations = values.get("cmd_limit_violations")
    rows.append(("limit violations", None if violations is None else float(violations)))
    rows.append(("RMS error after 5 s (m)", values.get("rms_position_error_after_5s_m")))
    rows.append(("solve p95 (ms)", (values.get("solve_time_ms") or {}).get("p95")))
    return rows


def _cell(value: float | None, label: str) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    if label == "limit violations":
        return f"{value:.0f}"
    return f"{value:.4f}" if label.startswith("RMS") else f"{value:.3f}"


def metrics_markdown(current: Preview | None, baseline: Preview | None = None,
                     pending: bool = False) -> str:
    """The preview metrics table: one column for the preview of the current config, or
    baseline / current / change columns while a baseline is pinned."""
    if current is None:
        return "**Whole-run preview**: computing…"
    head = (f"**Whole-run preview** ({current.cfg.sim.duration:g} s, computed in "
            f"{current.elapsed_s * 1e3:.0f} ms{', updating…' if pending else ''})")
    if current.error:
        return head + f"  \npreview failed: {current.error}"
    rows = metric_rows(current.metrics)
    if current.run is not None and current.run.halted:
        head += f"  \n**the run stops**: {current.run.halted}"
    if baseline is None or not baseline.metrics:
        lines = ["| metric | preview |", "|---|---|"]
        lines += [f"| {label} | {_cell(v, label)} |" for label, v in rows]
        return head + "\n\n" + "\n".join(lines)
    base = dict(metric_rows(baseline.metrics))
    lines = ["| metric | baseline | current | change |", "|---|---|---|---|"]
    for label, v in rows:
        b = base.get(label)
        change = (v - b) if v is not None and b is not None else None
        sign = "+" if change is not None and change > 0 else ""
        lines.append(f"| {label} | {_cell(b, label)} | {_cell(v, label)} | "
                     f"{sign}{_cell(change, label)} |")
    return head + "\n\n" + "\n".join(lines)


# --- the pinned baseline --------------------------------------------------------------------------


class BaselineStore:
    """The pinned baseline: a config and its whole-run preview, shared by every browser."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._baseline: Preview | None = None
        self.version = 0
        """Increases on every pin or clear (the plots redraw the baseline traces)."""

    def pin(self, preview: Preview) -> None:
        """Keep ``preview`` (its config and its whole run) as the baseline."""
        if preview.run is None:
            raise ValueError(f"cannot pin a failed preview: {preview.error}")
        with self._lock:
            self._baseline = preview
            self.version += 1

    def clear(self) -> None:
        with self._lock:
            self._baseline = None
            self.version += 1

    def get(self) -> Preview | None:
        with self._lock:
            return self._baseline
